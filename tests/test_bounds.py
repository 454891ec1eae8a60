"""``cornersim.bounds.label_bound``: the bound of the label's own corner, on real renders.

Each render is ``cornersim render`` (Mitsuba, the default 12-bit sensor, 96 x 96 px at
0.04 mm, l = 1.5 mm, pose (200, 20, -20) deg, under a second each) of a corner the ideal
triangle is not: hollow, round and hex cuts, a chamfer, dihedral errors, with the render's
default diffraction optics (incoherent) or ``--optics ideal``. The bound must be the one of
the label's corner (:func:`solver.sidecar.cube_of`) by the model
:func:`cornersim.bounds.corner_model` names, checked against the bound functions called
directly and, where two models bound the same image, against each other.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cornersim.bounds import (
    FREE_APEX,
    KNOWN_APEX,
    POLYGON_MODEL,
    REGION_MODEL,
    STRIPS_MODEL,
    corner_model,
    label_bound,
    lit_level,
    noise_terms,
)
from cornersim.io import read_exr
from cornersim.sensor import SensorParams
from solver.crb import fisher_bound, image_jacobian, jacobian_of
from solver.crb_cut import crb_cut
from solver.cube_corner import CubeCorner
from solver.optics import OpticalSystem
from solver.pixel_grid import PixelGrid
from solver.sidecar import cube_of, label_values

POSE = ("--phi", "200", "--theta", "20", "--gamma", "-20")
SMALL = ("--l", "1.5", "--pixel-size", "0.04", "--width", "96", "--height", "96",
         "--sensor", "default")
RENDERS = {
    "hollow": ("--hollow", "--coating", "silver"),
    "hollow_ideal": ("--hollow", "--coating", "silver", "--optics", "ideal"),
    "round": ("--cut", "round", "--diameter", "2.0"),
    "hex_ideal": ("--cut", "hex", "--diameter", "2.0", "--optics", "ideal"),
    "chamfer": ("--chamfer", "0.03"),
    "chamfer_ideal": ("--chamfer", "0.03", "--optics", "ideal"),
    "triangle_ideal": ("--optics", "ideal"),
}
#: Two routes to one bound of the same geometric image (solver.crb: rotation vector, every
#: pixel; solver.crb_cut: the angles themselves, the pixels a boundary crosses, the others in
#: closed form) differ only by their central differences' truncation (steps 1e-5 rad:
#: ~1e-10 relative) and the angle Jacobian's rounding (1e-16 / 1e-7 rad steps: ~1e-8);
#: 1e-6 is far above both and far below any difference of model (measured: at most 1.3e-8;
#: the exact dihedral region against the ideal faces' polygon differs by 2e-3).
SAME_IMAGE_RTOL = 1e-6


@pytest.fixture(scope="module")
def renders(tmp_path_factory):
    from cornersim.cli import main as cornersim_main

    folder = tmp_path_factory.mktemp("bounds")
    out = {}
    for name, args in RENDERS.items():
        path = folder / f"{name}.exr"
        assert cornersim_main(["render", *POSE, *SMALL, *args, "--out", str(path)]) == 0
        label = json.loads(path.with_suffix(".json").read_text())
        out[name] = (label, lit_level(read_exr(path)))
    return out


def _parts(label, level):
    """What label_bound takes from a label: pose, grid, corner, optics, light, noise."""
    values = label_values(label)
    grid = PixelGrid(label["width"], label["height"], label["pixel_mm"],
                     *label["image_center_mm"])
    system = OpticalSystem(**values["optics"]) if values.get("optics") else None
    block = label["sensor"]
    bright = level * block["electrons_at_unit_irradiance"]
    noise = noise_terms(SensorParams(**block["parameters"]))
    return np.asarray(label["R"], float), grid, cube_of(values), system, bright, noise


def _cut(label, level, free=True):
    R, grid, cube, system, bright, noise = _parts(label, level)
    return crb_cut(R, grid, bright, cube, dark_e=noise["dark_e"], read_noise_e=noise["read_e"],
                   quant_step_e=noise["quant_e"], prnu=noise["prnu"], free_translation=free,
                   system=system)


def _close(a: dict, b: dict, rtol: float) -> None:
    for k in ("phi", "theta", "gamma", "geodesic", "normal"):
        assert math.isfinite(a[k]) and a[k] > 0, (k, a)
        assert a[k] == pytest.approx(b[k], rel=rtol), (k, a[k], b[k])


def test_a_hollow_corner_has_its_own_bound(renders):
    """The defect: a hollow label (n = 1) raised "n must be a refractive index > 1"."""
    label, level = renders["hollow"]
    assert label["n"] == 1.0 and label["optics"]["model"] == "diffraction"
    got = label_bound(label, level)
    assert got["bound_model"] == POLYGON_MODEL and got["bound_omits"] == ()
    R, grid, cube, system, bright, noise = _parts(label, level)
    assert cube.hollow
    jac = image_jacobian(R, grid, cube, translation=True, optics=system)
    direct = fisher_bound(jac, bright, **noise, free_translation=True).sigmas()
    _close(got["sigma"], direct, 1e-12)  # the same computation
    # The outline fit's optics model (solver.outline.optics, no ghost for a hollow corner)
    # bounds the same image by another route (an analytic spectrum, not a supersampled
    # coverage): measured 3.4e-4 apart; 1 % is the discretisations' room.
    _close(got["sigma"], _region_sigmas(_cut(label, level), R), 1e-2)


def _region_sigmas(bound, R):
    from cornersim.bounds import region_sigmas

    return region_sigmas(bound, R)


def test_a_hollow_corner_geometric_bound_is_the_same_by_both_routes(renders):
    label, level = renders["hollow_ideal"]
    got = label_bound(label, level, apex=KNOWN_APEX)
    R = np.asarray(label["R"], float)
    # Not the solid triangle of the same l (what label_bound took before): n = 1.51 refracts
    # the light, its polygon is another (geodesic bounds measured 7.98 against 9.88 arcsec).
    solid = label_bound({k: v for k, v in label.items() if k != "cube"} | {"n": 1.51}, level,
                        apex=KNOWN_APEX)["sigma"]
    assert abs(solid["geodesic"] / got["sigma"]["geodesic"] - 1) > 0.1
    _close(got["sigma"], _region_sigmas(_cut(label, level, free=False), R), SAME_IMAGE_RTOL)


def test_a_round_cut_is_crb_cuts_bound_without_the_roll(renders):
    label, level = renders["round"]
    assert label["cube"]["cut"] == "round" and label["optics"]["model"] == "diffraction"
    for apex, free in ((FREE_APEX, True), (KNOWN_APEX, False)):
        got = label_bound(label, level, apex=apex)
        assert got["bound_model"] == REGION_MODEL and got["bound_omits"] == ()
        ref = _cut(label, level, free)
        assert ref.observable == ("phi", "theta")
        s = got["sigma"]
        assert s["phi"] == ref.sigma[0] and s["theta"] == ref.sigma[1]
        # A round cut's outline is the same at every roll: no bound on gamma or the geodesic.
        assert math.isnan(s["gamma"]) and math.isnan(s["geodesic"])
        # The normal moves sin(theta) per radian of phi and 1 per radian of theta, at right
        # angles: its bound from the (phi, theta) covariance alone.
        theta = math.radians(20.0)
        assert s["normal"] == pytest.approx(math.hypot(math.sin(theta) * ref.sigma[0],
                                                       ref.sigma[1]), rel=1e-12)
        assert s["normal"] > 0


def test_a_hex_cut_region_bound_is_its_polygon_bound(renders):
    """The region's bound (angles) converted to the scored geodesic and normal is the
    polygon's (rotation vector) for a hex cut, whose region is a polygon."""
    label, level = renders["hex_ideal"]
    got = label_bound(label, level)
    assert got["bound_model"] == REGION_MODEL
    R, grid, cube, _, bright, noise = _parts(label, level)
    jac = image_jacobian(R, grid, cube, translation=True)
    _close(got["sigma"], fisher_bound(jac, bright, **noise, free_translation=True).sigmas(),
           SAME_IMAGE_RTOL)


