"""Noise-free image of a uniform convex polygon through an optical transfer, pixel-integrated.

Incoherent::

    I = b + a * IFFT[ F_poly(f) * OTF(f) * PIX(f) ]  at the pixel centres,

coherent::

    I = b + a * (|IFFT[ F_poly(f) * ATF(f) ]|^2  integrated over the pixel),

with ``F_poly`` the analytic transform (:mod:`solver.imagefit.polygon_ft`) and
``PIX(f) = sinc(fx s) sinc(fy s)`` (normalised sinc) the transform of the pixel's active area,
a centred square of side ``s = sqrt(fill) p`` (the pixel value is the mean intensity over it).

Discretisation. The model lives on a periodic window of ``Mx x My`` pixels (the fitted region
plus ``pad`` pixels each side), period ``L = M p``. Sampling the continuous spectrum at
``k / L`` periodises the image with period ``L`` (that is the only approximation: the
"wrap-around" of the light's tails from the neighbouring copies; docs/imagefit.md measures
it). Pixel-centre samples of a band-limited periodic image are then exact: the spectrum at
all ``|f| < cutoff`` (which may exceed the pixel Nyquist frequency) is *folded* (aliased) onto
the ``M`` DFT bins and inverse-transformed (``irfft2``; only ``fx >= 0`` is evaluated, the
rest by Hermitian symmetry).

Coherent light: the field is band-limited to the pupil cutoff ``fc``, so its intensity to
``2 fc``. The field is synthesised on an ``m``-times finer grid with ``m > 4 fc p`` (Nyquist
of the finer grid above ``2 fc``), where ``|E|^2`` samples are exact samples of a band-limited
function; its DFT is therefore the exact spectrum of the intensity, which is multiplied by
``PIX`` and folded to the pixels like the incoherent one. The pixel integration is thus exact
(not a quadrature), up to the periodisation.

Space-variant transfer: ``strips`` is a list of ``(strip_vertices, transfer)``: the polygon is
clipped to each (convex) strip and the parts' spectra (incoherent) or fields (coherent) are
summed, each through its own transfer; the strips should tile the polygon.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import scipy.fft as sfft
from numpy.typing import ArrayLike, NDArray
from scipy import sparse

from solver.errors import SolverError
from solver.imagefit.defocus_coherent import CoherentDefocus, band_spectrum, pupil_field
from solver.imagefit.frame_cut import pixel_rectangle
from solver.imagefit.lines import (
    clip,
    clipped_tags,
    ghost_part,
    intersect,
    lines_of_polygon,
    polygon_tags,
)
from solver.imagefit.polygon_ft import polygon_ft_lattice
from solver.pixel_grid import PixelGrid

Transfer = Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.complex128]]

#: Frequencies evaluated per chunk (bounds the memory of the vertex derivatives).
CHUNK = 1 << 16
#: Default padding of the periodic window, pixels (docs/imagefit.md: the wrap-around error).
PAD_PX = 128


def _half_disk(Lx: float, Ly: float, fc: float, full: bool = False):
    """Integer frequencies (kx, ky) with |f| < fc; kx >= 0 unless ``full``."""
    Kx, Ky = int(np.floor(fc * Lx)), int(np.floor(fc * Ly))
    kx = np.arange(-Kx if full else 0, Kx + 1)
    ky = np.arange(-Ky, Ky + 1)
    KX, KY = np.meshgrid(kx, ky)
    keep = (KX / Lx) ** 2 + (KY / Ly) ** 2 < fc * fc
    return KX[keep], KY[keep]


def _fold_plan(kx: NDArray, ky: NDArray, Mx: int, My: int):
    """Where each half-plane frequency lands on the (My, Mx // 2 + 1) rfft grid.

    Returns ``(targets, sources, extra, conj, size)``: ``folded[targets] = s[sources]``, then
    ``+= extra @ s + conj @ conj(s)`` (flat rfft grid of ``size``): a frequency whose folded
    column lies in the redundant half, or on column 0 / Nyquist, enters conjugated at the
    mirrored row.
    """
    h = Mx // 2
    ncol = h + 1
    kxm = np.mod(kx, Mx)
    idx = np.arange(kx.size)
    src, tgt, cj = [], [], []
    direct = kxm <= h
    src.append(idx[direct])
    tgt.append(np.mod(ky[direct], My) * ncol + kxm[direct])
    cj.append(np.zeros(direct.sum(), bool))
    # Partner (-kx, -ky) of every kx > 0 whose folded column is 0 or the Nyquist column.
    edge = (kx > 0) & ((kxm == 0) | ((Mx % 2 == 0) & (kxm == h)))
    mirror = (kx > 0) & (kxm > h)
    both = edge | mirror
    col = np.where(kxm == 0, 0, Mx - kxm)
    src.append(idx[both])
    tgt.append(np.mod(-ky[both], My) * ncol + col[both])
    cj.append(np.ones(both.sum(), bool))
    src, tgt, cj = (np.concatenate(x) for x in (src, tgt, cj))
    # The first direct entry of every target is a plain copy; the rest (aliases, mirrored
    # conjugates) is added by small sparse matrices.
    sd, td = src[~cj], tgt[~cj]
    _, first = np.unique(td, return_index=True)
    rest = np.ones(sd.size, bool)
    rest[first] = False
    shape = (My * ncol, kx.size)
    extra = sparse.csr_matrix((np.ones(rest.sum()), (td[rest], sd[rest])), shape=shape)
    conj = sparse.csr_matrix((np.ones(cj.sum()), (tgt[cj], src[cj])), shape=shape)
    return td[first], sd[first], extra, conj, My * ncol


class OpticalModel:
    """The model image of a polygon on a pixel window, with derivatives w.r.t. its lines.

    Parameters
    ----------
    grid : PixelGrid
        The image's grid.
    region : tuple of int
        ``(u0, v0, width, height)``: the pixels modelled (a window of the image).
    transfer : callable
        ``transfer(fx, fy) -> complex array`` at world frequencies (cycles/mm): the OTF
        (incoherent) or the pupil's amplitude transfer (coherent). Ignored with ``strips``.
    cutoff : float
        Cycles/mm beyond which the transfer vanishes (``2 NA / lambda`` incoherent,
        ``NA / lambda`` coherent).
    coherent : bool
    fill : float
        Pixel fill factor in (0, 1].
    pad_px : int, optional
        Pixels of padding around the region (default :data:`PAD_PX`).
    strips : sequence of (vertices, transfer), optional
        Space-variant transfer: convex ccw strips (world mm) tiling the polygon.
    ghost_shift : array_like, shape (2,), optional
        Model the ghost return ``H  (H + ghost_shift)`` (world mm,
        :mod:`solver.imagefit.ghost`) too; its weight is :meth:`unit_image`'s ``ghost``.
    defocus : solver.imagefit.defocus.FaceDefocus, optional
        The tilted face's depth (no ``strips``): the polygon's images (incoherent,
        :mod:`solver.imagefit.defocus`) or fields (coherent, :mod:`.defocus_coherent`) at
        the depth nodes are blended; ``transfer`` is then unused.
    clip : bool
        Clip the polygon (and its ghost, and each strip) to the periodic window,
        :attr:`clip_box` (fixed lines, no parameters): a polygon cut by the image border
        reaches far past the window, whose periodic copies would overlap it. The light past
        the window is missing from the model; at the region's border it is the edge spread's
        tail at ``pad`` pixels (``1 - ESF = 2 / (pi^3 cutoff pad p)`` of the level for a
        circular pupil, :mod:`solver.optics.edge`: 6e-4 at the default 128 pixels of
        0.03 mm, NA 0.0087, 632.8 nm), and the fit's bands meet it only where an edge leaves
        the frame.
    """

    def __init__(self, grid: PixelGrid, region: tuple[int, int, int, int], transfer: Transfer,
                 cutoff: float, coherent: bool = False, fill: float = 1.0,
                 pad_px: int | None = None,
                 strips: Sequence[tuple[ArrayLike, Transfer]] | None = None,
                 ghost_shift: ArrayLike | None = None, defocus=None, clip: bool = False
                 ) -> None:
        if not (np.isfinite(cutoff) and cutoff > 0):
            raise SolverError(f"cutoff must be a positive frequency, got {cutoff}")
        if not (0 < fill <= 1):
            raise SolverError(f"fill factor must be in (0, 1], got {fill}")
        u0, v0, w, h = (int(x) for x in region)
        if w < 1 or h < 1:
            raise SolverError("empty model region")
        p = grid.pixel_mm
        pad = int(pad_px) if pad_px is not None else PAD_PX
        self.grid, self.region, self.pad, self.coherent = grid, (u0, v0, w, h), pad, coherent
        self.Mx = sfft.next_fast_len(w + 2 * pad, real=True)
        self.My = sfft.next_fast_len(h + 2 * pad, real=True)
        # Local frame: origin at the centre of window pixel (0, 0), eta pointing down (rows).
        origin_uv = np.array([u0 - pad + 0.5, v0 - pad + 0.5])
        self.origin = grid.pixel_to_world(origin_uv)
        # The window's pixel-edge rectangle.
        self.clip_box = (pixel_rectangle(grid, u0 - pad, v0 - pad, u0 + w + pad, v0 + h + pad)
                         if clip else None)
        self.strips = [(np.asarray(sv, float), tf) for sv, tf in strips] if strips else None
        self.ghost_shift = None if ghost_shift is None else np.asarray(ghost_shift, float)
        self.defocus = defocus
        if defocus is not None and strips:
            raise SolverError("the face's defocus is modelled without strips")
        tfs = [tf for _, tf in self.strips] if self.strips else [transfer]
        if defocus is not None:
            tfs = [lambda fx, fy: np.ones(np.shape(fx))]
        Lx, Ly = self.Mx * p, self.My * p
        side = np.sqrt(fill) * p
        if coherent:
            self.m = int(np.floor(4.0 * cutoff * p)) + 1
            kx, ky = _half_disk(Lx, Ly, cutoff, full=True)
            self.fx, self.fy = kx / Lx, ky / Ly
            self.kx, self.ky = kx, ky
            Nx, Ny = self.m * self.Mx, self.m * self.My
            self.field_index = np.mod(ky, Ny) * Nx + np.mod(kx, Nx)
            self.weights = [np.asarray(tf(self.fx, -self.fy), complex) for tf in tfs]
            ikx, iky = _half_disk(Lx, Ly, 2.0 * cutoff)
            self.int_index = np.mod(iky, Ny) * (Nx // 2 + 1) + ikx
            pix = np.sinc(ikx / Lx * side) * np.sinc(iky / Ly * side)
            self.int_weight = pix * (p / self.m) ** 2
            self.plan = _fold_plan(ikx, iky, self.Mx, self.My)
        else:
            kx, ky = _half_disk(Lx, Ly, cutoff)
            self.fx, self.fy = kx / Lx, ky / Ly
            self.kx, self.ky = kx, ky
            pix = np.sinc(self.fx * side) * np.sinc(self.fy * side)
            self.weights = [np.asarray(tf(self.fx, -self.fy), complex) * pix for tf in tfs]
            self.plan = _fold_plan(kx, ky, self.Mx, self.My)
        self.n_freq = self.fx.size
        self.L = (Lx, Ly)
        self.cdefocus = None
        if defocus is not None:
            xs, ys = grid.pixel_centers()
            z = defocus.depth(xs[u0:u0 + w][None, :], ys[v0:v0 + h][:, None])
        if defocus is not None and coherent:
            self.cdefocus = CoherentDefocus(defocus, self.fx, -self.fy, self.field_index,
                                            (self.m * self.My, self.m * self.Mx), self.origin,
                                            p / self.m, (float(z.min()), float(z.max())))
        elif defocus is not None:
            nodes, self.blend = defocus.blend(z)
            self.node_weights = [np.asarray(defocus.transfer(zm)(self.fx, -self.fy), complex)
                                 for zm in nodes]
            # The source-side depth's slope term (solver.imagefit.defocus): 2 z(x) times the
            # blend of the kernels k_m.
            self.slope_weights = [np.asarray(defocus.slope_transfer(zm * zm)(self.fx, -self.fy),
                                             complex) for zm in nodes]
            self.blend_slope = self.blend * (2.0 * z)[None]
            self.line_weights = [np.asarray(defocus.transfer(zl)(self.fx, -self.fy), complex)
                                 for zl in defocus.line_depths]

    # ------------------------------------------------------------------------------------

    def _parts(self, angle: NDArray, offset: NDArray):
        """Local-frame vertices and line derivatives of each part of the polygon and ghost.

        Returns two lists (primary, ghost), one entry per strip (or one for the whole
        polygon), None where the part is empty; the ghost list is empty without a ghost.
        """
        k = len(angle)
        flip = np.array([1.0, -1.0])
        strips = [None] if self.strips is None else [sv for sv, _ in self.strips]
        if self.clip_box is not None:
            strips = [self.clip_box if sv is None else _intersection(sv, self.clip_box)
                      for sv in strips]

        def local(part):
            if part is None:
                return None
            v, dv = part
            return (v - self.origin) * flip, dv * flip[None, :, None]

        prim = []
        for sv in strips:
            if sv is not None and len(sv) < 3:  # a strip outside the window
                prim.append(None)
                continue
            if sv is None:
                all_a, all_o, tags = angle, offset, polygon_tags(k)
            else:
                all_a, all_o, tags = clipped_tags(angle, offset, sv)
            prim.append(local(intersect(all_a, all_o, tags, k) if len(tags) >= 3 else None))
        ghost = [] if self.ghost_shift is None else [
            None if sv is not None and len(sv) < 3
            else local(ghost_part(angle, offset, self.ghost_shift, sv)) for sv in strips]
        return prim, ghost

    def _spectra(self, angle, offset, jac: bool):
        """Spectra (weighted by the transfers) and derivatives: primary, then ghost (or None)."""
        prim, ghost = self._parts(angle, offset)
        P = 2 * len(angle)
        out = []
        for parts in (prim, ghost):
            if not parts:
                out += [None, None]
                continue
            spec = np.zeros(self.n_freq, complex)
            dspec = np.zeros((P, self.n_freq), complex) if jac else None
            for c0 in range(0, self.n_freq, CHUNK):
                sl = slice(c0, min(c0 + CHUNK, self.n_freq))
                kx, ky = self.kx[sl], self.ky[sl]
                for part, wt in zip(parts, self.weights, strict=True):
                    if part is None:
                        continue
                    loc, dv = part
                    # The flip reverses the orientation.
                    F, dF = polygon_ft_lattice(loc, kx, ky, *self.L, orientation=-1.0,
                                               grad=jac)
                    spec[sl] += F * wt[sl]
                    if jac:
                        dvc = dv.reshape(-1, P).T.astype(complex)
                        dspec[:, sl] += (dvc @ dF.reshape(dvc.shape[1], -1)) * wt[sl]
            out += [spec, dspec]
        return out

    def _fold(self, spec: NDArray[np.complex128]) -> NDArray[np.float64]:
        """Fold spectra (..., n) onto the rfft grid and inverse-transform to pixel samples."""
        tgt, src, extra, conj, size = self.plan
        lead = spec.shape[:-1]
        spec2 = spec.reshape(-1, spec.shape[-1])
        out = np.zeros((spec2.shape[0], size), complex)
        out[:, tgt] = spec2[:, src]
        if extra.nnz or conj.nnz:
            out += (extra @ spec2.T + conj @ np.conj(spec2.T)).T
        out = out.reshape(lead + (self.My, self.Mx // 2 + 1))
        img = sfft.irfft2(out, s=(self.My, self.Mx), axes=(-2, -1), workers=-1)
        img /= self.grid.pixel_mm ** 2
        _, _, w, h = self.region
        return img[..., self.pad:self.pad + h, self.pad:self.pad + w]

    def _coherent(self, spec, dspec, ghost_spec=None, v=0.0, jac=False):
        """Intensity images of the field ``spec``: ``|E|^2 (+ v |E_G|^2)`` and derivatives.

        ``dspec``: the line derivatives ``2 Re(E* dE)``. With ``ghost_spec`` (the ghost's
        field ``E_G``) and ``jac``, two more images follow: the derivatives with respect to the
        ghost's coherent amplitude ``u`` (``2 Re(E* E_G)``) and its incoherent part ``v``
        (``|E_G|^2``).
        """
        shape = (self.m * self.My, self.m * self.Mx)
        delta2 = (self.grid.pixel_mm / self.m) ** 2

        def field(s):
            return pupil_field(s, self.field_index, shape, delta2)

        def intensity_spectrum(j):
            return band_spectrum(j, self.int_index, self.int_weight)

        E = field(spec)
        EG2 = None
        if ghost_spec is not None:
            EG = field(ghost_spec)
            EG2 = np.abs(EG) ** 2
        specs = [intensity_spectrum(np.abs(E) ** 2 + (v * EG2 if v else 0.0))]
        Ec = np.conj(E)
        if dspec is not None:
            for ds in dspec:
                specs.append(intensity_spectrum(2.0 * np.real(Ec * field(ds))))
        if ghost_spec is not None and jac:
            specs.append(intensity_spectrum(2.0 * np.real(Ec * EG)))
            specs.append(intensity_spectrum(EG2))
        return self._fold(np.array(specs))

    def unit_image(self, angle: ArrayLike, offset: ArrayLike, jac: bool = False,
                   ghost: float | tuple[float, float] = 0.0):
        """Image of the unit-level polygon (a = 1, b = 0) on the region.

        Parameters
        ----------
        angle, offset : array_like, shape (k,)
            The polygon's lines (world frame, ccw, rad and mm).
        jac : bool
            Also return the derivatives.
        ghost : float or (float, float)
            Weight of the ghost (with ``ghost_shift``). Incoherent: its relative irradiance
            ``g``. Coherent: ``(u, v)`` in ``I = |E_H + u E_G|^2 + v |E_G|^2``: a real
            field amplitude ``u`` that interferes and an intensity ``v`` that adds (a ghost
            field ``c E_G`` is ``u = Re c``, ``v = (Im c)^2`` when the fields are real, as in
            focus; the renders that add the ghost's intensity are ``u = 0``, ``v = g``).
            Coherent with ``defocus``: ``(u, w)``, the complex amplitude ``c = u + i w`` in
            ``I = |E_H + c E_G|^2`` (defocused fields are complex, and ``Im c`` then
            interferes too; :mod:`solver.imagefit.defocus_coherent`).

        Returns
        -------
        S : ndarray, shape (height, width)
        dS : ndarray, shape (2 k [+ 2], height, width), only with ``jac``
            Derivatives w.r.t. ``(angle_0, offset_0, angle_1, ...)`` (per rad, per mm); for
            coherent light with a ghost then w.r.t. ``u`` and ``v``. The line derivatives
            leave out the ``v |E_G|^2`` term's (``v <= g ~ 0.2 %``: the fit's Jacobian is
            then approximate, which changes its steps, not the residuals it minimises).
        """
        angle = np.asarray(angle, float)
        offset = np.asarray(offset, float)
        spec, dspec, gspec, gdspec = self._spectra(angle, offset, jac)
        if self.cdefocus is not None:
            imgs = self._fold(self.cdefocus.intensity_spectra(
                self, angle, offset, spec, dspec, gspec, gdspec, ghost, jac))
            return (imgs[0], imgs[1:]) if jac else imgs[0]
        u, v = 0.0, 0.0
        if gspec is not None:
            if self.coherent:
                u, v = (float(x) for x in (ghost if np.ndim(ghost) else (ghost, 0.0)))
            else:
                u = float(ghost)
            spec = spec + u * gspec
            if jac:
                dspec = dspec + u * gdspec
        if self.coherent:
            imgs = self._coherent(spec, dspec, gspec, v, jac)
        elif self.defocus is not None:
            nodes = self._fold(np.stack([spec * wm for wm in self.node_weights]
                                        + [spec * wm for wm in self.slope_weights]))
            M = len(self.node_weights)
            S = (np.einsum("mij,mij->ij", self.blend, nodes[:M])
                 + np.einsum("mij,mij->ij", self.blend_slope, nodes[M:]))
            if not jac:
                return S
            for i, wl in enumerate(self.line_weights):
                dspec[2 * i:2 * i + 2] *= wl
            return S, self._fold(dspec)
        else:
            imgs = self._fold(spec[None] if dspec is None else np.concatenate([spec[None],
                                                                                 dspec]))
        return (imgs[0], imgs[1:]) if jac else imgs[0]


def _intersection(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """The convex ccw polygon ``a`` clipped to the convex ccw polygon ``b`` (world mm)."""
    ang, off = lines_of_polygon(b)
    verts, tags = np.asarray(a, float), np.zeros((len(a), 2), int)
    for i in range(len(ang)):
        verts, tags = clip(verts, tags, ang[i], off[i], 0)
        if len(verts) < 3:
            break
    return verts


def model_image(vertices: ArrayLike, grid: PixelGrid, transfer: Transfer, cutoff: float,
                a: float = 1.0, b: float = 0.0, coherent: bool = False, fill: float = 1.0,
                pad_px: int | None = None,
                strips: Sequence[tuple[ArrayLike, Transfer]] | None = None,
                ghost_shift: ArrayLike | None = None,
                ghost: float | tuple[float, float] = 0.0
                ) -> NDArray[np.float64]:
    """Noise-free image ``b + a * S`` of a convex ccw polygon (world mm) on the whole grid.

    See :class:`OpticalModel` for the parameters (``ghost``: :meth:`OpticalModel.unit_image`).
    """
    angle, offset = lines_of_polygon(vertices)
    model = OpticalModel(grid, (0, 0, grid.width, grid.height), transfer, cutoff, coherent,
                         fill, pad_px, strips, ghost_shift)
    return b + a * model.unit_image(angle, offset, ghost=ghost)
