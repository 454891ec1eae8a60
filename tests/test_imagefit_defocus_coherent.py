"""Coherent defocus across the tilted face in the polygon model (solver.imagefit.defocus_coherent).

References, none of them the model's blend:

* a strip through the periodic window (an infinite strip, since its height is the window's
  period) at one depth: its field is a 1-D Fourier series of the strip through the defocused
  amplitude transfer ``exp(i W(rho, z))``, squared and averaged over each pixel by
  Gauss-Legendre quadrature: the defocused coherent edge spread, summed directly;
* the polygon cut into thin iso-depth strips, each imaged through the ATF of its own depth
  (``OpticalModel(strips=...)``, fields summed): the source-side defocus the renderer applies;
* the renderer's optics stage (``cornersim.optics.form_image``) on the exact coverage of a
  returned polygon with the face's depth map.
"""

import numpy as np
import pytest
from scipy.special import roots_legendre

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.imagefit.defocus import face_defocus
from solver.imagefit.lines import lines_of_polygon
from solver.imagefit.model import OpticalModel
from solver.optics import OpticalSystem, apex_exit_world, coherent_atf, optics_transfer
from solver.pixel_grid import PixelGrid

COHERENT = OpticalSystem(illumination="coherent")


def _sorted_lines(v):
    ang, off = lines_of_polygon(v)
    o = np.argsort(np.mod(ang, 2 * np.pi))
    return ang[o], off[o]