def test_a_chamfered_corner_has_its_bands(renders):
    from solver.edge_lines.band_image import chamfered_coverage

    label, level = renders["chamfer_ideal"]
    got = label_bound(label, level)
    assert got["bound_model"] == REGION_MODEL
    R, grid, cube, _, bright, noise = _parts(label, level)
    assert cube.chamfer_mm == 0.03
    # The polygon less its bands as strips, every pixel: the same geometric image.
    jac = jacobian_of(lambda Rk, t: chamfered_coverage(Rk, cube, grid, t), R, cube.l,
                      translation=True)
    strips = fisher_bound(jac, bright, **noise, free_translation=True).sigmas()
    _close(got["sigma"], strips, SAME_IMAGE_RTOL)
    # Through the optics the bound has the bands too: crb_cut's, not the polygon's.
    label, level = renders["chamfer"]
    got = label_bound(label, level)
    assert got["bound_model"] == REGION_MODEL and got["bound_omits"] == ()
    _close(got["sigma"], _region_sigmas(_cut(label, level), np.asarray(label["R"])), 1e-12)
    R, grid, cube, system, bright, noise = _parts(label, level)
    polygon = fisher_bound(image_jacobian(R, grid, cube, translation=True, optics=system),
                           bright, **noise, free_translation=True).sigmas()
    # The bands' edges tell the roll: without them the roll's bound is larger (measured 12.9
    # against 9.2 arcsec at this pose).
    assert got["sigma"]["gamma"] < 0.9 * polygon["gamma"]


