"""Render parameters -> float32 irradiance image and label: the renderer's one entry point.

``render(params)`` is a pure function of its parameters (no files, no global state beyond the
Mitsuba variant it selects). Irradiance is normalised so that 1.0 is the whole incident beam
returned losslessly (uniform beam of unit irradiance; for a Gaussian beam, 1.0 is its peak).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cornersim import __version__, coatings
from cornersim.errors import CornersimError
from cornersim.glass import DEFAULT_WAVELENGTH_NM, get_glass
from cornersim.integrator import (
    DEFAULT_ACCEPTANCE_DEG,
    DEFAULT_REFINE,
    DEFAULT_ROUND_TRIPS,
    _refine_factors,
)
from cornersim.label import SCHEMA, ideal_polygon_label
from solver.conventions import rotation_matrix
from solver.cube_corner import DEFAULT_L_MM, DEFAULT_N
from solver.pixel_grid import PixelGrid

#: Variants tried, in order, when none is requested.
DEFAULT_VARIANTS = ("llvm_ad_mono", "llvm_ad_rgb", "scalar_rgb")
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
            _refine_factors(self.refine)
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


def select_variant(requested: str | None = None) -> str:
    """Set and return the Mitsuba variant: ``requested``, else the first that works of
    :data:`DEFAULT_VARIANTS`.

    Raises
    ------
    CornersimError
        If the requested variant is not compiled in or does not work, or none does.
    """
    from cornersim.llvm import configure_llvm

    configure_llvm()  # must precede the first import of drjit / mitsuba
    import mitsuba as mi

    available = mi.variants()
    candidates = [requested] if requested else list(DEFAULT_VARIANTS)
    errors = []
    for v in candidates:
        if v not in available:
            errors.append(f"{v}: not available (have {', '.join(available)})")
            continue
        try:
            mi.set_variant(v)
            if not v.startswith("scalar"):
                import drjit as dr

                probe = dr.sum(mi.Float([1.0, 2.0]))
                dr.eval(probe)
            return v
        except Exception as exc:  # noqa: BLE001 - any backend failure means "does not work"
            errors.append(f"{v}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}")
    raise CornersimError("no usable Mitsuba variant: " + "; ".join(errors))


def scene_spec(params: RenderParams):
    """The :class:`cornersim.scene.SceneSpec` of the render parameters."""
    from cornersim.scene import SceneSpec

    metal = None if params.coating == "tir" else coatings.metal_index(
        params.coating, params.wavelength_nm)
    return SceneSpec(
        R=params.rotation(), t=np.asarray(params.t, float), l=params.l, n=params.index(),
        metal_index=metal, ar=params.ar_coating, width=int(params.width),
        height=int(params.height), pixel_mm=params.pixel_mm, center=tuple(params.center),
        acceptance_deg=params.acceptance_deg, spp=int(params.samples()), seed=int(params.seed))


def integrator_dict(params: RenderParams) -> dict[str, Any]:
    """The Mitsuba integrator dictionary of the render parameters (variant already set)."""
    if params.integrator == "path":
        # Primary image: entrance, 3 back faces, exit, then the source: 4 k + 2 vertices for
        # k round trips. Russian roulette off, so no extra noise beyond the branch choice.
        return {"type": "path", "max_depth": 4 * int(params.round_trips) + 2,
                "rr_depth": 10000, "hide_emitters": False}
    from cornersim.integrator import register

    metal = None if params.coating == "tir" else coatings.metal_index(
        params.coating, params.wavelength_nm)
    return {
        "type": register(), "n": params.index(), "metal": metal is not None,
        "metal_eta": 0.0 if metal is None else metal.real,
        "metal_k": 0.0 if metal is None else metal.imag,
        "ar": bool(params.ar_coating), "acceptance_deg": float(params.acceptance_deg),
        "round_trips": int(params.round_trips), "refine": int(params.refine),
        "beam_radius": float(params.beam_radius_mm),
        "beam_x": float(params.beam_center[0]), "beam_y": float(params.beam_center[1]),
    }


def render(params: RenderParams) -> tuple[NDArray[np.float32], dict[str, Any]]:
    """Render one image.

    Returns
    -------
    image : ndarray of float32, shape (height, width)
        Irradiance, 1.0 = the whole incident beam returned losslessly.
    label : dict
        The JSON label (see :mod:`cornersim.label`).
    """
    params.validate()
    variant = select_variant(params.variant)
    if params.integrator == "specular" and variant.startswith("scalar"):
        raise CornersimError(
            f"the specular integrator needs an llvm_* or cuda_* variant; {variant} is scalar "
            "(use --integrator path, or make libLLVM >= 16 available)")
    import mitsuba as mi

    from cornersim.scene import load_scene

    spec = scene_spec(params)
    scene = load_scene(spec, params.integrator)
    integrator = mi.load_dict(integrator_dict(params))
    img = mi.render(scene, integrator=integrator, spp=int(params.samples()), seed=int(params.seed))
    image = np.array(img, dtype=np.float32)
    image = image.reshape(spec.height, spec.width, -1)[..., 0].copy()
    return image, make_label(params, variant)


def make_label(params: RenderParams, variant: str) -> dict[str, Any]:
    """The deterministic label of a render."""
    import drjit
    import mitsuba

    R = params.rotation()
    grid = PixelGrid(int(params.width), int(params.height), params.pixel_mm,
                     float(params.center[0]), float(params.center[1]))
    n = params.index()
    metal = None if params.coating == "tir" else coatings.metal_index(
        params.coating, params.wavelength_nm)
    return {
        "schema": SCHEMA,
        "angles_deg": {"phi": params.phi_deg, "theta": params.theta_deg,
                       "gamma": params.gamma_deg},
        "R": R.tolist(),
        "t_mm": list(map(float, params.t)),
        "l_mm": params.l,
        "n": n,
        "glass": params.glass,
        "wavelength_nm": params.wavelength_nm,
        "coatings": {"back": params.coating,
                     "entrance": "ar" if params.ar_coating else "uncoated",
                     "metal_index": None if metal is None else [metal.real, metal.imag]},
        "acceptance_deg": params.acceptance_deg,
        "pixel_mm": params.pixel_mm,
        "width": int(params.width),
        "height": int(params.height),
        "image_center_mm": list(map(float, params.center)),
        "beam": {"profile": "gaussian" if params.beam_radius_mm > 0 else "uniform",
                 "radius_1e2_mm": params.beam_radius_mm or None,
                 "center_mm": list(map(float, params.beam_center))},
        "normalisation": "1.0 = the whole incident beam returned losslessly",
        "ideal_polygon": ideal_polygon_label(R, params.l, n, np.asarray(params.t[:2]), grid),
        "spp": int(params.samples()),
        "integrator": params.integrator,
        "round_trips": int(params.round_trips),
        "refine": int(params.refine) if params.integrator == "specular" else None,
        "variant": variant,
        "versions": {"cornersim": __version__, "mitsuba": mitsuba.__version__,
                     "drjit": drjit.__version__},
        "seed": int(params.seed),
    }


def params_dict(params: RenderParams) -> dict[str, Any]:
    """The parameters as a plain dict (for logs)."""
    return asdict(params)
