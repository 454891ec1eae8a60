"""Coherent (laser) imaging of the path classes: the first ghost interferes with the primary with
the phase of its optical path (cornersim.pipeline.optics_stage, phased_field, optics_label).

Judges: the phase from the independent float64 trace (tests/_path_trace.py), the ghost's
amplitude from the Fresnel equations written out here, and the two-beam formula
``|1 + a e^{i phi}|^2``. Small renders (l = 2 mm, 96 px of 0.04 mm, k = 7), in focus.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cornersim.pipeline import (
    SampleSpec,
    optics_grid,
    optics_label,
    optics_stage,
    render_paths_stage,
    render_stage,
    run_sample,
)
from cornersim.render import RenderParams
from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.optics import OpticalSystem
from solver.pixel_grid import PixelGrid
from tests._path_trace import trace_opl
from tests.test_render_paths import _ghost_shift_world, _inside

L_MM, N, WIDTH, PIXEL = 2.0, 1.51, 96, 0.04
LAMBDA_MM = 632.8e-6
COHERENT = OpticalSystem(defocus=False, illumination="coherent")


def _params(pose, **kw) -> RenderParams:
    R = rotation_matrix(*np.deg2rad(pose))
    c = returned_polygon(R, CubeCorner(L_MM, N)).centroid
    return RenderParams(phi_deg=pose[0], theta_deg=pose[1], gamma_deg=pose[2], l=L_MM, n=N,
                        pixel_mm=PIXEL, width=WIDTH, height=WIDTH,
                        center=(float(c[0]), float(c[1])), **kw)


def _traced_phase(R) -> float:
    """k (OPL_3 - OPL_1) from rays of the independent trace that return along +z."""
    g = np.linspace(-1.5 * L_MM, 1.5 * L_MM, 61)
    xy = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    opl = []
    for m in (1, 3):
        o, _, dout, _ = trace_opl(R, CubeCorner(L_MM, N), xy, (0.0, 0.0, 0.0), m)
        ok = np.isfinite(o) & (np.abs(dout[:, 2] - 1.0) < 1e-12)
        opl.append(float(np.median(o[ok])))
    return 2.0 * math.pi * (opl[1] - opl[0]) / LAMBDA_MM


def _ghost_amplitude(theta_deg: float) -> float:
    """sqrt(ghost / primary) = the unpolarised internal reflectance of the entrance face
    (two reflections), (r_s^2 + r_p^2) / 2 at the refraction angle."""
    c = math.cos(math.radians(theta_deg))
    ct = math.sqrt(1.0 - (1.0 - c * c) / (N * N))
    rs = (N * ct - c) / (N * ct + c)
    rp = (N * c - ct) / (N * c + ct)
    return 0.5 * (rs * rs + rp * rp)


# Two poses whose ghost phases are nearly opposite (cos phi = -1.000 and +0.968): the
# interference lowers the overlap by 8 % in one and raises it by 8 % in the other.
@pytest.mark.parametrize("pose", [(10.0, 8.0, 0.0), (10.0, 9.0, 0.0)])
def test_ghost_interferes_with_the_primary_with_the_phase_of_its_path(pose):
    p = _params(pose)
    R = p.rotation()
    phi = _traced_phase(R)
    a = _ghost_amplitude(pose[1])
    fine, k = optics_grid(p, COHERENT)
    classes, _ = render_paths_stage(fine)
    full = optics_stage(classes, COHERENT, p, k).astype(float).ravel()
    alone = optics_stage({"primary": classes["primary"]}, COHERENT, p, k).astype(float).ravel()

    grid = PixelGrid(WIDTH, WIDTH, PIXEL, *p.center)
    x, y = grid.pixel_centers()
    X, Y = np.meshgrid(x, y)
    pts = np.stack([X.ravel(), Y.ravel()], -1)
    H = returned_polygon(R, CubeCorner(L_MM, N)).vertices
    s = _ghost_shift_world(R, L_MM, N)
    fc = COHERENT.na / COHERENT.wavelength_mm
    # Far from the edges each polygon's field is its level times (1 + eps), the coherent edge
    # ringing: |eps| <= 6 / (2 pi^2 fc x) for six edges at >= x (the field ESF's tail
    # cos(y) / (pi y), y = 2 pi fc x). The ratio to the primary alone then errs by at most
    # 2 a (|eps_p| + |eps_g|).
    x_min = 0.5
    eps = 6.0 / (2.0 * math.pi**2 * fc * x_min)
    both = _inside(H, pts, x_min) & _inside(H + s, pts, x_min)
    assert both.sum() > 300
    want = abs(1.0 + a * np.exp(1j * phi)) ** 2
    ratio = full[both] / alone[both]
    np.testing.assert_allclose(ratio, want, rtol=0, atol=2.0 * a * 2.0 * eps)
    # The bound is well below the swing a wrong phase or an intensity sum would cause.
    assert 2.0 * a * 2.0 * eps < 0.1 * abs(want - (1.0 + a * a))
    # The primary-only part (H outside H + s): the ghost's field there is its edges' tail,
    # a * 6 / (2 pi^2 fc x), so the image is the primary's alone to 2 (1 + eps) times that.
    x_only = 0.3
    eps_g = a * 6.0 / (2.0 * math.pi**2 * fc * x_only)
    only = _inside(H, pts, x_only) & ~_inside(H + s, pts, -x_only)
    assert only.sum() > 20
    tol = 2.0 * (1.0 + 6.0 / (2.0 * math.pi**2 * fc * x_only)) * eps_g
    np.testing.assert_allclose(full[only], alone[only], rtol=0, atol=tol)
    assert tol < 0.2 * 2.0 * a  # the ghost's cross term inside is 2 a


def test_coherent_label_records_the_ghost_phase():
    p = dataclasses.replace(_params((10.0, 8.0, 0.0)), width=32, height=32)
    result = run_sample(SampleSpec(render=p, optics=COHERENT))
    block = result.label["optics"]
    assert block["illumination"] == "coherent" and block["ghost_interferes"] is True
    assert block["ghost_phase_model"] == "scalar"
    phi = _traced_phase(p.rotation())
    assert math.cos(block["ghost_phase_rad"]) == pytest.approx(math.cos(phi), abs=1e-8)
    assert math.sin(block["ghost_phase_rad"]) == pytest.approx(math.sin(phi), abs=1e-8)
    assert block["ghost_opd_mm"] == pytest.approx(phi * LAMBDA_MM / (2 * math.pi), abs=1e-9)
    base = optics_label(COHERENT, block["supersampling"])  # the keys before: all kept
    assert {k: block[k] for k in base} == base
    assert optics_label(COHERENT, 7, dataclasses.replace(p, round_trips=1))[
        "ghost_interferes"] is False
    assert optics_label(COHERENT, 7, dataclasses.replace(p, ar_coating=True))[
        "ghost_interferes"] is False
    assert "ghost_phase_rad" not in optics_label(OpticalSystem(defocus=False), 7, p)


def test_incoherent_pipeline_images_the_single_render():
    # Incoherent light adds intensities: the pipeline images render()'s one image, bit for bit
    # the same as before the path classes existed (no class renders on this path).
    p = dataclasses.replace(_params((10.0, 8.0, 0.0)), width=32, height=32)
    system = OpticalSystem(defocus=False)
    got = run_sample(SampleSpec(render=p, optics=system)).irradiance
    fine, k = optics_grid(p, system)
    irradiance, _ = render_stage(fine)
    assert np.array_equal(got, optics_stage(irradiance, system, p, k))


@pytest.mark.parametrize("pose", [(10.0, 0.5, 0.0), (10.0, 8.0, 0.0), (130.0, 8.0, 25.0)])
def test_scalar_phase_is_the_vector_one_where_the_back_faces_keep_the_polarisation(pose):
    # The vector trace (tests/_prt.py) of the primary and the ghost through one exit point,
    # unpolarised light. With perfectly conducting back faces every trip returns the field
    # unchanged, so the ghost differs only by the two entrance-face reflections: r_s^2 and
    # r_p^2 are real and > 0 (no phase: psi = 0 to round-off) and nearly equal (visibility
    # V ~ mean(r_s^2, r_p^2) / rms(r_s^2, r_p^2) >= 0.9995 at <= 8 deg, Cauchy-Schwarz <= 1):
    # the scalar model's |1 + a exp(i k OPD)|^2.
    from tests._prt import ghost_coherence

    for q in [(0.05, 0.02), (-0.3, 0.1), (0.0, 0.4)]:
        r = ghost_coherence(pose, L_MM, N, q, back="conductor")
        assert r is not None
        assert abs(r["psi_rad"]) < 1e-9
        assert 0.9995 <= r["V"] <= 1.0 + 1e-12
        assert r["sqrt_g"] == pytest.approx(_ghost_amplitude(pose[1]), rel=5e-3)


def test_tir_back_faces_change_the_ghost_polarisation():
    # The documented limit of the scalar model (docs/optics.md): under TIR the s and p phases
    # of the six extra back-face reflections differ, the ghost leaves in another polarisation
    # and interferes with the primary with visibility 0.1-0.6 and an extra phase, depending
    # on the pose and on the sectors (face orders) of its three trips.
    from tests._prt import ghost_coherence

    vis = []
    for q in [(0.05, 0.02), (-0.3, 0.1), (0.0, 0.4)]:
        r = ghost_coherence((10.0, 8.0, 0.0), L_MM, N, q, back="air")
        vis.append(r["V"])
        assert 0.05 < r["V"] < 0.7
        assert abs(r["psi_rad"]) > 0.5
    assert max(vis) - min(vis) > 0.1  # sector-dependent