def test_the_ideal_triangle_keeps_its_bound(renders):
    label, level = renders["triangle_ideal"]
    got = label_bound(label, level)
    assert got["bound_model"] == POLYGON_MODEL and got["bound_omits"] == ()
    R, grid, _, _, bright, noise = _parts(label, level)
    jac = image_jacobian(R, grid, CubeCorner(1.5, 1.51), translation=True)
    _close(got["sigma"], fisher_bound(jac, bright, **noise, free_translation=True).sigmas(),
           1e-12)


def test_what_no_model_bounds_is_said():
    coherent = OpticalSystem(illumination="coherent")
    incoherent = OpticalSystem()
    round_cut = CubeCorner(1.5, 1.51, cut="round", diameter_mm=2.0)
    model, why = corner_model(round_cut, coherent)
    assert model is None and "coherent" in why[0] and "round cut" in why[0]
    mount = CubeCorner(1.5, 1.51, mount_diameter_mm=1.8)
    assert corner_model(mount, coherent)[0] is None
    assert corner_model(mount, incoherent) == (REGION_MODEL, ())
    # A sensor PSF on the geometric image: the region has none, so it says so ...
    model, omits = corner_model(round_cut, None, blur_px=0.5)
    assert model == REGION_MODEL and "PSF" in omits[0]
    # ... and a straight outline keeps the blur with its polygon, less what that lacks.
    chamfered = CubeCorner(1.5, 1.51, chamfer_mm=0.03)
    assert corner_model(chamfered, None, blur_px=0.5) == (STRIPS_MODEL, ())
    model, omits = corner_model(chamfered, coherent)
    assert model == POLYGON_MODEL and "bands" in omits[0]
    dihedral = CubeCorner(1.5, 1.51, dihedral_errors_arcsec=(20.0, -10.0, 5.0))
    assert corner_model(dihedral, None) == (REGION_MODEL, ())  # the exact six-order region
    model, omits = corner_model(dihedral, coherent)
    assert model == POLYGON_MODEL and "dihedral" in omits[0]
    round_dihedral = CubeCorner(1.5, 1.51, cut="round", diameter_mm=2.0,
                                dihedral_errors_arcsec=(20.0, 0.0, 0.0))
    model, omits = corner_model(round_dihedral, incoherent)
    assert model == REGION_MODEL and "ideal faces" in omits[0]
    for cube in (CubeCorner(1.5, 1.51), CubeCorner(1.5, hollow=True),
                 CubeCorner(1.5, 1.51, entrance_chamfer_mm=0.05, wedge_arcsec=60.0)):
        for system in (None, incoherent, coherent):
            assert corner_model(cube, system, 0.5) == (POLYGON_MODEL, ())


