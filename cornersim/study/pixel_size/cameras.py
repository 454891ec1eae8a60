"""The datasheet camera sweep: real sensor classes behind telecentric lenses of several
magnifications, each turned into an object-space pitch and bounded through the optics.

The values are **representative of each sensor class** (orders of magnitude typical of
published EMVA 1288 sheets of such sensors), not any vendor's claim for a product. A camera of
sensor pitch ``s`` behind a lens of magnification ``m`` samples the object at ``p = s / m``;
the object-side NA is held at the study's measured NA (a lens family with one object-side
stop), so only the sampling, the full well, the read noise and the ADC change.

Two exposures per camera:

``well``
    The light is plentiful (a laser): the exposure fills a lit pixel to :data:`WELL_FILL` of
    the camera's full well.
``scene``
    The default sensor preset's light per mm^2 of object (its photons at 0.02 mm, scaled with
    the pixel area at the object) with the camera's quantum efficiency, capped at the same
    :data:`WELL_FILL`: fine sampling then spreads the same light over more pixels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: Fraction of the full well a lit pixel is exposed to (headroom for the PRNU and the ghosts).
WELL_FILL = 0.7
#: Object pitch (mm) at which the default preset's photons per pixel are given.
SCENE_REFERENCE_MM = 0.02


@dataclass(frozen=True)
class Camera:
    """One sensor class (representative datasheet values).

    Attributes
    ----------
    name : str
    pitch_um : float
        Sensor pixel pitch, micrometres.
    full_well_e : float
        Saturation capacity, electrons.
    read_e : float
        Temporal read noise, electrons RMS.
    bits : int
        ADC depth; the gain maps the full well onto the ADC's range.
    qe : float
        Quantum efficiency at 632.8 nm.
    """

    name: str
    pitch_um: float
    full_well_e: float
    read_e: float
    bits: int
    qe: float

    def quant_e(self) -> float:
        """Electrons per DN: the full well over the ADC's range."""
        return self.full_well_e / (2 ** self.bits - 1)

    def to_dict(self) -> dict[str, Any]:
        """The camera as JSON-ready values."""
        return {"name": self.name, "pitch_um": self.pitch_um, "full_well_e": self.full_well_e,
                "read_e": self.read_e, "bits": self.bits, "qe": self.qe,
                "quant_e": self.quant_e()}


#: The sweep's sensor classes (representative values, not vendor claims).
CAMERAS = (
    Camera("2.2 um rolling-shutter CMOS (5 MP class)", 2.2, 6000.0, 5.0, 12, 0.45),
    Camera("3.45 um global-shutter CMOS (5 MP class)", 3.45, 10500.0, 2.5, 12, 0.6),
    Camera("5.86 um global-shutter CMOS (2.3 MP class)", 5.86, 30000.0, 6.5, 12, 0.6),
    Camera("6.5 um scientific CMOS", 6.5, 30000.0, 1.6, 16, 0.7),
    Camera("7.4 um interline CCD", 7.4, 40000.0, 12.0, 14, 0.4),
)


def object_pitch_mm(camera: Camera, magnification: float) -> float:
    """Object-space pitch, mm, of ``camera`` behind a lens of ``magnification``."""
    return round(camera.pitch_um * 1e-3 / magnification, 9)


def chosen(numbers: tuple[int, ...]) -> list[Camera]:
    """The cameras of :data:`CAMERAS` numbered ``numbers`` (1-based, table order)."""
    return [CAMERAS[k - 1] for k in sorted(numbers)]


def camera_pitches(magnifications: tuple[float, ...], numbers: tuple[int, ...]) -> list[float]:
    """Every object pitch (mm) of the sweep."""
    return [object_pitch_mm(c, m) for c in chosen(numbers) for m in magnifications]


def lit_electrons(camera: Camera, pitch_mm: float, level: float, scene_photons: float
                  ) -> dict[str, float]:
    """Electrons of a lit pixel under the two exposures.

    Parameters
    ----------
    camera : Camera
    pitch_mm : float
        Object pitch, mm.
    level : float
        Lit irradiance of the image (the return's transmission, ~0.92).
    scene_photons : float
        Photons per pixel at irradiance 1 at :data:`SCENE_REFERENCE_MM` (the default preset's).

    Returns
    -------
    dict
        ``well`` and ``scene``, electrons.
    """
    cap = WELL_FILL * camera.full_well_e
    scene = camera.qe * scene_photons * (pitch_mm / SCENE_REFERENCE_MM) ** 2 * level
    return {"well": cap, "scene": min(cap, scene)}
