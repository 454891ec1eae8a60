"""Path classes of the returned light and their optical path lengths (pure numpy).

The specular integrator's chain (:mod:`cornersim.render.chain`) records a leaf at every hit;
hit ``4 m`` is the ``m``-th arrival at the entrance face from inside, after ``m`` trips to the
apex. The light that leaves there after an odd number of trips travels exactly along +z
(retro-reflected). Classes (docs/renderer.md, "Path classes"):

* ``"primary"``: one trip (hit 4), level ``T^2 prod R_k``;
* ``"ghost"``: three trips (hit 12): two internal reflections at the entrance face, level
  ``T^2 R^2 prod R_k prod R_k'``, on ``H cap (H + s)``, ``s = 2 (B - B')``;
* ``"rest"``: every other leaf (the front glint and the even trips, accepted only for
  ``theta < acceptance / 2``; five and more trips when ``round_trips >= 5``; leaks through
  the back faces; the diffuse chamfer strips' light, :mod:`cornersim.render.diffuse`, in
  the slot after the last hit).

Optical path length (:func:`path_opl_mm`). Every trip from a point ``X`` of the entrance face
along a direction ``d`` towards the apex ends at ``2 B - X`` (the point reflection about ``B``,
where the apex ray along ``d`` meets the face) after the glass path ``2 l / cos theta_t``,
whatever ``X``. With the phase reference the world plane ``z = 0`` (incoming wave travelling
-z, outgoing +z), the OPL of the ``m``-trip return (``m`` odd) is the same for every ray:

    OPL_m = 2 l (m n cos theta_t - cos theta) - 2 t_z

(``theta`` the incidence angle on the entrance face, ``theta_t`` the refracted one,
``t_z`` the apex's world z). The ghost's excess over the primary is ``4 n l cos theta_t``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: The path classes, in the order the renderer returns them.
PATH_CLASSES = ("primary", "ghost", "rest")
#: Trips to the apex of the classes whose light is one plane wave along +z.
CLASS_TRIPS = {"primary": 1, "ghost": 3}


def class_slots(name: str, round_trips: int) -> tuple[int, ...]:
    """The chain's hit numbers (slots) whose leaves make up the class ``name``.

    Parameters
    ----------
    name : str
        One of :data:`PATH_CLASSES`.
    round_trips : int
        The render's round trips (the chain has hits ``0 .. 4 round_trips``).
    """
    if name not in PATH_CLASSES:
        raise ValueError(f"path class must be one of {', '.join(PATH_CLASSES)}, not {name!r}")
    hits = range(1 + 4 * int(round_trips))
    own = {c: 4 * m for c, m in CLASS_TRIPS.items() if 4 * m in hits}
    if name == "rest":  # ... and the diffuse chamfer strips' leaf, the slot after the hits
        return tuple(h for h in hits if h not in own.values()) + (len(hits),)
    return (own[name],) if name in own else ()


def incidence_cosines(R: Any, n: float) -> tuple[float, float]:
    """``cos theta`` (beam on the entrance face) and ``cos theta_t`` (refracted), float64.

    ``R`` is the body-to-world rotation; the entrance face's outward normal is ``R[:, 2]`` and
    the beam travels along world -z, so ``cos theta = R[2, 2]``.
    """
    c = float(np.asarray(R, float)[2, 2])
    s2 = max(0.0, 1.0 - c * c)
    return c, math.sqrt(1.0 - s2 / (n * n))


def path_opl_mm(R: Any, l: float, n: float, t_z: float, trips: int) -> float:  # noqa: E741
    """Optical path length (mm) of the ``trips``-trip return, from the world plane ``z = 0``
    down to the cube corner and back to ``z = 0`` (module docstring; ``trips`` odd).

    Parameters
    ----------
    R : array_like, shape (3, 3)
        Body-to-world rotation.
    l : float
        Apex to entrance face, mm.
    n : float
        Glass index.
    t_z : float
        World z of the apex, mm.
    trips : int
        Odd number of trips to the apex (1: the primary, 3: the first ghost).
    """
    if trips < 1 or trips % 2 == 0:
        raise ValueError(f"the OPL is one constant for odd trips only, got {trips}")
    c, ct = incidence_cosines(R, n)
    return 2.0 * l * (trips * n * ct - c) - 2.0 * t_z


def ghost_opd_mm(R: Any, l: float, n: float) -> float:  # noqa: E741
    """The first ghost's optical path in excess of the primary's, ``4 n l cos theta_t``, mm."""
    _, ct = incidence_cosines(R, n)
    return 4.0 * n * l * ct


def class_opl_mm(params: Any) -> dict[str, float]:
    """The optical path length (mm, :func:`path_opl_mm`) of each plane-wave class of a render
    (``"primary"``, ``"ghost"``; the ``"rest"`` has no single one)."""
    R, n = params.rotation(), params.index()
    return {name: path_opl_mm(R, params.l, n, float(params.t[2]), m)
            for name, m in CLASS_TRIPS.items()}


def class_phases_rad(params: Any, wavelength_mm: float) -> dict[str, float]:
    """Phase ``k OPL`` (rad, reduced to ``[0, 2 pi)``) of the plane-wave classes of a render.

    The scalar model of docs/optics.md: no phase from the entrance face's two internal
    reflections (``r_s^2`` and ``r_p^2`` are both > 0 at every angle below the critical one)
    nor from the back faces (each class is given the same back-face phase; the exact TIR
    phases of the ghost's face-mirrored trip differ, docs/optics.md). ``k OPL`` is reduced in
    float64 from ``OPL / lambda``, not from the rounded product ``k OPL``.
    """
    return {name: float(2.0 * math.pi * math.fmod(opl / wavelength_mm, 1.0)) % (2 * math.pi)
            for name, opl in class_opl_mm(params).items()}


def ghost_phase_rad(params: Any, wavelength_mm: float) -> float:
    """The first ghost's phase relative to the primary, ``k 4 n l cos theta_t`` in ``[0, 2 pi)``."""
    waves = ghost_opd_mm(params.rotation(), params.l, params.index()) / wavelength_mm
    return float(2.0 * math.pi * math.fmod(waves, 1.0)) % (2 * math.pi)
