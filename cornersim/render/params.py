"""The render parameters (:class:`RenderParams`) and their validation.

Angles in degrees, lengths in mm. Every out-of-range parameter raises a one-line
:class:`cornersim.errors.CornersimError` from :meth:`RenderParams.validate`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from cornersim.errors import CornersimError
from cornersim.render import coatings
from cornersim.render.glass import DEFAULT_WAVELENGTH_NM, get_glass
from cornersim.render.integrator import DEFAULT_ACCEPTANCE_DEG, DEFAULT_ROUND_TRIPS
from cornersim.render.refine import DEFAULT_REFINE, refine_factors
from solver.conventions import rotation_matrix
from solver.cube_corner import DEFAULT_L_MM, DEFAULT_N

#: Integrators the renderer offers.
INTEGRATORS = ("specular", "path")
#: Default samples per pixel of each integrator.
DEFAULT_SPP = {"specular": 1, "path": 64}
#: Largest image side accepted, pixels.
MAX_SIDE = 16384


@dataclass(frozen=True)
class RenderParams:
    """Everything a render depends on. Angles in degrees, lengths in mm.

    ``n`` (an index) and ``glass`` (a named glass at ``wavelength_nm``) exclude each other;
    neither gives the conventions' default n = 1.51. ``spp=None`` takes the integrator's
    default. ``beam_radius_mm`` 0 is a uniform beam, else the 1/e^2 radius of a Gaussian
    beam centred on ``beam_center``.
    """

    phi_deg: float = 0.0
    theta_deg: float = 0.0
    gamma_deg: float = 0.0
    t: tuple[float, float, float] = (0.0, 0.0, 0.0)
    l: float = DEFAULT_L_MM  # noqa: E741
    n: float | None = None
    glass: str | None = None
    wavelength_nm: float = DEFAULT_WAVELENGTH_NM
    coating: str = "tir"
    ar_coating: bool = False
    acceptance_deg: float = DEFAULT_ACCEPTANCE_DEG
    pixel_mm: float = 0.02
    width: int = 1024
    height: int = 1024
    center: tuple[float, float] = (0.0, 0.0)
    integrator: str = "specular"
    spp: int | None = None
    variant: str | None = None
    seed: int = 0
    beam_radius_mm: float = 0.0
    beam_center: tuple[float, float] = field(default=(0.0, 0.0))
    round_trips: int = DEFAULT_ROUND_TRIPS
    refine: int = DEFAULT_REFINE

    def validate(self) -> None:
        """Raise CornersimError (one line) for any out-of-range parameter."""
        def finite(name: str, v: float) -> None:
            if not np.isfinite(v):
                raise CornersimError(f"{name} must be finite, got {v}")

        for name in ("phi_deg", "theta_deg", "gamma_deg", "l", "wavelength_nm", "pixel_mm",
                     "acceptance_deg", "beam_radius_mm"):
            finite(name, getattr(self, name))
        for v in (*self.t, *self.center, *self.beam_center):
            finite("positions", v)
        if not 0.0 <= self.phi_deg < 360.0:
            raise CornersimError(f"--phi must be in [0, 360) deg, got {self.phi_deg}")
        if not 0.0 <= self.theta_deg < 90.0:
            raise CornersimError(f"--theta must be in [0, 90) deg, got {self.theta_deg}")
        if not -60.0 <= self.gamma_deg < 60.0:
            raise CornersimError(f"--gamma must be in [-60, 60) deg, got {self.gamma_deg}")
        if self.l <= 0:
            raise CornersimError(f"--l must be a positive length in mm, got {self.l}")
        if self.pixel_mm <= 0:
            raise CornersimError(f"--pixel-size must be positive, got {self.pixel_mm}")
        for name, v in (("--width", self.width), ("--height", self.height)):
            if int(v) != v or not 1 <= v <= MAX_SIDE:
                raise CornersimError(f"{name} must be a whole number in [1, {MAX_SIDE}], got {v}")
        if self.n is not None and self.glass is not None:
            raise CornersimError("give either --n or --glass, not both")
        if self.n is not None and (not np.isfinite(self.n) or self.n <= 1.0):
            raise CornersimError(f"--n must be a refractive index > 1, got {self.n}")
        if self.wavelength_nm <= 0:
            raise CornersimError(f"--wavelength must be positive, got {self.wavelength_nm}")
        coatings.check_coating(self.coating)
        if not 0.0 < self.acceptance_deg < 90.0:
            raise CornersimError(f"--acceptance must be in (0, 90) deg, got {self.acceptance_deg}")
        if self.integrator not in INTEGRATORS:
            raise CornersimError(f"--integrator must be one of {', '.join(INTEGRATORS)}")
        spp = self.samples()
        if int(spp) != spp or spp < 1:
            raise CornersimError(f"--spp must be a whole number >= 1, got {spp}")
        if self.integrator == "specular" and round(np.sqrt(spp)) ** 2 != spp:
            raise CornersimError(
                f"--spp of the specular integrator must be a perfect square (n x n stratified "
                f"cells per pixel), got {spp}")
        if self.integrator == "path" and self.ar_coating:
            raise CornersimError("the stock path integrator has no AR-coated interface; "
                                 "use --integrator specular with --ar-coating")
        if self.beam_radius_mm < 0:
            raise CornersimError(f"--beam-radius must be >= 0 mm, got {self.beam_radius_mm}")
        if int(self.round_trips) != self.round_trips or not 1 <= self.round_trips <= 10:
            raise CornersimError(f"--round-trips must be in [1, 10], got {self.round_trips}")
        try:
            refine_factors(self.refine)
        except ValueError as exc:
            raise CornersimError(f"--refine: {exc}") from None
        if int(self.seed) != self.seed or self.seed < 0:
            raise CornersimError(f"--seed must be a whole number >= 0, got {self.seed}")
        self.index()
        if self.coating != "tir":
            coatings.metal_index(self.coating, self.wavelength_nm)

    def samples(self) -> int:
        """Samples per pixel (the integrator's default when ``spp`` is None)."""
        return DEFAULT_SPP[self.integrator] if self.spp is None else self.spp

    def index(self) -> float:
        """Refractive index of the glass at the working wavelength."""
        if self.glass is not None:
            return get_glass(self.glass).index(self.wavelength_nm)
        return DEFAULT_N if self.n is None else float(self.n)

    def rotation(self) -> NDArray[np.float64]:
        """Body-to-world rotation of the pose."""
        return rotation_matrix(*np.deg2rad([self.phi_deg, self.theta_deg, self.gamma_deg]))

