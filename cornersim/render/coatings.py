"""Reflectance of the cube corner's faces: uncoated glass, metal coatings, AR coating.

All reflectances are for unpolarised light, the mean of the s and p power reflectances at each
interface (polarisation is not tracked from face to face; see docs/renderer.md for the size of
that approximation). Transmittance of a lossless dielectric interface is ``1 - R``.

The functions take an ``ops`` namespace (``sqrt``, ``select``, ``maximum``) so that the same
formula runs on numpy arrays (labels, tests) and on Dr.Jit arrays (the integrator).

Metal data
----------
Complex refractive indices ``n + i k`` of silver and aluminium come from the tables that ship
with Mitsuba 3 (``mitsuba/data/ior/Ag.*.spd``, ``Al.*.spd``; their header names the luxpop.com
database, i.e. Palik's Handbook of Optical Constants of Solids), linearly interpolated in
wavelength. The stock path integrator's conductor BSDF is given the same values, so both
integrators see the same metal. At 632.8 nm: Ag 0.1352 + 3.9858 i, Al 1.3729 + 7.6177 i.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from functools import cache
from types import SimpleNamespace

import numpy as np

from cornersim.errors import CornersimError

#: numpy implementations of the operations the formulas need.
NUMPY_OPS = SimpleNamespace(sqrt=np.sqrt, select=np.where, maximum=np.maximum)

#: Back-face coatings the renderer knows.
COATINGS = ("tir", "silver", "aluminium")

#: Mitsuba's table name of each metal coating.
_METAL_TABLE = {"silver": "Ag", "aluminium": "Al"}


def fresnel_dielectric(cos_i, eta, ops=NUMPY_OPS):
    """Unpolarised power reflectance of a smooth dielectric interface.

    Parameters
    ----------
    cos_i : array
        Cosine of the angle of incidence, in [0, 1].
    eta : float or array
        Relative index ``n_transmitted / n_incident``.
    ops : namespace
        ``sqrt``, ``select``, ``maximum`` for the array type.

    Returns
    -------
    array
        ``R`` in [0, 1]; exactly 1 beyond the critical angle (total internal reflection).
    """
    sin2_t = (1.0 - cos_i * cos_i) / (eta * eta)
    tir = sin2_t >= 1.0
    cos_t = ops.sqrt(ops.maximum(1.0 - sin2_t, 0.0))
    rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    r = 0.5 * (rs * rs + rp * rp)
    return ops.select(tir, 1.0 + 0.0 * r, r)


def fresnel_conductor(cos_i, eta, k, ops=NUMPY_OPS):
    """Unpolarised power reflectance of a smooth dielectric-to-metal interface.

    Exact Fresnel equations for a complex relative index ``eta + i k`` (metal index divided by
    the index of the medium the light comes from), written in real arithmetic.

    Parameters
    ----------
    cos_i : array
        Cosine of the angle of incidence, in [0, 1].
    eta, k : float or array
        Real and imaginary parts of the relative complex index.
    ops : namespace
        ``sqrt``, ``select``, ``maximum`` for the array type.
    """
    cos2 = cos_i * cos_i
    sin2 = 1.0 - cos2
    t0 = eta * eta - k * k - sin2
    a2b2 = ops.sqrt(t0 * t0 + 4.0 * eta * eta * k * k)  # |(eta + ik)^2 - sin^2|
    a = ops.sqrt(ops.maximum(0.5 * (a2b2 + t0), 0.0))
    t1 = a2b2 + cos2
    t2 = 2.0 * cos_i * a
    rs = (t1 - t2) / (t1 + t2)
    t3 = cos2 * a2b2 + sin2 * sin2
    t4 = t2 * sin2
    rp = rs * (t3 - t4) / (t3 + t4)
    return 0.5 * (rs + rp)


def _mitsuba_ior_dir() -> str:
    module = sys.modules.get("mitsuba")
    origin = getattr(module, "__file__", None)
    if origin is None:
        spec = importlib.util.find_spec("mitsuba")  # locates the package without importing it
        origin = spec.origin if spec is not None else None
    if origin is None:
        raise CornersimError("metal coatings need the mitsuba package (its data/ior tables)")
    return os.path.join(os.path.dirname(origin), "data", "ior")


@cache
def _table(name: str) -> tuple[np.ndarray, np.ndarray]:
    path = os.path.join(_mitsuba_ior_dir(), name)
    try:
        data = np.loadtxt(path, comments="#")
    except OSError as exc:
        raise CornersimError(f"cannot read the metal data table {path}: {exc}") from exc
    return data[:, 0], data[:, 1]


def metal_index(coating: str, wavelength_nm: float) -> complex:
    """Complex refractive index ``n + i k`` of a metal coating at ``wavelength_nm``.

    Parameters
    ----------
    coating : {"silver", "aluminium"}
    wavelength_nm : float
        Vacuum wavelength, nm; must lie inside the table.
    """
    if coating not in _METAL_TABLE:
        raise CornersimError(f"{coating!r} is not a metal coating; metals: silver, aluminium")
    table = _METAL_TABLE[coating]
    lam_n, n = _table(f"{table}.eta.spd")
    lam_k, k = _table(f"{table}.k.spd")
    lo, hi = max(lam_n[0], lam_k[0]), min(lam_n[-1], lam_k[-1])
    if not lo <= wavelength_nm <= hi:
        raise CornersimError(
            f"wavelength {wavelength_nm} nm is outside the {coating} data ({lo:.0f}-{hi:.0f} nm)"
        )
    return complex(np.interp(wavelength_nm, lam_n, n), np.interp(wavelength_nm, lam_k, k))


def back_face_reflectance(coating: str, cos_i, n_glass: float, wavelength_nm: float):
    """Reflectance (numpy) of a back face hit from inside the glass.

    ``tir``: the uncoated glass-air interface (1 beyond the critical angle); a metal: the
    glass-metal interface.
    """
    if coating == "tir":
        return fresnel_dielectric(np.asarray(cos_i, float), 1.0 / n_glass)
    m = metal_index(coating, wavelength_nm)
    return fresnel_conductor(np.asarray(cos_i, float), m.real / n_glass, m.imag / n_glass)


def check_coating(coating: str) -> str:
    """Validate a back-face coating name and return it."""
    if coating not in COATINGS:
        raise CornersimError(f"unknown coating {coating!r}; choose one of {', '.join(COATINGS)}")
    return coating
