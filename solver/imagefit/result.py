"""The whole-polygon fit's result: :class:`OpticsPolygonMeasurement` from the fitted parameters."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from solver.imagefit.frame_cut import frame_cut
from solver.imagefit.lines import intersect, polygon_tags
from solver.measure import EdgeFit, PolygonMeasurement
from solver.measure.measurement import _vertices


@dataclass(frozen=True)
class OpticsPolygonMeasurement(PolygonMeasurement):
    """A :class:`PolygonMeasurement` from the whole-polygon optical fit.

    Attributes (besides the parent's)
    ---------------------------------
    line_cov_full : ndarray, shape (2 k, 2 k)
        Covariance of ``(angle_0, offset_0, angle_1, ...)`` in the order of ``edges``.
    chi2 : float
        Weighted sum of squared residuals over the region; ``dof`` degrees of freedom.
    dof : int
    iterations : int
    region : tuple of int
        ``(u0, v0, width, height)`` of the fitted pixels.
    ghost : float, (float, float) or None
        The ghost's weight in the model: ``g`` (incoherent) or the fitted ``(u, v)``
        (coherent in focus, :meth:`OpticalModel.unit_image`; defocused, ``(u, w)`` of the
        complex amplitude ``c = u + i w``, :mod:`solver.imagefit.defocus_coherent`); None
        without a ghost.
    resolved : tuple of bool
        Per edge (in the order of ``edges``): False for the lines of an unresolved short pair,
        fitted as cuts of the corners (:mod:`solver.imagefit.cuts`): nuisance parameters whose
        linearised covariance does not describe their error, left out of the inversion
        (:func:`solver.solve.features_of`).
    """

    line_cov_full: NDArray[np.float64]
    chi2: float
    dof: int
    iterations: int
    region: tuple[int, int, int, int]
    ghost: float | tuple[float, float] | None = None
    resolved: tuple[bool, ...] | None = None


def _centroid(ang: NDArray, off: NDArray) -> NDArray[np.float64]:
    """Least-squares centre of symmetry from the opposite line pairs (mm)."""
    half = len(ang) // 2
    u = np.stack([np.cos(ang[:half]) - np.cos(ang[half:]),
                  np.sin(ang[:half]) - np.sin(ang[half:])], -1)
    rhs = off[:half] - off[half:]
    return np.linalg.lstsq(u, rhs, rcond=None)[0]


def fit_result(th, cov, chi2, inband, it, region, S, r, grid, s_b2, gain, var_q, k, ghost, n_c,
            resolved, cut=None):
    """The measurement of the fitted parameters; of a frame-cut polygon (``cut``) only its
    fitted lines, ``frame_edges`` the border's sides that cut it, the centroid NaN (as
    :func:`solver.measure.measure_polygon` reports a cut polygon)."""
    n = inband.size
    ang = np.mod(th[0:2 * k:2], 2 * np.pi)
    off = th[1:2 * k:2]
    a, b = th[2 * k], th[2 * k + 1]
    order = np.argsort(ang)
    roll = int(order[0])  # a cyclic rotation keeps consecutive lines adjacent
    idx = np.roll(np.arange(k), -roll)
    ang, off = ang[idx], off[idx]
    pidx = np.stack([2 * idx, 2 * idx + 1], -1).ravel()
    cov_lines = cov[np.ix_(pidx, pidx)]
    verts, _ = intersect(ang, off, polygon_tags(k), k)
    p = grid.pixel_mm
    u0, v0, w, h = region
    uu, vv = np.meshgrid(np.arange(u0, u0 + w) + 0.5, np.arange(v0, v0 + h) + 0.5)
    xy = grid.pixel_to_world(np.stack([uu.ravel()[inband], vv.ravel()[inband]], -1))
    dist = np.abs(xy @ np.stack([np.cos(ang), np.sin(ang)]) - off)
    nearest = np.argmin(dist, axis=1)
    level = np.maximum(a * S, 0.0)
    wr2 = r * r / (s_b2 + gain * level + var_q + (1e-6 * abs(a)) ** 2)
    mids = 0.5 * (verts + np.roll(verts, 1, axis=0))
    lengths = np.linalg.norm(verts - np.roll(verts, 1, axis=0), axis=1)
    shown = np.ones(k, bool)
    if cut is not None:  # the fitted lines' edges in the frame
        shown = cut.visible[idx]
        seen = frame_cut(ang, off, grid, 0.0)
        if seen is not None and seen.frame_sides:
            mids, lengths = seen.midpoints_mm, seen.lengths_mm
    edges = []
    for i in np.flatnonzero(shown):
        sel = nearest == i
        edges.append(EdgeFit(float(ang[i]), float(off[i]), cov_lines[2 * i:2 * i + 2,
                                                                      2 * i:2 * i + 2].copy(),
                             mids[i], float(lengths[i] / p), int(sel.sum()),
                             float(wr2[sel].sum())))
    keep = np.stack([2 * np.flatnonzero(shown), 2 * np.flatnonzero(shown) + 1], -1).ravel()
    common = dict(bright=float(a + b), dark=float(b),
                  noise_bright=float(np.sqrt(s_b2 + gain * max(a, 0.0))),
                  noise_dark=float(np.sqrt(s_b2)), line_cov_full=cov_lines[np.ix_(keep, keep)],
                  chi2=float(chi2), dof=int(n - 2 * shown.sum() - 2 - n_c),
                  iterations=int(it), region=tuple(int(x) for x in region), ghost=ghost,
                  resolved=tuple(bool(x) for x in resolved[idx][shown]))
    if cut is None:
        return OpticsPolygonMeasurement(edges=edges, vertices=verts,
                                        centroid=_centroid(ang, off), **common)
    return OpticsPolygonMeasurement(edges=edges, vertices=_vertices(ang[shown], off[shown]),
                                    centroid=np.full(2, np.nan), frame_edges=cut.frame_sides,
                                    frame=grid,
                                    **common)
