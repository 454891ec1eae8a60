"""Per-sector levels of the returned light for a pose, a source state and analysing elements.

The returned aperture splits into six sectors around the image of the apex ray, one per trip
(the order in which the light meets the back faces). Inside a sector the Jones matrix is
constant (every ray of a trip has the same directions), so the level of the first pass is
one number per sector: ``tr(A J O C O^H J^H A^H)`` with ``C`` the source's coherency matrix
(trace 1: unit irradiance), ``O`` the elements the light crosses going out, ``J`` the trip's
Jones matrix and ``A`` the elements it crosses coming back (docs/polarization.md). Multiple
round trips (ghosts) are not part of this reference.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.pixel_grid import PixelGrid
from solver.polarization.elements import UNPOLARIZED
from solver.polarization.fresnel import amplitudes, power_transmittance
from solver.polarization.jones import TRIPS, trip_interfaces, trip_matrices
from solver.raytrace import trace


def sector_levels(R: ArrayLike, n: float, source: ArrayLike,
                  back_index: complex | None = None, entrance: str = "fresnel",
                  outgoing: ArrayLike | None = None, returning: ArrayLike | None = None
                  ) -> dict[tuple[int, int, int], float]:
    """Irradiance of each sector, relative to the irradiance of the source beam.

    Parameters
    ----------
    R : array_like, shape (3, 3)
        Body-to-world rotation.
    n : float
        Glass index at the wavelength.
    source : array_like, shape (2, 2)
        Coherency matrix of the source (:data:`solver.polarization.elements.UNPOLARIZED`,
        or ``coherency(state)``); its trace is taken as the unit of irradiance.
    back_index : complex, optional
        What lies behind the back faces (``None``: air, TIR; ``n + i k``: a metal).
    entrance : {"fresnel", "ar", "none"}
        The entrance face's model.
    outgoing, returning : array_like, shape (2, 2), optional
        Jones matrices of the elements crossed on the way out and on the way back (identity
        when omitted).

    Returns
    -------
    dict
        ``{trip: level}`` for the six trips of :data:`solver.polarization.jones.TRIPS`.
    """
    C = np.asarray(source, complex)
    C = C / np.trace(C).real
    O = np.eye(2) if outgoing is None else np.asarray(outgoing, complex)  # noqa: E741
    A = np.eye(2) if returning is None else np.asarray(returning, complex)
    out = {}
    for trip, J in trip_matrices(R, n, back_index, entrance).items():
        M = A @ J @ O
        out[trip] = float(np.trace(M @ C @ M.conj().T).real)
    return out


def scalar_level(R: ArrayLike, n: float, back_index: complex | None = None,
                 entrance: str = "fresnel") -> float:
    """The level when s and p powers are averaged at every face (what the renderer does).

    The product of ``(Ts + Tp) / 2`` in, ``(|rs|^2 + |rp|^2) / 2`` at each back face and
    ``(Ts + Tp) / 2`` out. The angle of incidence on face k does not depend on the trip
    (reflections in the other two faces keep the ray's component along e_k), so this level is
    the same for all six sectors.
    """
    faces = trip_interfaces(R, TRIPS[0], n, back_index, entrance)
    backs = faces if entrance == "none" else faces[1:-1]
    level = 1.0
    for face in backs:
        level *= float(0.5 * (np.abs(face.amp.rs) ** 2 + np.abs(face.amp.rp) ** 2))
    if entrance == "fresnel":
        for face in (faces[0], faces[-1]):
            level *= float(np.mean(power_transmittance(face.amp)))
    return level


def scalar_model_error(R: ArrayLike, n: float, back_index: complex | None = None,
                       entrance: str = "fresnel") -> dict[tuple[int, int, int], float]:
    """``(level - scalar) / scalar`` of each sector for unpolarised light: how far the
    renderer's averaged-reflectance level (:func:`scalar_level`) is from the Jones level."""
    s = scalar_level(R, n, back_index, entrance)
    return {trip: (v - s) / s
            for trip, v in sector_levels(R, n, UNPOLARIZED, back_index, entrance).items()}


def sector_of_image_points(R: ArrayLike, cube: CubeCorner, xy: ArrayLike,
                           t: ArrayLike = (0.0, 0.0, 0.0)) -> NDArray[np.int_]:
    """Which trip returns the light seen at image points ``xy`` (world xy, mm).

    The light seen at ``w`` entered at ``2 c - w`` (``c`` the polygon's centroid, the image of
    the apex ray: the cube corner point-reflects the beam about it); the independent ray trace
    (:func:`solver.raytrace.trace`) of that ray gives the faces in order.

    Returns
    -------
    ndarray of int, shape (N,)
        Index into :data:`TRIPS`, or -1 where no first-pass light returns.
    """
    xy = np.atleast_2d(np.asarray(xy, float))
    t = np.asarray(t, float)
    centroid = returned_polygon(R, cube, t[:2]).centroid
    res = trace(R, cube, 2.0 * centroid[None, :] - xy, t)
    ok = res.returned(1e-9) & (res.n_reflections == 3)
    lookup = np.full(27, -1)
    for i, (a, b, c) in enumerate(TRIPS):
        lookup[9 * a + 3 * b + c] = i
    f = np.where(ok[:, None], res.faces[:, :3], 0)
    return np.where(ok, lookup[9 * f[:, 0] + 3 * f[:, 1] + f[:, 2]], -1)


def sector_of_pixels(R: ArrayLike, cube: CubeCorner, grid: PixelGrid,
                     t: ArrayLike = (0.0, 0.0, 0.0)) -> NDArray[np.int_]:
    """Trip index of every pixel lying wholly inside one sector, -1 elsewhere, shape (H, W).

    A pixel counts when its centre and its four corners return by the same trip: a sector is
    the convex intersection of a wedge about the centroid with the convex aperture, so such a
    pixel is entirely inside it (its mean is then that sector's level, up to the renderer's
    ghosts). For a renderer test comparing sector levels with :func:`sector_levels`.
    """
    xs, ys = grid.pixel_centers()
    xe, ye = grid.pixel_edges()  # the corners are shared: trace each once
    X, Y = np.meshgrid(xs, ys)
    centre = sector_of_image_points(R, cube, np.column_stack([X.ravel(), Y.ravel()]), t)
    XE, YE = np.meshgrid(xe, ye)
    corner = sector_of_image_points(R, cube, np.column_stack([XE.ravel(), YE.ravel()]), t)
    centre = centre.reshape(X.shape)
    corner = corner.reshape(XE.shape)
    same = np.ones(X.shape, bool)
    for dv, du in ((0, 0), (0, 1), (1, 0), (1, 1)):
        same &= corner[dv:dv + X.shape[0], du:du + X.shape[1]] == centre
    return np.where(same, centre, -1)


def fresnel_entrance_powers(theta: float, n: float) -> tuple[float, float]:
    """``(Ts, Tp)`` of the entrance face from air at tilt ``theta`` (radians)."""
    return tuple(float(v) for v in power_transmittance(amplitudes(np.cos(theta), 1.0, n)))
