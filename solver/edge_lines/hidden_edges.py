"""A hexagon's short edges hidden by the dark bands, completed from the band lines.

On a chamfered corner a dark band (the image of a dihedral edge, :mod:`solver.edge_lines.bands`)
crosses each of the hexagon's two shortest edges near its middle: the short edges are where
one triangle of the construction (:mod:`solver.edge_lines.polygon`) cuts off a vertex of
the other, and the band is the line from that vertex through the centroid. The polygon's
edge fits leave the band's pixels out (:func:`solver.measure.measure_polygon`'s
``exclude``), so a short edge (about 20 px at 0.03 mm, l = 12.1 mm, theta near 30 deg) loses
every column, or the band splits its outline, and the measurement keeps four edges: a
parallelogram to the seed's methods.

The missing pair follows from the four edges and the bands. With edges ``i`` and ``i + 1``
of the four meeting at the cut-off vertex ``C`` of one triangle (``C`` lies on a band line,
which picks the pair of corners), that triangle's other vertices are ``D`` on line ``i`` and
``E`` on line ``i + 1``, each on one of the two other band lines: on line ``i`` the band
through ``D`` meets it farther from ``C`` than the other band (which meets the side ``CD``
between ``C`` and ``D``, since it passes through ``E`` and the interior centroid). The
missing side is the line ``DE``; the opposite corner gives the other triangle's. The entrance
face's border moves the edges inward about the face's centre, not about ``C``
(:func:`solver.edge_lines.polygon.border_shift`): the lines are moved out before and the
completed ones back in after. The completed edges' covariances are the first-order
propagation of the four edges' and the bands' (angle, offset) covariances.

A completed edge that does not cut its corner means the polygon is a true parallelogram; one
not shorter than the four measured edges, that the bands and the edges disagree (every band
crosses an opposite pair of edges, and only the shortest pair loses all its columns, or its
outline, which the band can split where it crosses: a 42-px pair so lost at 0.03 mm):
both are refused.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import CubeCorner
from solver.edge_lines.polygon import _intersect, border_shift
from solver.errors import SolverError
from solver.measure.measurement import EdgeFit, PolygonMeasurement, _vertices

#: Largest distance (pixels) of the cut-off corner from its band line: a corner of the
#: measured edges is on a band to the edges' and band's errors (0.001 px on the renders of
#: bench_edge_lines_rendered poses 9 and 17); the parallelogram's other two corners are about
#: a short edge's length or more from every band (56 and 142 px there).
CORNER_ON_BAND_PX = 3.0


@dataclass(frozen=True)
class CompletedHexagon:
    """Six edge lines: four measured and two completed from the band lines.

    Attributes
    ----------
    angles, offsets : ndarray, shape (6,)
        Outward normal azimuths (radians, [0, 2 pi), counter-clockwise) and offsets (mm).
    covs : ndarray, shape (6, 2, 2)
        Covariances of (angle, offset).
    completed : tuple of int
        Indices (into the six) of the two completed edges.
    lengths_px : ndarray, shape (2,)
        Lengths of the completed edges in the hexagon, pixels.
    """

    angles: NDArray[np.float64]
    offsets: NDArray[np.float64]
    covs: NDArray[np.float64]
    completed: tuple[int, int]
    lengths_px: NDArray[np.float64]


def _line_through(p: NDArray, q: NDArray, inside: NDArray) -> tuple[float, float]:
    """(normal azimuth in [0, 2 pi), offset) of the line through ``p`` and ``q``, its normal
    pointing away from ``inside``."""
    d = q - p
    nrm = np.array([d[1], -d[0]]) / np.hypot(d[0], d[1])
    if nrm @ (inside - p) > 0:
        nrm = -nrm
    return float(np.mod(np.arctan2(nrm[1], nrm[0]), 2 * np.pi)), float(nrm @ p)


def _complete_lines(ang: NDArray, off: NDArray, band_ang: NDArray, band_off: NDArray,
                    centroid: NDArray, cube: CubeCorner, pair: int
                    ) -> tuple[NDArray, NDArray]:
    """The two missing lines (angles, offsets) for the corners ``X(pair, pair + 1)`` and
    ``X(pair + 2, pair + 3)`` of the four lines; NaN where a band assignment fails."""
    shift = border_shift(ang, centroid, cube) if cube.entrance_chamfer_mm > 0 else 0.0
    o = off + shift
    bl = np.stack([band_ang, band_off], -1)
    out_a, out_o = np.full(2, np.nan), np.full(2, np.nan)
    for k, i in enumerate((pair, pair + 2)):
        i, j = i % 4, (i + 1) % 4
        C = _intersect(ang, o, i, j)
        on = np.abs(np.cos(band_ang) * C[0] + np.sin(band_ang) * C[1] - band_off)
        others = [b for b in range(3) if b != int(np.argmin(on))]
        far = []
        for side in (i, j):
            pts = [_intersect(np.array([ang[side], bl[b, 0]]), np.array([o[side], bl[b, 1]]),
                              0, 1) for b in others]
            dist = [np.hypot(*(p - C)) for p in pts]
            far.append((others[int(np.argmax(dist))], pts[int(np.argmax(dist))]))
        if far[0][0] == far[1][0]:
            continue  # both vertices on one band: not this triangle's corner
        out_a[k], out_o[k] = _line_through(far[0][1], far[1][1], centroid)
    if cube.entrance_chamfer_mm > 0 and np.all(np.isfinite(out_a)):
        out_o = out_o - border_shift(out_a, centroid, cube)
    return out_a, out_o


def complete_hexagon(angles: ArrayLike, offsets: ArrayLike, covs: ArrayLike,
                     centroid: ArrayLike, band_angles: ArrayLike, band_offsets: ArrayLike,
                     band_covs: ArrayLike, cube: CubeCorner,
                     pixel_mm: float, step: float = 1e-7) -> CompletedHexagon:
    """The hexagon of four measured edges whose other two the dark bands hid.

    Parameters
    ----------
    angles, offsets : array_like, shape (4,)
        The measured edges, counter-clockwise (normal azimuths, radians; offsets, mm).
    covs : array_like, shape (4, 2, 2)
        Their (angle, offset) covariances.
    centroid : array_like, shape (2,)
        Centre of symmetry of the four edges, mm.
    band_angles, band_offsets : array_like, shape (3,)
        Normal azimuths (radians) and offsets (mm) of the three bands' centre lines.
    band_covs : array_like, shape (3, 2, 2)
        Their (angle, offset) covariances.
    cube : CubeCorner
    pixel_mm : float
        Pixel pitch, mm.
    step : float
        Central-difference step of the covariance propagation (radians or mm).

    Raises
    ------
    SolverError
        No corner lies on a band, the completed edges do not cut the polygon (a true
        parallelogram), or they are not shorter than the measured edges.
    """
    ang, off = np.asarray(angles, float), np.asarray(offsets, float)
    c = np.asarray(centroid, float)
    ba, bo = np.asarray(band_angles, float), np.asarray(band_offsets, float)
    if ang.shape != (4,) or off.shape != (4,) or ba.shape != (3,) or bo.shape != (3,):
        raise SolverError("completing hidden edges needs four edges and three bands")
    shift = border_shift(ang, c, cube) if cube.entrance_chamfer_mm > 0 else 0.0
    o = off + shift
    miss = []
    for pair in (0, 1):  # which pair of opposite corners the hidden edges cut
        corners = [_intersect(ang, o, i % 4, (i + 1) % 4) for i in (pair, pair + 2)]
        miss.append(max(float(np.min(np.abs(np.cos(ba) * p[0] + np.sin(ba) * p[1] - bo)))
                        for p in corners))
    pair = int(np.argmin(miss))
    if not miss[pair] <= CORNER_ON_BAND_PX * pixel_mm:
        raise SolverError(
            "this polygon is a parallelogram and none of its corners lies on a dark band "
            f"(nearest {min(miss) / pixel_mm:.2g} px): no hidden edges to complete "
            "(use --method lsq)")
    new_a, new_o = _complete_lines(ang, off, ba, bo, c, cube, pair)
    if not np.all(np.isfinite(new_a)):
        raise SolverError("the hidden edges cannot be completed: the dark bands do not meet "
                          "the polygon's sides as a cube corner's do (use --method lsq)")
    six_a = np.concatenate([ang, new_a])
    six_o = np.concatenate([off, new_o])
    order = np.argsort(six_a)
    six_a, six_o = six_a[order], six_o[order]
    done = tuple(int(np.flatnonzero(order == k)[0]) for k in (4, 5))
    lengths = np.array([_edge_length(six_a, six_o, k) for k in done]) / pixel_mm
    if not np.all(lengths > 0):
        raise SolverError("this polygon is a parallelogram: the edges completed from the dark "
                          "bands do not cut it (use --method lsq)")
    kept = [_edge_length(six_a, six_o, k) / pixel_mm for k in range(6) if k not in done]
    if np.any(lengths >= min(kept)):
        raise SolverError(
            f"the edges completed from the dark bands would be {lengths.max():.1f} px long, "
            f"not shorter than the measured ones ({min(kept):.1f} px): the bands hide only "
            "a hexagon's shortest pair, so the bands and the edges disagree (use --method lsq)")
    # First-order covariance of the two completed lines from the 4 edges' and 3 bands'.
    x0 = np.concatenate([ang, off, ba, bo])
    J = np.zeros((4, 14))
    for m in range(14):
        d = np.zeros(14)
        d[m] = step
        lines = []
        for x in (x0 + d, x0 - d):
            a2, o2 = _complete_lines(x[:4], x[4:8], x[8:11], x[11:], c, cube, pair)
            lines.append(np.concatenate([a2, o2]))
        diff = lines[0] - lines[1]
        diff[:2] = np.angle(np.exp(1j * diff[:2]))
        J[:, m] = diff / (2 * step)
    cin = np.zeros((14, 14))
    for i, cv in enumerate(np.asarray(covs, float)):
        cin[np.ix_([i, 4 + i], [i, 4 + i])] = cv
    for i, cv in enumerate(np.asarray(band_covs, float)):
        cin[np.ix_([8 + i, 11 + i], [8 + i, 11 + i])] = cv[:2, :2]
    cout = J @ cin @ J.T
    six_c = np.concatenate([np.asarray(covs, float), np.zeros((2, 2, 2))])[order]
    for k, idx in zip(done, (0, 1), strict=True):
        six_c[k] = cout[np.ix_([idx, 2 + idx], [idx, 2 + idx])]
    return CompletedHexagon(six_a, six_o, six_c, done, lengths)


def _edge_length(a: NDArray, o: NDArray, k: int) -> float:
    """Signed length (mm) of edge ``k`` of six counter-clockwise lines: from its intersection
    with edge ``k - 1`` to that with edge ``k + 1`` (negative: it does not cut the polygon)."""
    v = _vertices(a, o)  # vertex i ends edge i
    t = np.array([-np.sin(a[k]), np.cos(a[k])])  # counter-clockwise along the edge
    return float(t @ (v[k] - v[k - 1]))


def complete_measurement(m: PolygonMeasurement, cube: CubeCorner, pixel_mm: float
                         ) -> tuple[PolygonMeasurement, str | None]:
    """``m`` itself and no note, or, for a parallelogram measured with the dark bands
    (``m.bands``), the hexagon with its two hidden edges completed (:func:`complete_hexagon`)
    and a note naming them. The seed's methods (``--method paper`` and ``edge-lines --lines
    polygon``) need the six edges; ``lsq`` fits the four measured.

    A hexagon through the optics whose short pair the optics do not resolve (``resolved``
    False for an opposite pair: fitted as cuts of the corners, :mod:`solver.imagefit.cuts`,
    their lines nuisance parameters, 20 deg off at bench_edge_lines_rendered --optics
    diffraction pose 6, 6.2-px edges) is completed the same way from its four resolved edges.

    Raises
    ------
    SolverError
        As :func:`complete_hexagon` (a true parallelogram among them).
    """
    if m.frame_edges or m.bands is None:
        return m, None
    resolved = getattr(m, "resolved", None)
    why = "hidden by the dark bands"
    if m.n_edges == 6 and resolved is not None and not all(resolved):
        lost = [i for i in range(6) if not resolved[i]]
        if len(lost) != 2 or lost[1] - lost[0] != 3:
            return m, None
        from solver.imagefit.result import _centroid

        kept = [e for i, e in enumerate(m.edges) if resolved[i]]
        a4 = np.array([e.angle for e in kept])
        o4 = np.array([e.offset for e in kept])
        four = PolygonMeasurement(kept, _vertices(a4, o4), _centroid(a4, o4), m.bright, m.dark,
                                  m.noise_bright, m.noise_dark, bands=m.bands)
        why = "not resolved by the optics"
    elif m.n_edges == 4:
        four = m
    else:
        return m, None
    bands = m.bands.bands
    h = complete_hexagon(four.line_angles, four.line_offsets, four.line_covs, four.centroid,
                         [b.angle for b in bands], [b.offset for b in bands],
                         [b.cov for b in bands], cube, pixel_mm)
    vertices = _vertices(h.angles, h.offsets)
    measured = iter(four.edges)
    edges = []
    for k in range(6):
        if k in h.completed:
            mid = 0.5 * (vertices[k] + vertices[k - 1])
            length = float(h.lengths_px[h.completed.index(k)])
            edges.append(EdgeFit(float(h.angles[k]), float(h.offsets[k]), h.covs[k], mid,
                                 length, 0, float("nan")))
        else:
            edges.append(next(measured))
    note = (f"edges {h.completed[0]} and {h.completed[1]} ({h.lengths_px.max():.1f} px, {why})"
            " completed from the band lines")
    if four is m:
        return replace(m, edges=edges, vertices=vertices), note
    # A plain measurement (the optical fit's joint covariance and cut flags were the old
    # lines'), centred by the four resolved edges, as a hidden pair's hexagon is.
    return replace(four, edges=edges, vertices=vertices), note
