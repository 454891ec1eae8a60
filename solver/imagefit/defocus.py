"""Defocus across the tilted entrance face in the polygon model (incoherent light).

The face is a plane tilted by ``theta``, so its depth below the focus plane
(:func:`solver.optics.depth.face_defocus_mm`) is linear across the image: for l = 12.1 mm at
theta = 20 deg the polygon spans about +-5 mm, more than the depth of focus (4.15 mm at the
defaults). The renderer blurs every source point with the transfer of its own depth, by
Chebyshev interpolation in depth (``cornersim.optics.form_image``). The model interpolates on
the image side instead:

    I(x) = sum_m L_m(s(z(x))) [P * PSF_{z_m}](x),

the polygon imaged at the ``M`` Chebyshev nodes ``z_m`` of the depth range
(:func:`solver.optics.depth_expansion`, variable ``z^2``) and blended with the Lagrange weights
``L_m`` of each pixel's own depth. The two agree where the depth varies little across the
point spread: a defocused PSF is ``2 |z| NA`` wide (87 um at 5 mm, 4 px), over which the depth
changes by 4 px * 0.02 mm * tan(theta), 0.03 mm at 20 deg; only the weak far tails see other
depths. (Cutting the polygon into parts of constant depth instead makes seams: two half-planes
blurred differently do not add to a uniform level.)

The line derivatives (the fit's Jacobian only) take each line through the transfer at its
edge's midpoint depth: along the edge the depth is linear about that value and an incoherent
edge spread is symmetric, so that is the image's derivative to first order; the residuals,
and therefore the minimum, use the interpolated image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from solver.cube_corner import CubeCorner
from solver.imagefit.lines import intersect, polygon_tags
from solver.optics import OpticalSystem, depth_expansion, optics_transfer, otf_slice
from solver.optics.depth import face_defocus_mm

#: Radial samples of the slope term's table (uniform in ``w``, ``f = f_c (1 - w^2)``).
_SLOPE_TABLE = 1025


@dataclass(frozen=True)
class FaceDefocus:
    """The tilted face's depth for :class:`solver.imagefit.model.OpticalModel`.

    Attributes
    ----------
    R : ndarray, shape (3, 3)
        The pose (an estimate: the depths move by ``l`` times its error, microns).
    cube : CubeCorner
    system : OpticalSystem
    t : tuple of float
        Apex position, mm.
    line_depths : ndarray, shape (k,)
        Depth of each line's edge midpoint (mm), for the derivatives.
    """

    R: NDArray[np.float64]
    cube: CubeCorner
    system: OpticalSystem
    t: tuple[float, float, float]
    line_depths: NDArray[np.float64]

    def depth(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        """Defocus (mm) of the face above world ``(x, y)``."""
        return face_defocus_mm(x, y, self.R, self.cube, self.t, self.system.focus_mm)

    def blend(self, z: NDArray[np.float64]):
        """Node depths (mm) and the Lagrange weights of depths ``z`` at them, shape (M, ...)."""
        exp = depth_expansion(self.system, float(np.min(z)), float(np.max(z)))
        nodes = exp.nodes_mm()
        M = exp.order
        if M == 1:
            return nodes, np.ones((1,) + z.shape)
        t = np.cos(np.pi * (np.arange(M) + 0.5) / M)
        s = exp.scaled(z)
        L = np.ones((M,) + z.shape)
        for m in range(M):
            for j in range(M):
                if j != m:
                    L[m] *= (s - t[j]) / (t[m] - t[j])
        return nodes, L

    def transfer(self, z: float):
        """The transfer callable at depth ``z`` mm."""
        return optics_transfer(self.system, float(z))

    def gradient(self) -> NDArray[np.float64]:
        """World gradient ``(dz/dx, dz/dy)`` of the depth (``|g| = tan(theta)``)."""
        N = np.asarray(self.R, float)[:, 2]
        return N[:2] / N[2]

    def slope_transfer(self, v: float):
        """Transfer of the slope term's kernel ``k_m`` at blend node ``v = z^2`` (mm^2).

        ``(fx, fy) -> -(i / 2 pi) (g . f / |f|) d/d|f| dOTF/dv`` (world cycles/mm, per mm^2
        of ``v``): ``dOTF/dv`` by a central difference of :func:`otf_slice` (step
        ``0.02 (1 + v)`` mm^2, relative error ~1e-4 of a term that is itself ~1e-3 of the
        level), tabulated at ``f = f_c (1 - w^2)`` and differentiated through a cubic spline
        in ``w`` (the OTF vanishes like ``w^3`` at the cutoff, so the derivative is smooth).
        """
        sysm, g = self.system, self.gradient()
        h = 0.02 * (1.0 + float(v))
        lo, hi = max(float(v) - h, 0.0), float(v) + h
        fc = sysm.cutoff
        w = np.linspace(0.0, 1.0, _SLOPE_TABLE)
        fr = fc * (1.0 - w * w)
        dv = (otf_slice(fr, sysm, np.sqrt(hi)) - otf_slice(fr, sysm, np.sqrt(lo))) / (hi - lo)
        dspline = CubicSpline(w, dv).derivative()

        def tf(fx, fy):
            fx, fy = np.asarray(fx, float), np.asarray(fy, float)
            f = np.hypot(fx, fy)
            ww = np.sqrt(np.clip(1.0 - f / fc, 0.0, 1.0))
            # d/df = d/dw * dw/df, dw/df = -1 / (2 fc w); (g . f) / |f| the direction.
            safe_w = np.where(ww > 1e-12, ww, 1.0)
            dfr = np.where((ww > 1e-12) & (f < fc), -dspline(ww) / (2.0 * fc * safe_w), 0.0)
            cosg = np.where(f > 0, (g[0] * fx + g[1] * fy) / np.where(f > 0, f, 1.0), 0.0)
            return (-0.5j / np.pi) * cosg * dfr

        return tf


def face_defocus(angle: ArrayLike, offset: ArrayLike, R: ArrayLike, cube: CubeCorner,
                 system: OpticalSystem, t: ArrayLike | None = None) -> FaceDefocus:
    """The :class:`FaceDefocus` of a pose, with the depths of the given lines' edges."""
    t3 = (0.0, 0.0, 0.0) if t is None else tuple(float(x) for x in np.resize(
        np.asarray(t, float), 3))
    z = edge_depths(angle, offset, R, cube, t3, system.focus_mm)
    return FaceDefocus(np.asarray(R, float), cube, system, t3, z)


def edge_depths(angle: ArrayLike, offset: ArrayLike, R: ArrayLike, cube: CubeCorner,
                t: ArrayLike | None = None, focus_mm: float = 0.0) -> NDArray[np.float64]:
    """Defocus (mm, > 0 farther from the lens) at the midpoint of each edge of the lines."""
    ang, off = np.asarray(angle, float), np.asarray(offset, float)
    k = len(ang)
    v, _ = intersect(ang, off, polygon_tags(k), k)
    mid = 0.5 * (v + np.roll(v, 1, axis=0))  # edge i runs from vertex i - 1 to vertex i
    return face_defocus_mm(mid[:, 0], mid[:, 1], R, cube, t, focus_mm)
