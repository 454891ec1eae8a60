"""The optical system: a telecentric lens whose stop sets an object-side numerical aperture."""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, replace

from solver.errors import SolverError


def na_from_acceptance_deg(acceptance_deg: float) -> float:
    """The object-side numerical aperture of a stop given as an acceptance half-angle.

    Parameters
    ----------
    acceptance_deg : float
        The half-angle of the cone the telecentric stop accepts, degrees (object space, air).

    Returns
    -------
    float
        ``NA = sin(acceptance_deg)``: the one number the renderer's acceptance and the optics
        share (:attr:`OpticalSystem.acceptance_deg` is the inverse).
    """
    return math.sin(math.radians(float(acceptance_deg)))


#: Default object-side numerical aperture, ``sin(0.5 deg)``.
DEFAULT_NA = na_from_acceptance_deg(0.5)

#: Default wavelength, nm (He-Ne).
DEFAULT_WAVELENGTH_NM = 632.8

ILLUMINATIONS = ("incoherent", "coherent")

#: Largest focus offset from ``B`` accepted, mm.
MAX_FOCUS_MM = 1000.0

#: Edge-slope Gaussian constants: sigma = C * lambda / NA (see :attr:`gaussian_sigma_mm`).
_SIGMA_INCOHERENT = 3.0 * math.pi / (16.0 * math.sqrt(2.0 * math.pi))
_SIGMA_COHERENT = 1.0 / (2.0 * math.sqrt(2.0 * math.pi))


class OpticsError(SolverError):
    """Bad optical parameters: the message is one line, fit to show a user."""