def _rms(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


@pytest.mark.parametrize("z_mm", [3.0, -4.5])
def test_defocused_strip_is_the_fourier_series_of_the_defocused_pupil(z_mm):
    # theta = 0 (R = I): the face is flat, the whole image at the depth focus_mm; one node.
    system = OpticalSystem(illumination="coherent", focus_mm=z_mm)
    cube = CubeCorner(l=2.0)
    grid = PixelGrid(64, 16, 0.02)
    region = (0, 0, grid.width, grid.height)
    p = grid.pixel_mm
    x1, x2 = -0.31, 0.27                      # the strip's edges, world x (mm)
    probe = OpticalModel(grid, region, optics_transfer(system), system.cutoff, coherent=True,
                         pad_px=64)
    Ly = probe.My * p
    verts = np.array([[x1, -0.5 * Ly], [x2, -0.5 * Ly], [x2, 0.5 * Ly], [x1, 0.5 * Ly]])
    ang, off = _sorted_lines(verts)
    depth = face_defocus(ang, off, np.eye(3), cube, system)
    model = OpticalModel(grid, region, None, system.cutoff, coherent=True, pad_px=64,
                         defocus=depth)
    img = model.unit_image(ang, off)
    # Reference: the strip's Fourier series over the model's period in x.
    Lx = model.Mx * p
    k = np.arange(-int(system.pupil_cutoff * Lx), int(system.pupil_cutoff * Lx) + 1)
    f = k / Lx
    ck = np.where(k == 0, (x2 - x1) / Lx, (np.exp(-2j * np.pi * f * x1)
                                           - np.exp(-2j * np.pi * f * x2))
                  / (2j * np.pi * np.where(k == 0, 1.0, k)))
    ck = ck * coherent_atf(f, system, z_mm)
    xs, _ = grid.pixel_centers()
    t, w = roots_legendre(12)  # |E|^2 has band 2 NA / lambda: 0.55 cycles per pixel
    xq = xs[:, None] + 0.5 * p * t[None, :]
    E = np.exp(2j * np.pi * f[None, None, :] * xq[..., None]) @ ck
    ref = (np.abs(E) ** 2 @ w) / 2.0
    # The same periodic field both ways: what is left is round-off and the Gauss rule's error
    # on a band-limited integrand (< 1e-12 at 12 nodes); every row is the same strip.
    # Measured 6.7e-15.
    assert np.max(np.abs(img - ref[None, :])) < 1e-10, np.max(np.abs(img - ref[None, :]))
    # ... and the defocus is seen: the in-focus strip differs by far more.
    focus = OpticalModel(grid, region, optics_transfer(system, 0.0), system.cutoff,
                         coherent=True, pad_px=64).unit_image(ang, off)
    assert np.max(np.abs(focus - ref[None, :])) > 1e-2


def _tilted_square(theta_deg, focus_mm):
    cube = CubeCorner(l=2.0)
    R = rotation_matrix(*np.deg2rad((35.0, theta_deg, 0.0)))
    system = OpticalSystem(illumination="coherent", focus_mm=focus_mm)
    B = apex_exit_world(R, cube)[:2]
    grid = PixelGrid(96, 96, 0.02, float(B[0]), float(B[1]))
    c, s = np.cos(np.deg2rad(20.0)), np.sin(np.deg2rad(20.0))
    sq = 0.6 * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
    ang, off = _sorted_lines(B + sq @ np.array([[c, s], [-s, c]]))
    depth = face_defocus(ang, off, R, cube, system)
    return grid, system, ang, off, depth, B


def _iso_depth_strips(B, depth, system, width=0.02):
    g = depth.gradient()
    e = g / np.hypot(*g)
    n = np.array([-e[1], e[0]])
    out = []
    for u in np.arange(-1.0, 1.0, width):
        a, b = B + u * e, B + (u + width) * e
        mid = B + (u + 0.5 * width) * e
        out.append((np.array([a - 3 * n, b - 3 * n, b + 3 * n, a + 3 * n]),
                    optics_transfer(system, float(depth.depth(*mid)))))
    return out


@pytest.mark.parametrize("theta_deg, focus_mm", [(45.0, 5.0), (40.0, -4.0)])
def test_blend_with_slope_terms_matches_the_source_side_strips(theta_deg, focus_mm):
    grid, system, ang, off, depth, B = _tilted_square(theta_deg, focus_mm)
    region = (0, 0, grid.width, grid.height)
    model = OpticalModel(grid, region, None, system.cutoff, coherent=True, pad_px=32,
                         defocus=depth)
    new = model.unit_image(ang, off)
    ref = OpticalModel(grid, region, None, system.cutoff, coherent=True, pad_px=32,
                       strips=_iso_depth_strips(B, depth, system)).unit_image(ang, off)
    model.cdefocus._w1 = np.zeros_like(model.cdefocus._w1)   # the image-side blend alone
    old = model.unit_image(ang, off)
    rms_new, rms_old = _rms(new, ref), _rms(old, ref)
    print(f"rms |model - strips|: with the slope terms {rms_new:.2e}, without {rms_old:.2e}")
    # Without the slope terms the routes differ by the coherent kernel's rim seeing other
    # depths (measured 2.0e-3 and 1.7e-3 of the level): the reference must see it. With them
    # what is left is second order in the depth difference across the kernel, the depth
    # blend's 1e-5 and the strips' own error (1.4e-5 between 0.02 and 0.01 mm strips):
    # measured 5.8e-5 and 2.0e-5; 10 % of the term fails a slope of the wrong sign or size.
    assert rms_old > 1e-3, rms_old
    assert rms_new < 0.1 * rms_old, (rms_new, rms_old)


def test_complex_ghost_amplitude_in_focus_is_the_in_focus_model():
    # A flat face in focus (R = I, focus 0): real fields, so the defocused model's complex
    # ghost amplitude c = u + i w must give the in-focus model's (u, v = w^2) image.
    cube = CubeCorner(l=2.0)
    v = returned_polygon(rotation_matrix(*np.deg2rad((30.0, 20.0, 0.0))), cube).vertices
    c = v.mean(0)
    grid = PixelGrid(80, 80, 0.02, float(c[0]), float(c[1]))
    ang, off = _sorted_lines(v)
    region = (0, 0, grid.width, grid.height)
    shift = np.array([0.3, -0.2])
    depth = face_defocus(ang, off, np.eye(3), cube, COHERENT)
    dm = OpticalModel(grid, region, None, COHERENT.cutoff, coherent=True, pad_px=32,
                      ghost_shift=shift, defocus=depth)
    fm = OpticalModel(grid, region, optics_transfer(COHERENT), COHERENT.cutoff, coherent=True,
                      pad_px=32, ghost_shift=shift)
    u, w = 0.03, -0.025
    a = dm.unit_image(ang, off, ghost=(u, w))
    b = fm.unit_image(ang, off, ghost=(u, w * w))
    assert np.max(np.abs(a - b)) < 1e-12, np.max(np.abs(a - b))


def test_derivatives_match_finite_differences():
    grid, system, ang, off, depth, _ = _tilted_square(40.0, 3.0)
    region = (8, 8, 80, 80)
    shift = np.array([0.25, 0.15])
    model = OpticalModel(grid, region, None, system.cutoff, coherent=True, pad_px=32,
                         ghost_shift=shift, defocus=depth)
    th = np.concatenate([np.stack([ang, off], 1).ravel(), [0.04, 0.02]])

    def image(t):
        return model.unit_image(t[0:-2:2], t[1:-2:2], ghost=(t[-2], t[-1]))

    _, dS = model.unit_image(ang, off, jac=True, ghost=(0.04, 0.02))
    steps = np.full(th.size, 1e-6)   # rad and mm: the image is smooth on that scale
    steps[-2:] = 1e-4
    for j in range(th.size):
        e = np.zeros(th.size)
        e[j] = steps[j]
        fd = (image(th + e) - image(th - e)) / (2 * steps[j])
        rel = np.linalg.norm(dS[j] - fd) / np.linalg.norm(fd)
        # Ghost amplitudes: exact (the image is quadratic in c). Lines: the edge's
        # transfer to first order in depth along it, no slope terms (module docstring):
        # measured 0.8 to 2.4 % here; 5 % fails a derivative of the wrong depth or sign.
        assert rel < (1e-6 if j >= th.size - 2 else 0.05), (j, rel)


@pytest.mark.slow
def test_tilted_face_matches_the_renderers_optics_stage():
    from cornersim.optics import form_image
    from solver.optics import defocus_map
    from solver.raster import coverage

    cube, k = CubeCorner(l=2.0), 4
    R = rotation_matrix(*np.deg2rad((30.0, 40.0, 10.0)))
    system = OpticalSystem(illumination="coherent", focus_mm=2.0)   # depths -0.2 .. 4.2 mm
    v = returned_polygon(R, cube).vertices
    c = v.mean(0)
    grid = PixelGrid(200, 180, 0.02, float(c[0]), float(c[1]))
    fine = coverage(v, grid.width * k, grid.height * k, grid.pixel_mm / k, (c[0], c[1]))
    depth_map = defocus_map(grid, k, R, cube, None, system.focus_mm)
    ref = form_image(fine.astype(np.complex128), system, grid.pixel_mm, k, depth_mm=depth_map,
                     precision="double")
    ang, off = _sorted_lines(v)
    region = (0, 0, grid.width, grid.height)
    model = OpticalModel(grid, region, None, system.cutoff, coherent=True,
                         defocus=face_defocus(ang, off, R, cube, system))
    img = model.unit_image(ang, off)
    focus = OpticalModel(grid, region, optics_transfer(system, 0.0), system.cutoff,
                         coherent=True).unit_image(ang, off)
    rms, rms_focus = _rms(img, ref), _rms(focus, ref)
    print(f"rms |model - render|: {rms:.2e}; in-focus model {rms_focus:.2e}")
    # Both routes periodise, with other periods (the coherent tails' copies: 2.8e-4 rms at
    # the model's default padding, measured from a 400-px padding), and the render's field is
    # the sub-pixel mean of the coverage (its edges move by up to 7e-4 px at k = 4,
    # docs/optics.md). Measured 3.4e-4 against 6.6e-3 for the in-focus model.
    assert rms < 5e-4, rms
    assert rms_focus > 10.0 * rms, (rms_focus, rms)


@pytest.mark.slow
def test_the_coherent_bound_of_a_defocused_image_is_larger():
    # As for incoherent light (tests/test_imagefit_defocus.py): the defocused coherent image
    # carries less information than the in-focus one, but a few mm of defocus (about one
    # depth of focus, pupil-edge phase ~1 rad) cannot make the bound many times larger.
    from solver.crb import fisher_bound, image_jacobian

    cube = CubeCorner(l=3.0)
    R = rotation_matrix(*np.deg2rad((30.0, 40.0, 10.0)))
    v = returned_polygon(R, cube).vertices
    c = v.mean(0)
    grid = PixelGrid(240, 220, 0.02, float(c[0]), float(c[1]))
    b = {}
    for defocus in (False, True):
        system = OpticalSystem(illumination="coherent", defocus=defocus, focus_mm=3.0)
        jac = image_jacobian(R, grid, cube, optics=system, ghost_phase=1.0)
        b[defocus] = fisher_bound(jac, 1e4, read_e=5.0).geodesic_rms
    print("coherent bound in focus / defocused (rad):", b)  # measured ratio 1.14
    assert 1.02 < b[True] / b[False] < 3.0, b
