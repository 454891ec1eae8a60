"""Configuration of the pixel-size study: the settings, the exposure rules and the field.

:class:`StudyConfig` holds what the study runs; :func:`sensor_for` applies an exposure rule
(:mod:`cornersim.study.pixel_size` explains both); :func:`layout` sizes the field so that every
pose's polygon keeps the solver's border clearance.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cornersim import schema
from cornersim.errors import CornersimError
from cornersim.render import DEFAULT_REFINE
from cornersim.render.params import DEFAULT_ROUND_TRIPS
from cornersim.schema import Field, param
from solver.cube_corner import DEFAULT_N
from solver.optics.system import DEFAULT_NA, DEFAULT_WAVELENGTH_NM, ILLUMINATIONS

#: The two exposure rules, in report order.
RULES = ("electrons_per_pixel", "photons_per_mm2")
#: What each rule means, for the report.
RULE_TEXT = {
    "electrons_per_pixel": "constant electrons per lit pixel",
    "photons_per_mm2": "constant photons per mm^2 (reference: the largest pitch)",
}
#: Expected log-log slope of the error against the pitch, shot-noise limited
#: (:mod:`cornersim.study.pixel_size`).
EXPECTED_SLOPE = {"electrons_per_pixel": 1.5, "photons_per_mm2": 0.5}
DEFAULT_SIZES = (0.005, 0.01, 0.02, 0.04, 0.08)
#: The two optics of ``--optics``: the ideal geometric image (box pixels) or a
#: diffraction-limited telecentric lens (:class:`solver.optics.OpticalSystem`, in focus).
OPTICS = ("ideal", "diffraction")
#: Numerical apertures of the bound curves (``--na``).
DEFAULT_NAS = (0.005, DEFAULT_NA, 0.02, 0.05)
#: Pitches of the bound curves (``--bound-sizes``), mm: 0.0025 to 0.08 in steps of sqrt(2).
DEFAULT_BOUND_SIZES = (0.0025, 0.0035, 0.005, 0.007, 0.01, 0.014, 0.02, 0.028, 0.04, 0.057,
                       0.08)
#: Camera magnifications of the datasheet sweep (``--magnifications``).
DEFAULT_MAGNIFICATIONS = (0.1, 0.2, 0.5, 1.0)
#: Largest image side the study renders (memory: render, bound and solve of one image).
MAX_SIDE_PX = 6144
#: Clearance (pixels of the largest pitch, plus 3 blur sigmas) the polygon must keep from the
#: field's border: the solver's edge bands (4 px + 3 sigma, slanted) must lie inside the image.
BORDER_PX = 8.0
#: Spawn-key branch of the sensor noise (as :data:`cornersim.dataset.poses.NOISE_STREAM`).
NOISE_STREAM = 1


@dataclass(frozen=True)
class StudyConfig:
    """What the study runs. Lengths in mm, angles in degrees.

    ``field_mm=None`` is the smallest multiple of the largest pitch that holds every pose's
    polygon with the solver's border clearance (:func:`layout`). ``psf_sigma_px`` 0 means box
    pixels only, else a Gaussian PSF of that many pixels at every pitch (>= 0.75). ``refine``
    is the renderer's edge refinement (a power of two); its default splits edge cells exactly
    along their edges, so a larger value costs time without improving the edges. Every field's
    type, range and meaning is declared with :func:`cornersim.schema.param`.
    """

    sizes_mm: tuple[float, ...] = param(
        tuple, DEFAULT_SIZES, "pixel pitches in object space", nonempty=True, unique=True,
        item=Field(kind=float, unit="mm", lo=0.0, lo_open=True))
    n: int = param(float, 12, "poses", integer=True, lo=1)
    l: float = param(float, 4.0, "apex-to-entrance-face distance",  # noqa: E741
                     unit="mm", lo=0.0, lo_open=True)
    index: float = param(float, DEFAULT_N, "refractive index", lo=1.0, lo_open=True)
    field_mm: float | None = param(float, None, "side of the square field (None: the smallest "
                                   "that holds every polygon)", unit="mm", lo=0.0, lo_open=True,
                                   optional=True)
    theta_max_deg: float = param(float, 20.0, "largest tilt of the poses", unit="deg", lo=0.0,
                                 lo_open=True, hi=50.0)
    seed: int = param(float, 0, "seed of poses and noise", integer=True, lo=0)
    sensor: str = param(str, "default", "sensor preset or TOML file (its PSF is replaced)")
    psf_sigma_px: float = param(float, 0.0, "Gaussian PSF at every pitch (0: box pixels)",
                                unit="px", lo=0.75, hi=10.0, also=(0.0,))
    refine: int = param(float, DEFAULT_REFINE, "renderer edge refinement", power_of_two=True)
    optics: str = param(str, "ideal", "imaging optics of the measured points", choices=OPTICS)
    measure_na: float = param(float, DEFAULT_NA, "object-side NA of the measured points "
                              "(--optics diffraction)", lo=0.0, hi=1.0, lo_open=True,
                              hi_open=True)
    nas: tuple[float, ...] = param(
        tuple, DEFAULT_NAS, "NAs of the bound curves", nonempty=True, unique=True,
        item=Field(kind=float, lo=0.0, hi=1.0, lo_open=True, hi_open=True))
    wavelength_nm: float = param(float, DEFAULT_WAVELENGTH_NM, "wavelength", unit="nm", lo=0.0,
                                 lo_open=True)
    illumination: str = param(str, "incoherent", "illumination", choices=ILLUMINATIONS)
    bound_sizes_mm: tuple[float, ...] = param(
        tuple, DEFAULT_BOUND_SIZES, "pitches of the bound curves", nonempty=True, unique=True,
        item=Field(kind=float, unit="mm", lo=0.0, lo_open=True))
    bound_n: int = param(float, 3, "poses of the bound curves and the camera sweep",
                         integer=True, lo=1)
    magnifications: tuple[float, ...] = param(
        tuple, DEFAULT_MAGNIFICATIONS, "camera magnifications", nonempty=True, unique=True,
        item=Field(kind=float, lo=0.0, hi=10.0, lo_open=True))
    cameras: tuple[int, ...] = param(
        tuple, (1, 2, 3, 4, 5), "datasheet cameras swept (numbers in the table, 1-based)",
        unique=True, item=Field(kind=int, lo=1, hi=5))
    measure: bool = param(bool, True, "render and solve the measured points")
    reference_mm: float | None = param(float, None, "pitch at which a lit pixel gets the "
                                       "preset's photons under constant photons per mm^2 "
                                       "(None: the largest of sizes_mm)", unit="mm", lo=0.0,
                                       lo_open=True, optional=True)

    def reference_pitch(self) -> float:
        """The constant-photons reference pitch, mm."""
        return float(max(self.sizes_mm) if self.reference_mm is None else self.reference_mm)
    round_trips: int = param(float, DEFAULT_ROUND_TRIPS, "renderer round trips to the apex "
                             "(1: no ghost)", integer=True, lo=1, hi=10)

    @property
    def diffraction(self) -> bool:
        """Whether the study runs through the diffraction-limited optics."""
        return self.optics == "diffraction"

    def system(self, na: float | None = None) -> Any:
        """The :class:`solver.optics.OpticalSystem` at ``na`` (default ``measure_na``), in focus.

        Defocus is off: the solver's optical model is in focus only (docs/optics.md), so a
        defocused render would measure that model error, not the pixel size.
        """
        from solver.optics import OpticalSystem

        return OpticalSystem(na=float(self.measure_na if na is None else na),
                             wavelength_nm=float(self.wavelength_nm),
                             illumination=self.illumination, defocus=False)

    def validate(self) -> None:
        """Raise a one-line :class:`CornersimError` naming the flag of anything out of range."""
        schema.validate(self, name=schema.flag_names(
            sizes_mm="--sizes", n="-n", theta_max_deg="--theta-max", nas="--na",
            bound_sizes_mm="--bound-sizes", optics="--optics"))
        if self.diffraction and self.psf_sigma_px:
            raise CornersimError("--psf-sigma-px is the ideal instrument's blur; with "
                                 "--optics diffraction the lens sets the blur (--na)")
        if not self.diffraction and not self.measure:
            raise CornersimError("--no-measure leaves nothing to do without --optics "
                                 "diffraction")


def width_px(field_mm: float, p: float) -> int:
    """Pixels per side at pitch ``p`` (the field rounded to whole pixels)."""
    return max(1, int(round(field_mm / p)))


# -- poses, seeds, sensors ----------------------------------------------------------------------

def study_poses(cfg: StudyConfig) -> list[tuple[float, float, float]]:
    """The ``n`` poses (phi, theta, gamma) in degrees, each from ``(seed, index)``."""
    from cornersim.dataset.poses import sample_pose

    dist = {"distribution": "uniform", "theta_min_deg": 0.0, "theta_max_deg": cfg.theta_max_deg}
    return [sample_pose(dist, int(cfg.seed), i) for i in range(int(cfg.n))]


def frame_seed(seed: int, index: int, pixel_mm: float, rule: int) -> int:
    """Sensor-noise seed of one frame, from SeedSequence(seed; index, stream, pitch, rule).

    The pitch enters in units of 0.1 nm, so a pitch's frames do not depend on which other
    pitches are studied.
    """
    ss = np.random.SeedSequence(entropy=int(seed), spawn_key=(
        int(index), NOISE_STREAM, int(round(pixel_mm * 1e7)), int(rule)))
    state = ss.generate_state(2, np.uint32)
    return int(state[0]) << 31 | int(state[1]) >> 1


def base_sensor(cfg: StudyConfig) -> Any:
    """The study's sensor: the named preset with the study's PSF, photons given per pixel."""
    from cornersim.sensor import resolve_sensor

    base = resolve_sensor(cfg.sensor)
    psf = {"psf": "gaussian", "psf_sigma_px": float(cfg.psf_sigma_px)} if cfg.psf_sigma_px \
        else {"psf": "none", "psf_sigma_px": 0.0}
    return dataclasses.replace(base, photons_per_pixel=base.photons_at_unit_irradiance,
                               beam_power_w=None, beam_area_mm2=None, f_number=None, **psf)


def sensor_for(base: Any, rule: str, pixel_mm: float, reference_mm: float,
               noise_free: bool = False) -> Any:
    """The sensor at one pitch under one exposure rule (see :mod:`cornersim.study.pixel_size`)."""
    photons = float(base.photons_per_pixel)
    if rule == "photons_per_mm2":
        photons *= (pixel_mm / reference_mm) ** 2
    elif rule != "electrons_per_pixel":
        raise CornersimError(f"unknown exposure rule {rule!r}")
    return dataclasses.replace(base, photons_per_pixel=photons, pixel_pitch_mm=float(pixel_mm),
                               noise_free=noise_free)


def layout(cfg: StudyConfig, poses: list[tuple[float, float, float]]
           ) -> tuple[float, list[tuple[float, float]]]:
    """The field's side (mm) and each pose's image centre (its ideal polygon's centroid).

    Every polygon must keep :data:`BORDER_PX` (+ 3 blur sigmas) pixels of the largest pitch
    from the border, or the solver cannot measure it there: a given ``field_mm`` that is too
    small, or a field that needs more than :data:`MAX_SIDE_PX` pixels per side, is an error.
    """
    from solver.conventions import rotation_matrix
    from solver.forward import returned_polygon_batch

    centres, half = [], 0.0
    for pose in poses:
        b = returned_polygon_batch(rotation_matrix(*np.deg2rad(pose)), cfg.l, cfg.index)
        if not b.valid[0]:
            raise CornersimError(f"pose {pose} returns no light; lower --theta-max")
        c = b.centroid[0]
        centres.append((float(c[0]), float(c[1])))
        poly = returned_polygon_from_batch(b)
        half = max(half, float(np.max(np.abs(poly - c))))
    all_sizes = all_pitches(cfg)
    p_max = max(cfg.sizes_mm)
    need = 2.0 * (half + (BORDER_PX + 3.0 * cfg.psf_sigma_px) * p_max)
    if cfg.diffraction:  # the PSF's tails: two widths lambda / NA of the measured optics
        need += 4.0 * cfg.wavelength_nm * 1e-6 / cfg.measure_na
    if cfg.field_mm is None:
        field = math.ceil(need / p_max - 1e-9) * p_max
    elif cfg.field_mm < need:
        raise CornersimError(
            f"--field-mm {cfg.field_mm:g} is too small: the polygons need {need:.3g} mm at "
            f"{p_max:g} mm pixels (l = {cfg.l:g} mm)")
    else:
        field = float(cfg.field_mm)
    for p in all_sizes:
        side = width_px(field, p)
        if side > MAX_SIDE_PX:
            raise CornersimError(
                f"a {field:.4g} mm field at {p:g} mm is {side} pixels per side, more than "
                f"{MAX_SIDE_PX}: use a smaller --l or larger --sizes")
    return field, centres


def all_pitches(cfg: StudyConfig) -> tuple[float, ...]:
    """Every pitch the study images: the measured ones and, with diffraction, the bound curves'
    and the camera sweep's."""
    sizes = set(cfg.sizes_mm)
    if cfg.diffraction:
        from cornersim.study.pixel_size.cameras import camera_pitches

        sizes |= set(cfg.bound_sizes_mm)
        sizes |= set(camera_pitches(cfg.magnifications, cfg.cameras))
    return tuple(sorted(sizes))


def returned_polygon_from_batch(batch: Any) -> np.ndarray:
    """Vertices (k, 2) of the first polygon of a :class:`returned_polygon_batch` result."""
    v = np.asarray(batch.vertices[0], float)
    return v[np.all(np.isfinite(v), axis=1)]
