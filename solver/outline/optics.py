"""The outline model's image through diffraction-limited incoherent optics, with defocus.

The image of a pose is made as the renderer's optics stage makes it from a render
(``cornersim.optics.form_image``, docs/optics.md), but from the exact geometry instead of
Mitsuba's sub-pixels:

1. the exact coverage of the model's region less its dark bands
   (:func:`solver.outline.model.parts_coverage`) on a grid ``k`` times finer than the pixels,
   ``k`` from ``lambda / NA`` (:func:`solver.optics.supersampling_factor`, the renderer's rule): the
   sub-pixel means of the geometric image;
2. the tilted face's defocus at every sub-pixel (:func:`solver.optics.depth.defocus_map`) and
   the transfer interpolated in depth at Chebyshev nodes
   (:func:`solver.optics.depth_expansion`): the spectrum
   ``sum_m c_m(f) FFT[T_m(s(z(x))) c(x)]`` (source-side, the renderer's expansion);
3. the sub-pixel box divided out, the pixel's active area ``sinc(a fx) sinc(a fy)``
   (``a = p sqrt(fill_factor)``) multiplied in, and the band-limited result sampled at the pixel
   centres (the band ``|f| < 2 NA / lambda`` folded onto the pixel grid's DFT).

The frame sits in a periodic window ``pad_px`` pixels larger on every side (the light's tails
wrap round from the copies beyond it: :data:`PAD_PX`). A move of the apex by ``dt`` moves the
region, its bands and its depth map by ``dt``, so the image of a shifted apex is the same
spectrum times ``exp(-2 pi i f . dt)`` (:meth:`OpticsFrame.image`'s ``shift``), exact in the
periodic window: apex steps cost one small inverse FFT.

Incoherent light only (coherent light is not linear in the coverage: refused).
Lengths mm, frequencies cycles/mm.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import scipy.fft as sfft
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import CubeCorner
from solver.edge_lines.band_image import clip_half_plane
from solver.errors import SolverError
from solver.imagefit.ghost import first_ghost
from solver.optics import OpticalSystem, depth_expansion, supersampling_factor
from solver.optics.depth import defocus_map, face_defocus_mm
from solver.outline.model import (
    SparsePixels,
    polygon_coverage_at,
    region_parts,
)
from solver.pixel_grid import PixelGrid

#: Padding of the periodic window, pixels each side. The in-focus PSF holds ``~2 / (pi v)`` of
#: its energy beyond ``v = k NA r``; copies ``2 pad`` away bring back ~0.4 % of the light at
#: 64 px of 0.03 mm, smooth over the frame (``1e-4`` of the bright level on the round cut of
#: the tests, measured against 192 px: docs/cube_corners.md).
PAD_PX = 64
#: The depth range of the expansion is the region's at the reference pose widened by this
#: (mm) each side, so that the fit's poses stay inside it.
DEPTH_MARGIN_MM = 0.05


def convex_intersection(P: NDArray[np.float64], Q: NDArray[np.float64]) -> NDArray[np.float64]:
    """The intersection of two convex ccw polygons (k, 2) and (m, 2), ccw (may be empty).

    Its vertices are those of each inside the other and the crossings of their edges, sorted
    by angle about their mean (vectorised: ``O(k m)`` arrays, no clipping loop).
    """
    def inside(pts, poly):
        e = np.roll(poly, -1, axis=0) - poly
        w = pts[:, None, :] - poly[None, :, :]
        return np.all(e[None, :, 0] * w[..., 1] - e[None, :, 1] * w[..., 0] >= 0.0, axis=1)

    a, b = P, np.roll(P, -1, axis=0)
    c, d = Q, np.roll(Q, -1, axis=0)
    r = (b - a)[:, None, :]
    q = (d - c)[None, :, :]
    den = r[..., 0] * q[..., 1] - r[..., 1] * q[..., 0]
    w = c[None, :, :] - a[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (w[..., 0] * q[..., 1] - w[..., 1] * q[..., 0]) / den
        v = (w[..., 0] * r[..., 1] - w[..., 1] * r[..., 0]) / den
    hit = (den != 0) & (u >= 0) & (u <= 1) & (v >= 0) & (v <= 1)
    cross = a[:, None, :][np.nonzero(hit)[0], 0] + u[hit][:, None] * r[np.nonzero(hit)[0], 0]
    pts = np.concatenate([P[inside(P, Q)], Q[inside(Q, P)], cross])
    if len(pts) < 3:
        return np.zeros((0, 2))
    m = pts.mean(axis=0)
    return pts[np.argsort(np.arctan2(pts[:, 1] - m[1], pts[:, 0] - m[0]))]


def ghost_strips(R: ArrayLike, cube: CubeCorner, t: ArrayLike, shift: ArrayLike
                 ) -> list[tuple[NDArray, float, float]]:
    """The dark strips ``(normal, offset, half_width)`` (image mm) of a chamfered corner's first
    ghost (:mod:`solver.imagefit.ghost`: entry ``P``, trips along ``d``, the face-mirrored
    ``d_r``, ``d``, exit ``Q``). With ``s`` the ghost's shift, trip 3 enters at ``2B - Q`` (dark
    where ``Q`` is in the primary's strips ``S``, symmetric about ``B``), trip 2 at ``Q - s``
    (``Q`` in ``S_r + s``, the strips of a trip along ``d_r`` through ``B'``) and trip 1 at
    ``2B - Q + s`` (``Q`` in ``S + s``): nine strips."""
    import dataclasses

    from solver.cube_corner import edge_directions
    from solver.forward_geometry import entrance_geometry
    from solver.forward_lines import geometry_dark_lines

    geo = entrance_geometry(R, cube, t)
    N = geo.normal
    d_r = -geo.d + 2.0 * float(geo.d @ N) * N
    mirrored = dataclasses.replace(geo, g=edge_directions() @ d_r)
    sh = np.asarray(shift, float)
    out = []
    for lines, moved in ((geometry_dark_lines(geo, cube), False),
                         (geometry_dark_lines(geo, cube), True),
                         (geometry_dark_lines(mirrored, cube), True)):
        for d in lines:
            out.append((d.normal, d.offset + (float(d.normal @ sh) if moved else 0.0),
                        d.half_width))
    return out


def _strip_polygon(nrm: NDArray, off: float, h: float, box: NDArray) -> NDArray:
    """The strip ``|nrm . w - off| <= h`` within the convex polygon ``box``."""
    piece = clip_half_plane(box, nrm, off + h)
    return clip_half_plane(piece, -nrm, -(off - h))


def strips_loss(region: NDArray, strips: list, pix: SparsePixels,
                rect: tuple[int, int, int, int]) -> NDArray[np.float64]:
    """Coverage of the listed pixels (the rectangle ``rect`` of :func:`rect_coverage`) by
    the convex ``region`` within the union of thin ``strips``, by inclusion-exclusion to the
    triple overlaps: exact for the three strips of one trip (they cross at one point); of a
    ghost's nine, four strips share at most the ~``w^2`` neighbourhood of such a point where
    two trips' crossings meet. Each piece is covered only on the pixels its strips reach
    (:func:`solver.outline.model.parts_coverage` covers every piece on every pixel: the same
    sum, 10x slower on the sub-grid)."""
    u0, v0, u1, v1 = rect
    xs, ys = pix.grid.pixel_centers()
    xs, ys = xs[u0:u1, None], ys[None, v0:v1]  # u-major, as _rect_pixels
    reach = pix.grid.pixel_mm / np.sqrt(2.0)
    near = [(np.abs(n[0] * xs + n[1] * ys - off) <= h + reach).ravel() for n, off, h in strips]
    out = np.zeros(len(pix.u))

    def add(piece, idx, sign, mask, depth):
        if len(piece) < 3 or not mask.any():
            return
        out[mask] += sign * polygon_coverage_at(piece, _subset(pix, mask))
        if depth == 3:
            return
        for j in range(idx[-1] + 1, len(strips)):
            m = mask & near[j]
            if m.any():
                n, off, h = strips[j]
                add(_strip_polygon(np.asarray(n), off, h, piece), idx + (j,), -sign, m,
                    depth + 1)

    for i, (n, off, h) in enumerate(strips):
        if near[i].any():
            band = convex_intersection(_strip_polygon(np.asarray(n), off, h,
                                                      _box(region)), region)
            add(band, (i,), 1.0, near[i], 1)
    return out


def _box(poly: NDArray) -> NDArray:
    """The bounding rectangle (ccw) of ``poly``, a little larger."""
    lo, hi = poly.min(axis=0) - 1e-3, poly.max(axis=0) + 1e-3
    return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])


def rect_coverage(poly: NDArray, pix: SparsePixels, rect: tuple[int, int, int, int]
                  ) -> NDArray[np.float64]:
    """:func:`solver.outline.model.polygon_coverage_at` of the convex ``poly`` on the
    rectangle's pixels ``pix`` (:func:`_rect_pixels` of ``rect = (u0, v0, u1, v1)``), computed
    only on the pixels within 2 px of its boundary (a 5 px wide polyline raster); the others
    are 1 inside (a filled raster with 1/256 px vertices) and 0 outside: the same values, the
    closed form on ~1/20 of the sub-grid's pixels."""
    u0, v0, u1, v1 = rect
    uv = pix.grid.world_to_pixel(poly) - 0.5 - np.array([u0, v0])
    pts = np.round(uv * 256).astype(np.int32).reshape(-1, 1, 2)
    fill = np.zeros((v1 - v0, u1 - u0), np.uint8)
    cv2.fillConvexPoly(fill, pts, 1, lineType=cv2.LINE_8, shift=8)
    edge = np.zeros_like(fill)
    cv2.polylines(edge, [pts], True, 1, thickness=5, lineType=cv2.LINE_8, shift=8)
    out = fill.T.astype(float).ravel()  # u-major, as _rect_pixels
    band = edge.T.ravel() > 0
    out[band] = polygon_coverage_at(poly, _subset(pix, band))
    return out


def _subset(pix: SparsePixels, keep: NDArray[np.bool_]) -> SparsePixels:
    """The pixels ``keep`` of ``pix`` (whose pixels are sorted by column)."""
    u, v = pix.u[keep], pix.v[keep]
    count = np.bincount(u, minlength=pix.grid.width)
    return SparsePixels(pix.grid, u, v, np.arange(u.size), np.cumsum(count) - count, count)


def _rect_pixels(grid: PixelGrid, u0: int, u1: int, v0: int, v1: int) -> SparsePixels:
    """The pixels ``u0 <= u < u1``, ``v0 <= v < v1`` of ``grid`` as SparsePixels (by column)."""
    nu, nv = u1 - u0, v1 - v0
    u = np.repeat(np.arange(u0, u1), nv)
    v = np.tile(np.arange(v0, v1), nu)
    count = np.zeros(grid.width, np.int64)
    count[u0:u1] = nv
    return SparsePixels(grid, u, v, np.arange(u.size), np.cumsum(count) - count, count)


class OpticsFrame:
    """The frame's image model through ``system``: spectra of poses and their pixel images.

    Parameters
    ----------
    grid : PixelGrid
        The image's grid (the whole frame is modelled).
    cube : CubeCorner
    system : OpticalSystem
        Incoherent; ``defocus`` and ``fill_factor`` honoured.
    R0, t0 : array_like
        A pose near those to be modelled (rotation, apex world xy mm): it sets the depth range.
    pad_px : int
        Padding of the periodic window, pixels.
    ghost : bool
        Add the first ghost return of the uncoated entrance face,
        ``g (H  (H + s))`` (:func:`solver.imagefit.ghost.first_ghost`, the renderer's images
        have it; not for a hollow corner), less its own dark bands with a chamfer
        (:func:`ghost_strips`).

    Raises
    ------
    SolverError
        Coherent light.
    """

    def __init__(self, grid: PixelGrid, cube: CubeCorner, system: OpticalSystem,
                 R0: ArrayLike, t0: ArrayLike, pad_px: int = PAD_PX,
                 ghost: bool | None = None) -> None:
        if system.coherent:
            raise SolverError("the outline fit models incoherent light only: a coherent "
                              "image is not linear in the coverage")
        self.grid, self.cube, self.system, self.pad = grid, cube, system, int(pad_px)
        self.ghost = (not cube.hollow) if ghost is None else bool(ghost)
        p = grid.pixel_mm
        k = supersampling_factor(system, p)
        self.k = k
        H, W = grid.height, grid.width
        self.ny = sfft.next_fast_len(H + 2 * self.pad)
        self.nx = sfft.next_fast_len(W + 2 * self.pad)
        self.fine = PixelGrid(W * k, H * k, p / k, grid.center_x, grid.center_y)
        # The frame's first pixel at window pixel (pad, pad); window sub-pixel rows/columns.
        self.off = self.pad * k
        fc = system.cutoff
        by = int(np.floor(fc * self.ny * p))
        bx = int(np.floor(fc * self.nx * p))
        ky = np.arange(-by, by + 1)
        kx = np.arange(0, bx + 1)
        self.fy = ky / (self.ny * p)  # row frequency (rows grow towards -y)
        self.fx = kx / (self.nx * p)
        self.ky, self.kx = ky, kx
        d = p / k
        a = p * math.sqrt(system.fill_factor)
        shift = (k - 1) / 2.0 * d  # pixel centre from its first sub-pixel's centre

        def axis(f):
            return np.exp(2j * math.pi * shift * f) * np.sinc(a * f) / np.sinc(d * f)

        inband = np.hypot(self.fy[:, None], self.fx[None, :]) < fc
        self.pixel_factor = axis(self.fy)[:, None] * axis(self.fx)[None, :] * inband
        self._set_depth(np.asarray(R0, float), np.asarray(t0, float))
        # Fold of the half-plane band (and its Hermitian mirror) onto the pixel window's DFT.
        KY, KX = np.meshgrid(ky, kx, indexing="ij")
        self._fold_direct = (np.mod(KY, self.ny) * self.nx + np.mod(KX, self.nx)).ravel()
        self._fold_mirror = (np.mod(-KY, self.ny) * self.nx + np.mod(-KX, self.nx)).ravel()
        self._mirror_keep = (KX > 0).ravel()

    # --------------------------------------------------------------------------------------

    def _set_depth(self, R: NDArray, t: NDArray) -> None:
        """The Chebyshev expansion of the transfer over the region's depths at ``(R, t)``."""
        system = self.system
        self.expansion = None
        if system.defocus:
            boundary, _ = region_parts(R, t, self.cube, False, 128)
            z = self._depth_at(R, t, boundary[:, 0], boundary[:, 1])
            zlo, zhi = float(z.min()) - DEPTH_MARGIN_MM, float(z.max()) + DEPTH_MARGIN_MM
        else:
            zlo = zhi = 0.0
        self.expansion = depth_expansion(system, zlo, zhi)
        zmax = max(abs(zlo), abs(zhi))
        coef = self.expansion.grid_coefficients(self.fy, self.fx, zmax)
        self.coef = coef * self.pixel_factor[None]
        self.z_range = (zlo, zhi)

    def _depth_at(self, R, t, x, y):
        return face_defocus_mm(x, y, R, self.cube, np.array([t[0], t[1], 0.0]),
                               self.system.focus_mm)

    def spectrum(self, R: ArrayLike, t: ArrayLike) -> NDArray[np.complex128]:
        """The band spectrum ``(2 by + 1, bx + 1)`` of the unit image at ``(R, t)``, with the
        transfer, the pixel's area and the pixel-centre phase in it.

        Raises
        ------
        SolverError
            The region leaves the frame (or the pose returns no light).
        """
        R, t = np.asarray(R, float), np.asarray(t, float)
        fine = self.fine
        boundary, strips = region_parts(R, t, self.cube)
        uv = fine.world_to_pixel(boundary)
        u0, v0 = (int(np.floor(c)) - 1 for c in uv.min(axis=0))
        u1, v1 = (int(np.ceil(c)) + 1 for c in uv.max(axis=0))
        if u0 < 0 or v0 < 0 or u1 > fine.width or v1 > fine.height:
            raise SolverError("the model's region leaves the frame")
        pix = _rect_pixels(fine, u0, u1, v0, v1)
        rect = (u0, v0, u1, v1)
        cov = rect_coverage(boundary, pix, rect)
        if strips:
            cov = np.clip(cov - strips_loss(boundary, strips, pix, rect), 0.0, 1.0)
        if self.ghost:
            gh = first_ghost(R, self.cube)
            part = convex_intersection(boundary, boundary + gh.shift)
            if len(part) >= 3:
                lit = rect_coverage(part, pix, rect)
                if strips:  # the ghost's own dark bands
                    lit -= strips_loss(part, ghost_strips(R, self.cube, t, gh.shift),
                                       pix, rect)
                cov = cov + gh.level * lit
        cov = cov.reshape(u1 - u0, v1 - v0).T
        M = self.expansion.order
        terms = [cov]
        if M > 1:
            zlo, zhi = self.z_range
            sub = PixelGrid(u1 - u0, v1 - v0, fine.pixel_mm,
                            *fine.pixel_to_world([(u0 + u1) / 2.0, (v0 + v1) / 2.0]))
            z = defocus_map(sub, 1, R, self.cube, np.array([t[0], t[1], 0.0]),
                            self.system.focus_mm)
            s = self.expansion.scaled(np.clip(z, zlo, zhi))
            terms.append(s * cov)
            for _ in range(2, M):
                terms.append(2.0 * s * terms[-1] - terms[-2])
        nyf, nxf = self.ny * self.k, self.nx * self.k
        r0, c0 = v0 + self.off, u0 + self.off
        rows = np.mod(self.ky, nyf)
        spec = np.zeros((self.ky.size, self.kx.size), complex)
        for m, g in enumerate(terms):
            # x-transform of the lit rows (columns kept in place by the phase), then y.
            gx = sfft.rfft(g, n=nxf, axis=1)[:, :self.kx.size]
            gx *= np.exp(-2j * math.pi * self.kx * c0 / nxf)[None, :]
            buf = np.zeros((nyf, self.kx.size), complex)
            buf[r0:r0 + g.shape[0]] = gx
            spec += sfft.fft(buf, axis=0)[rows] * self.coef[m]
        # Sub-pixel value times its area d^2, over the pixel area p^2: the FFT sum is per
        # sub-pixel, the pixel image per pixel (the k^2 folds are summed by the fold).
        return spec / (self.k * self.k)

    def image(self, spec: NDArray[np.complex128], shift: ArrayLike = (0.0, 0.0),
              derivative: int | None = None) -> NDArray[np.float64]:
        """The frame's pixel image (H, W) of ``spec`` with the apex moved by ``shift`` (world
        mm); ``derivative`` 0 or 1: its derivative along world x or y (per mm) instead."""
        dx, dy = (float(v) for v in shift)
        s = spec
        if dx or dy:  # world +y is towards row -1
            s = s * (np.exp(-2j * math.pi * self.fy * (-dy))[:, None]
                     * np.exp(-2j * math.pi * self.fx * dx)[None, :])
        if derivative == 0:
            s = s * (-2j * math.pi * self.fx)[None, :]
        elif derivative == 1:
            s = s * (2j * math.pi * self.fy)[:, None]
        flat = s.ravel()
        n = self.ny * self.nx
        full = np.bincount(self._fold_direct, flat.real, n) \
            + 1j * np.bincount(self._fold_direct, flat.imag, n)
        m = self._mirror_keep
        full += np.bincount(self._fold_mirror[m], flat.real[m], n) \
            - 1j * np.bincount(self._fold_mirror[m], flat.imag[m], n)
        img = sfft.ifft2(full.reshape(self.ny, self.nx)).real
        H, W = self.grid.height, self.grid.width
        return img[self.pad:self.pad + H, self.pad:self.pad + W]

    def unit_image(self, R: ArrayLike, t: ArrayLike) -> NDArray[np.float64]:
        """The frame's unit image (H, W) at ``(R, t)``: 1 = a fully lit pixel far from edges."""
        return self.image(self.spectrum(R, t))