def _real(value: object) -> bool:
    """A real number (numpy scalars included), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


@dataclass(frozen=True)
class OpticalSystem:
    """Diffraction-limited telecentric imaging with a circular stop.

    Parameters
    ----------
    na : float
        Object-side numerical aperture, in (0, 1).
    wavelength_nm : float
        Vacuum wavelength, nm (> 0; object space is air, n = 1).
    illumination : str
        ``'incoherent'`` (LED: intensities add, transfer = OTF) or ``'coherent'`` (laser:
        fields add, transfer = amplitude transfer function, detected intensity ``|E|^2``).
    defocus : bool
        Honour depth maps (defocus across a tilted face); ``False`` images every point in focus.
    paraxial : bool
        Use the paraxial defocus phase ``k z rho^2 NA^2 / 2`` instead of the exact
        ``k z (1 - sqrt(1 - rho^2 NA^2))``; they differ by ``k z rho^4 NA^4 / 8`` rad
        (7e-6 rad per mm of defocus at the defaults).
    slice_phase_rad : float
        Largest pupil-edge phase error (rad) of a depth slice, :attr:`depth_step_mm`. In (0, 1].
        Kept for labels: the image stage now interpolates the transfer in depth
        (:func:`solver.optics.depth_expansion`, ``cornersim.optics.form_image(depth_tol=)``).
    focus_mm : float
        World ``z`` of the best-focus plane relative to the point ``B`` where the apex ray
        crosses the entrance face, mm (0: focused through ``B``; > 0 nearer the lens).
    fill_factor : float
        Active area fraction of a camera pixel, (0, 1]: a centred square of side
        ``p sqrt(fill_factor)``.
    spectrum : tuple or None
        Incoherent light of a source spectrum: ``((nodes_nm...), (weights...))``, the wavelength
        quadrature's nodes (nm, > 0) and detected weights (>= 0, summing to 1). The transfer is
        then ``sum_i w_i OTF(lambda_i)`` (:func:`solver.optics.optics_transfer`), the band edge
        :attr:`pupil_cutoff` is the shortest node's, and ``wavelength_nm`` stays the centre.
        A mapping ``{"nodes_nm": [...], "weights": [...]}`` (the label's form) or lists are
        accepted and stored as tuples. Refused for coherent light (a laser is one line).
    """

    na: float = DEFAULT_NA
    wavelength_nm: float = DEFAULT_WAVELENGTH_NM
    illumination: str = "incoherent"
    defocus: bool = True
    paraxial: bool = False
    slice_phase_rad: float = 0.05
    focus_mm: float = 0.0
    fill_factor: float = 1.0
    spectrum: tuple | None = None

    def __post_init__(self) -> None:
        if not (_real(self.na) and 0.0 < self.na < 1.0):
            raise OpticsError(f"numerical aperture must be in (0, 1), got {self.na!r}")
        wl = self.wavelength_nm
        if not (_real(wl) and math.isfinite(wl) and wl > 0.0):
            raise OpticsError(f"wavelength must be a finite number of nm > 0, got {wl!r}")
        if self.illumination not in ILLUMINATIONS:
            raise OpticsError(f"illumination must be one of {', '.join(ILLUMINATIONS)}, "
                              f"got {self.illumination!r}")
        sp = self.slice_phase_rad
        if not (_real(sp) and 0.0 < sp <= 1.0):
            raise OpticsError(f"slice phase must be in (0, 1] rad, got {sp!r}")
        if not (_real(self.focus_mm) and math.isfinite(self.focus_mm)
                and abs(self.focus_mm) <= MAX_FOCUS_MM):
            raise OpticsError(f"focus must be a finite offset within +-{MAX_FOCUS_MM:g} mm, "
                              f"got {self.focus_mm!r}")
        ff = self.fill_factor
        if not (_real(ff) and 0.0 < ff <= 1.0):
            raise OpticsError(f"fill factor must be in (0, 1], got {ff!r}")
        if self.spectrum is not None:
            object.__setattr__(self, "spectrum", _check_spectrum(self.spectrum, self.coherent))

    def monochromatic(self) -> tuple[tuple[float, OpticalSystem], ...]:
        """``((weight, system), ...)``: one monochromatic system per spectrum node (without a
        spectrum: ``((1.0, self),)``)."""
        if self.spectrum is None:
            return ((1.0, self),)
        return tuple((w, replace(self, wavelength_nm=lam, spectrum=None))
                     for lam, w in zip(*self.spectrum, strict=True))

    @property
    def band_wavelength_mm(self) -> float:
        """The shortest wavelength imaged, mm (it sets the band): the spectrum's shortest node,
        else :attr:`wavelength_mm`."""
        if self.spectrum is None:
            return self.wavelength_mm
        return min(self.spectrum[0]) * 1e-6

    @property
    def acceptance_deg(self) -> float:
        """The stop as the renderer's acceptance half-angle, ``asin(NA)`` in degrees."""
        return math.degrees(math.asin(self.na))

    def to_dict(self) -> dict:
        """The system as plain JSON-ready values (for labels)."""
        return {"na": float(self.na), "wavelength_nm": float(self.wavelength_nm),
                "illumination": self.illumination, "defocus": bool(self.defocus),
                "paraxial": bool(self.paraxial), "slice_phase_rad": float(self.slice_phase_rad),
                "focus_mm": float(self.focus_mm), "fill_factor": float(self.fill_factor),
                **({} if self.spectrum is None else {"spectrum": {
                    "nodes_nm": list(self.spectrum[0]), "weights": list(self.spectrum[1])}})}

    @property
    def coherent(self) -> bool:
        """True for coherent (laser) illumination."""
        return self.illumination == "coherent"

    @property
    def wavelength_mm(self) -> float:
        """Wavelength, mm."""
        return self.wavelength_nm * 1e-6

    @property
    def wavenumber(self) -> float:
        """``k = 2 pi / lambda``, rad/mm."""
        return 2.0 * math.pi / self.wavelength_mm

    @property
    def pupil_cutoff(self) -> float:
        """Frequency of the pupil edge ``NA / lambda``, cycles/mm (the coherent cutoff); with a
        spectrum the shortest node's (:attr:`band_wavelength_mm`), the edge of the band."""
        return self.na / self.band_wavelength_mm

    @property
    def cutoff(self) -> float:
        """Cutoff frequency of the transfer function, cycles/mm.

        ``2 NA / lambda`` for incoherent light (OTF), ``NA / lambda`` for coherent (ATF).
        The detected intensity has the band ``2 NA / lambda`` in both cases.
        """
        return (1.0 if self.coherent else 2.0) * self.pupil_cutoff

    @property
    def depth_of_focus_mm(self) -> float:
        """Diffraction depth of focus ``lambda / (2 NA^2)``, mm (object space)."""
        return self.wavelength_mm / (2.0 * self.na**2)

    @property
    def gaussian_sigma_mm(self) -> float:
        """Gaussian-equivalent blur sigma, mm: the Gaussian ESF with the same slope at the edge.

        Incoherent: the in-focus LSF peak is ``8 k NA / (3 pi^2)``, so
        ``sigma = 3 pi lambda / (16 sqrt(2 pi) NA) = 0.2350 lambda / NA``. Coherent: the
        intensity ESF slope at the edge is ``2 NA / lambda`` (on a 0-to-1 step), so
        ``sigma = lambda / (2 sqrt(2 pi) NA) = 0.1995 lambda / NA``.
        """
        c = _SIGMA_COHERENT if self.coherent else _SIGMA_INCOHERENT
        return c * self.wavelength_mm / self.na

    @property
    def edge_phase_per_mm(self) -> float:
        """Defocus phase at the pupil edge per mm of defocus, rad/mm (with a spectrum the
        shortest node's, the largest: it sizes quadratures and depth slices)."""
        k = 2.0 * math.pi / self.band_wavelength_mm
        if self.paraxial:
            return 0.5 * k * self.na**2
        return k * (1.0 - math.sqrt(1.0 - self.na**2))

    @property
    def depth_step_mm(self) -> float:
        """Depth-slice thickness, mm: points within half of it of the slice centre get a
        pupil-edge phase error of at most :attr:`slice_phase_rad`."""
        return 2.0 * self.slice_phase_rad / self.edge_phase_per_mm


def _check_spectrum(spectrum: object, coherent: bool) -> tuple:
    """The spectrum as ``((nodes_nm...), (weights...))`` of floats; OpticsError otherwise."""
    if coherent:
        raise OpticsError("a spectrum needs incoherent illumination: coherent light is one "
                          "wavelength (a laser is one line)")
    if isinstance(spectrum, Mapping):
        spectrum = (spectrum.get("nodes_nm"), spectrum.get("weights"))
    try:
        nodes, weights = spectrum
        nodes = tuple(float(v) for v in nodes)
        weights = tuple(float(v) for v in weights)
    except (TypeError, ValueError):
        raise OpticsError(f"spectrum must be (nodes_nm, weights), got {spectrum!r}") from None
    if not nodes or len(nodes) != len(weights):
        raise OpticsError(f"spectrum needs as many weights as nodes (>= 1), got "
                          f"{len(nodes)} nodes and {len(weights)} weights")
    if not all(math.isfinite(v) and v > 0.0 for v in nodes):
        raise OpticsError(f"spectrum nodes must be finite wavelengths > 0 nm, got {nodes!r}")
    if not all(math.isfinite(w) and w >= 0.0 for w in weights):
        raise OpticsError(f"spectrum weights must be finite and >= 0, got {weights!r}")
    if abs(math.fsum(weights) - 1.0) > 1e-9:
        raise OpticsError(f"spectrum weights must sum to 1, got {math.fsum(weights)!r}")
    return nodes, weights


#: Default supersampling margins: the smallest that keep every edge within 1e-3 px of a
#: 12x finer grid at the default optics and 0.02 mm pixels (docs/optics.md).
MARGIN_INCOHERENT = 2.0
MARGIN_COHERENT = 3.0


def supersampling_factor(system: OpticalSystem, pixel_mm: float,
                         margin: float | None = None) -> int:
    """Sub-pixels per pixel (each axis) of an image formed on a finer grid: the renderer's
    optics stage (``cornersim.optics.form_image``) and the outline fit through the optics.

    The detected intensity is band-limited to ``2 NA / lambda`` (both illuminations), so the
    sub-pitch must satisfy Nyquist for it, ``p / k <= lambda / (4 NA)``; ``margin`` (>= 1)
    tightens that to ``lambda / (4 NA margin)`` so that the geometric edges' content beyond the
    sub-grid's Nyquist frequency, folded into the band by the sub-pixel sampling, is small:

        k = max(1, ceil(margin * 4 NA p / lambda)).

    Default margin: 2 (incoherent), 3 (coherent: the field's edge is a step, not a smooth
    ramp, and aliases more). At NA 0.0087, 632.8 nm and p = 0.02 mm (``4 NA p / lambda = 1.10``)
    this gives k = 3 and 4; against a 12x finer grid a tilted edge then moves by at most
    4e-4 px (incoherent; k = 2, margins 1 to 1.8: 2.6e-3 px) and 7e-4 px (coherent, field
    = sub-pixel mean of the amplitude; k = 3: 1.2e-3 px). Tested.

    Parameters
    ----------
    system : OpticalSystem
    pixel_mm : float
        Pixel pitch in object space, mm (> 0).
    margin : float, optional
        Oversampling of the intensity band, >= 1; default by illumination (above).
    """
    if margin is None:
        margin = MARGIN_COHERENT if system.coherent else MARGIN_INCOHERENT
    if not (math.isfinite(pixel_mm) and pixel_mm > 0):
        raise OpticsError(f"pixel pitch must be > 0 mm, got {pixel_mm!r}")
    if not (math.isfinite(margin) and margin >= 1.0):
        raise OpticsError(f"supersampling margin must be >= 1, got {margin!r}")
    need = margin * 4.0 * system.na * pixel_mm / system.band_wavelength_mm
    return max(1, math.ceil(need - 1e-9))
