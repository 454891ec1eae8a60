"""The render parameters (:class:`RenderParams`) and their validation.

Angles in degrees, lengths in mm. Every out-of-range parameter raises a one-line
:class:`cornersim.errors.CornersimError` from :meth:`RenderParams.validate`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from cornersim import schema
from cornersim.errors import CornersimError
from cornersim.render import coatings
from cornersim.render.glass import DEFAULT_WAVELENGTH_NM, get_glass
from cornersim.render.integrator import DEFAULT_ACCEPTANCE_DEG, DEFAULT_ROUND_TRIPS
from cornersim.render.refine import DEFAULT_REFINE
from cornersim.render.spectral import DEFAULT_SPECTRUM_NODES
from cornersim.schema import Field, param
from solver.conventions import rotation_matrix
from solver.cube_corner import DEFAULT_L_MM, DEFAULT_N, CubeCorner
from solver.errors import SolverError

#: Integrators the renderer offers.
INTEGRATORS = ("specular", "path")
#: Default samples per pixel of each integrator.
DEFAULT_SPP = {"specular": 1, "path": 64}
#: Largest image side accepted, pixels.
MAX_SIDE = 16384
#: Largest beam cell side, pixels (a supersampled render's factor: 4 at the coherent default).
MAX_CELL_PX = 64
#: Largest render seed (Mitsuba's samplers take an unsigned 32-bit seed).
MAX_SEED = 2**32 - 1
#: Largest edge-cell refinement: a last-level cell of a 0.02 mm pixel is then 20 nm, still
#: 8 float32 steps at 20 mm from the origin (finer cells cannot be placed apart).
MAX_REFINE = 1024
#: Largest distance of a position (apex, image centre, beam axis) from the origin, mm. The
#: trace is float32: at 10 m a position still resolves 1 um.
MAX_POSITION_MM = 1e4

_POSITION = Field(kind=float, unit="mm", lo=-MAX_POSITION_MM, hi=MAX_POSITION_MM)
_FLAGS = schema.flag_names(phi_deg="--phi", theta_deg="--theta", gamma_deg="--gamma",
                           t="--tx/--ty", center="--center-x/--center-y",
                           pixel_mm="--pixel-size", wavelength_nm="--wavelength",
                           acceptance_deg="--acceptance", beam_radius_mm="--beam-radius",
                           beam_center="beam centre")
_COMPONENTS = {"t": ("--tx", "--ty", "apex z"), "center": ("--center-x", "--center-y"),
               "beam_center": ("beam centre x", "beam centre y")}


@dataclass(frozen=True)
class RenderParams:
    """Everything a render depends on. Angles in degrees, lengths in mm.

    ``n`` (an index) and ``glass`` (a named glass at ``wavelength_nm``) exclude each other;
    neither gives the conventions' default n = 1.51. ``spp=None`` takes the integrator's
    default. ``beam_radius_mm`` 0 is a uniform beam, else the 1/e^2 radius of a Gaussian
    beam centred on ``beam_center``. ``cube`` describes a real corner (cut, hollow,
    chamfers, dihedral errors, apex offset, wedge, mount; docs/cube_corners.md); its ``l`` and
    ``n`` are this render's (:meth:`corner`). None: the ideal solid triangle corner.
    """

    phi_deg: float = param(float, 0.0, "tilt azimuth", unit="deg", lo=0.0, hi=360.0,
                           hi_open=True)
    theta_deg: float = param(float, 0.0, "tilt", unit="deg", lo=0.0, hi=90.0, hi_open=True)
    gamma_deg: float = param(float, 0.0, "roll", unit="deg", lo=-60.0, hi=60.0, hi_open=True)
    t: tuple[float, float, float] = param(tuple, (0.0, 0.0, 0.0), "world position of the apex",
                                          item=_POSITION)
    l: float = param(float, DEFAULT_L_MM, "apex to entrance face", unit="mm",  # noqa: E741
                     lo=0.0, lo_open=True)
    n: float | None = param(float, None, "refractive index (none: --glass, or 1.51)", lo=1.0,
                            lo_open=True, optional=True)
    glass: str | None = param(str, None, "named glass at wavelength_nm", optional=True)
    wavelength_nm: float = param(float, DEFAULT_WAVELENGTH_NM, "wavelength", unit="nm", lo=0.0,
                                 lo_open=True)
    coating: str = param(str, "tir", "back faces", choices=coatings.COATINGS)
    ar_coating: bool = param(bool, False, "AR-coated entrance face")
    acceptance_deg: float = param(float, DEFAULT_ACCEPTANCE_DEG, "acceptance half-angle",
                                  unit="deg", lo=0.0, hi=90.0, lo_open=True, hi_open=True)
    pixel_mm: float = param(float, 0.02, "pixel pitch in object space", unit="mm", lo=0.0,
                            lo_open=True)
    width: int = param(float, 1024, "image width", unit="px", integer=True, lo=1, hi=MAX_SIDE)
    height: int = param(float, 1024, "image height", unit="px", integer=True, lo=1,
                        hi=MAX_SIDE)
    center: tuple[float, float] = param(tuple, (0.0, 0.0), "world xy of the image centre",
                                        item=_POSITION)
    integrator: str = param(str, "specular", "integrator", choices=INTEGRATORS)
    spp: int | None = param(float, None, "samples per pixel (none: the integrator's default)",
                            integer=True, lo=1, optional=True)
    variant: str | None = param(str, None, "Mitsuba variant (none: automatic)", optional=True)
    seed: int = param(float, 0, "render seed", integer=True, lo=0, hi=MAX_SEED)
    beam_radius_mm: float = param(float, 0.0, "1/e^2 radius of a Gaussian beam (0: uniform)",
                                  unit="mm", lo=0.0)
    beam_center: tuple[float, float] = param(tuple, (0.0, 0.0), "world xy of the beam axis",
                                             item=_POSITION)
    round_trips: int = param(float, DEFAULT_ROUND_TRIPS, "round trips to the apex followed",
                             integer=True, lo=1, hi=10)
    refine: int = param(float, DEFAULT_REFINE, "edge-cell refinement", power_of_two=True,
                        hi=MAX_REFINE)
    # Side of a level-0 beam cell in pixels (times 1 / sqrt(spp)): the diffraction optics'
    # supersampled render (cornersim.pipeline.optics_grid) traces the camera's own cells and
    # splats them, exactly, onto its k x finer grid (docs/renderer.md).
    cell_px: int = param(float, 1, "side of a beam cell in pixels (specular)", integer=True,
                         lo=1, hi=MAX_CELL_PX)
    # Polarisation (issue 14; docs/polarization.md): the CLI strings. All three None: the
    # scalar renderer (Fresnel powers averaged over s and p), bit for bit as before.
    polarization: str | None = param(str, None, "source polarization (none: scalar render)",
                                     optional=True)
    analyzer: str | None = param(str, None, "analyzer (none: scalar render)", optional=True)
    waveplate: str | None = param(str, None, "quarter-wave plate (none: no plate)",
                                  optional=True)
    # A source spectrum (laser:NM, led:NM:FWHM or FILE.csv) replaces wavelength_nm: the image
    # is the weighted sum of renders at the quadrature's nodes (cornersim.render.spectral).
    spectrum: str | None = param(str, None, "source spectrum (none: wavelength_nm)",
                                 optional=True)
    spectrum_nodes: int = param(float, DEFAULT_SPECTRUM_NODES, "wavelength nodes",
                                integer=True, lo=1, hi=39)
    # The camera's relative spectral response (CSV wavelength_nm,qe), with a spectrum only.
    qe: str | None = param(str, None, "camera spectral response table (none: flat)",
                           optional=True)
    cube: CubeCorner | None = field(default=None)

    def validate(self) -> None:
        """Raise CornersimError (one line) for any out-of-range parameter or combination.

        Besides each parameter's range, refuses a specular render whose estimated memory
        (:func:`cornersim.render.budget.check_budget`) exceeds the budget.
        """
        for key, labels in _COMPONENTS.items():  # name the component at fault
            value = getattr(self, key)
            if isinstance(value, tuple | list) and len(value) == len(labels):
                for label, x in zip(labels, value, strict=True):
                    schema.check(_POSITION, x, label)
        schema.validate(self, name=_FLAGS)
        if self.n is not None and self.glass is not None:
            raise CornersimError("give either --n or --glass, not both")
        spp = self.samples()
        if self.integrator == "specular" and round(np.sqrt(spp)) ** 2 != spp:
            raise CornersimError(
                f"--spp of the specular integrator must be a perfect square (n x n stratified "
                f"cells per pixel), got {spp}")
        if self.integrator == "path" and int(self.cell_px) != 1:
            raise CornersimError("beam cells larger than a pixel (cell_px) need the specular "
                                 "integrator")
        if self.integrator == "path" and self.ar_coating:
            raise CornersimError("the stock path integrator has no AR-coated interface; "
                                 "use --integrator specular with --ar-coating")
        if self.qe is not None and self.spectrum is None:
            raise CornersimError("--qe weights a source spectrum: give --spectrum too")
        if self.spectrum is not None:
            from cornersim.render.spectral import check_spectrum

            check_spectrum(self)
            replace(self, wavelength_nm=self.spectrum_center_nm(), spectrum=None
                    ).validate_wavelength()
        else:
            self.validate_wavelength()
        self._check_cube()
        if self.polarized() and self.integrator != "specular":
            raise CornersimError("--polarization, --analyzer and --waveplate need the "
                                 "specular integrator")
        if self.integrator == "specular":
            from cornersim.render.budget import check_budget

            check_budget(self)

    def validate_wavelength(self) -> None:
        """Raise CornersimError unless the glass and the metal have data at wavelength_nm."""
        self.index()
        if self.coating != "tir":
            coatings.metal_index(self.coating, self.wavelength_nm)

    def spectrum_center_nm(self) -> float:
        """The spectrum's centre (a table's mean) in nm; wavelength_nm without a spectrum."""
        if self.spectrum is None:
            return float(self.wavelength_nm)
        from cornersim.polarization.options import parse_spectrum

        return float(parse_spectrum(self.spectrum).center_nm)

    def polarized(self) -> bool:
        """Whether the render carries the Jones field (any polarisation option given).

        Parses the options: a bad one raises CornersimError (one line, naming the option).
        """
        from cornersim.render.polarized import options_of

        return options_of(self.polarization, self.analyzer, self.waveplate) is not None
    def _check_cube(self) -> None:
        """One-line errors for a real corner the renderer cannot take as given."""
        if self.cube is None:
            return
        if not isinstance(self.cube, CubeCorner):
            raise CornersimError(f"cube must be a CubeCorner, got {type(self.cube).__name__}")
        if self.cube.hollow:
            if self.n is not None or self.glass is not None:
                raise CornersimError("a hollow corner has no glass: drop --n and --glass")
            if self.coating == "tir":
                raise CornersimError("a hollow corner's three mirrors are metal: give "
                                     "--coating silver or aluminium")
            if self.ar_coating:
                raise CornersimError("a hollow corner has no entrance face to AR-coat")
        if self.cube.chamfer_finish == "diffuse" and self.polarized():
            raise CornersimError("the diffuse chamfer finish is rendered unpolarised: drop "
                                 "--polarization, --analyzer and --waveplate")
        if self.integrator != "specular" and not self.cube.is_ideal_triangle:
            raise CornersimError("real cube corners (cut, hollow, chamfer, dihedral errors, "
                                 "wedge, mount) need --integrator specular")
        self.corner()

    def corner(self) -> CubeCorner:
        """The :class:`CubeCorner` rendered: ``cube`` with this render's l and n (the ideal
        triangle of l and n without ``cube``)."""
        hollow = self.cube is not None and self.cube.hollow
        n = None if hollow else self.index()
        try:
            if self.cube is None:
                return CubeCorner(self.l, n)
            return dataclasses.replace(self.cube, l=self.l, n=n)
        except SolverError as exc:
            raise CornersimError(str(exc)) from None

    def samples(self) -> int:
        """Samples per pixel (the integrator's default when ``spp`` is None)."""
        return DEFAULT_SPP[self.integrator] if self.spp is None else self.spp

    def index(self) -> float:
        """Refractive index of the glass at the working wavelength."""
        if self.cube is not None and self.cube.hollow:
            return 1.0  # mirrors in air
        if self.glass is not None:
            return get_glass(self.glass).index(self.wavelength_nm)
        return DEFAULT_N if self.n is None else float(self.n)

    def rotation(self) -> NDArray[np.float64]:
        """Body-to-world rotation of the pose."""
        return rotation_matrix(*np.deg2rad([self.phi_deg, self.theta_deg, self.gamma_deg]))