def test_an_unbounded_label_says_why(renders):
    label, level = renders["round"]
    coherent = {**label, "optics": {**label["optics"], "illumination": "coherent"}}
    got = label_bound(coherent, level)
    assert got["sigma"] is None and got["bound_model"] is None
    assert "coherent" in got["bound_omits"][0]
    none = label_bound(label, level, bound=False)
    assert none["sigma"] is None and none["bound_model"] is None and none["bound_omits"] == ()


def test_the_report_takes_unobservable_and_missing_bounds(renders):
    """validate's report (cornersim.report) on a round cut (gamma, geodesic NaN) and a label
    with no bound: those entries are '-' (None), the rest scored."""
    from cornersim.report import context, score_rows, summarize, table

    label, level = renders["round"]
    coherent = {**label, "optics": {**label["optics"], "illumination": "coherent"}}
    labels = [{**lb, "sample": {"index": i, "image": f"{i}.png"}}
              for i, lb in enumerate((label, coherent))]
    bounds = [label_bound(lb, level) for lb in labels]
    # Estimates 1 arcsec off in theta: the first as the solver reports a round cut (roll not
    # observable: rotation and gamma_deg null), the second with a rotation.
    from solver.conventions import angles_from_rotation, rotation_matrix

    phi, theta, gamma = angles_from_rotation(np.asarray(label["R"], float))
    R_est = rotation_matrix(phi, theta + math.radians(1 / 3600), gamma)
    records = [{"status": "ok", "rotation": None, "phi_deg": math.degrees(phi),
                "theta_deg": math.degrees(theta) + 1 / 3600, "gamma_deg": None},
               {"status": "ok", "rotation": R_est.tolist()}]
    rows = score_rows(labels, records, bounds)
    # The normal moves by the theta error (1 arcsec); the roll and the geodesic: not scored.
    assert rows[0]["normal_arcsec"] == pytest.approx(1.0, rel=1e-6)
    assert rows[0]["theta_arcsec"] == pytest.approx(1.0, rel=1e-6)
    assert abs(rows[0]["phi_arcsec"]) < 1e-6
    assert rows[0]["gamma_arcsec"] is None and rows[0]["geodesic_arcsec"] is None
    assert rows[1]["geodesic_arcsec"] == pytest.approx(1.0, rel=1e-6)
    assert rows[0]["crb_gamma_arcsec"] is None and rows[0]["crb_geodesic_arcsec"] is None
    assert rows[0]["crb_theta_arcsec"] > 0 and rows[0]["bound_model"] == REGION_MODEL
    assert all(rows[1][f"crb_{m}_arcsec"] is None for m in ("phi", "theta", "gamma"))
    assert rows[1]["bound_model"] is None and "coherent" in rows[1]["bound_omits"]
    summary = summarize(rows)
    assert summary["bound"]["gamma"] is None and summary["bound"]["geodesic"] is None
    # One sample has a theta bound: its error (1 arcsec) over it.
    assert summary["bound"]["theta"]["ratio"] == pytest.approx(
        1.0 / rows[0]["crb_theta_arcsec"], rel=1e-6)
    text = table(summary)
    assert "| gamma |" in text and "| geodesic |" in text
    facts = dict(context({}, labels, rows, None))
    assert "solver.crb_cut" in facts["bound"] and "observable angles" in facts["bound"]
    assert "coherent light through a round cut (1 of 2 samples)" in facts["bound leaves out"]
    assert facts["cube"].endswith(", cut round")
