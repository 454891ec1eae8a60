"""The one pipeline (cornersim.pipeline): stage order, the optics stage, its label block.

Real renders with Mitsuba at small sizes; the optics stage is judged against the ideal image of
the same pose (energy, centroid) and the defocus map against the geometry of the tilted face.
"""

import dataclasses
import math

import numpy as np
import pytest

from cornersim.errors import CornersimError
from cornersim.pipeline import (
    DEFAULT_OPTICS,
    STAGES,
    Exposure,
    SampleSpec,
    optics_grid,
    resolve_optics,
    run_sample,
)
from cornersim.pipeline.window import optics_window
from cornersim.render import RenderParams
from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.optics import OpticalSystem, apex_exit_world, face_defocus_mm
from solver.pixel_grid import PixelGrid

L_MM = 2.0
POSE = (10.0, 20.0, 0.0)


def _params(width=96, pixel=0.05, pose=POSE) -> RenderParams:
    R = rotation_matrix(*np.deg2rad(pose))
    c = returned_polygon(R, CubeCorner(L_MM)).centroid
    return RenderParams(phi_deg=pose[0], theta_deg=pose[1], gamma_deg=pose[2], l=L_MM,
                        pixel_mm=pixel, width=width, height=width,
                        center=(float(c[0]), float(c[1])))


def test_stage_order_is_the_documented_one():
    assert STAGES == ("pose", "scene", "render", "optics", "sense", "measure", "invert", "score")


def test_ideal_optics_renders_on_the_camera_grid():
    params = _params()
    assert optics_grid(params, None) == (params, 1)


def test_the_default_optics_is_diffraction_at_the_renders_stop():
    # The physical default (issue 10, item 6): a sample that names no optics is imaged through
    # the diffraction-limited stop of its render's acceptance, at its wavelength, incoherent
    # light, defocus on; None or "ideal" is the geometric image.
    params = dataclasses.replace(_params(), acceptance_deg=0.4, wavelength_nm=850.0)
    assert SampleSpec(render=params).optics == DEFAULT_OPTICS == "diffraction"
    system = resolve_optics(params)
    assert system == OpticalSystem(na=math.sin(math.radians(0.4)), wavelength_nm=850.0)
    assert system.illumination == "incoherent" and system.defocus and system.focus_mm == 0.0
    assert resolve_optics(params, None) is None and resolve_optics(params, "ideal") is None
    assert resolve_optics(params, system) is system
    with pytest.raises(CornersimError, match="optics must be"):
        resolve_optics(params, "blurry")


def test_a_sample_without_optics_is_labelled_diffraction():
    # The label is the record of what made the image: it names the model either way. (A
    # 48 px frame, a 288 x 288 render at k = 6: the label, not the whole polygon, is checked.)
    params = _params(width=48)
    label = run_sample(SampleSpec(render=params)).label
    assert label["optics"] == {"model": "diffraction", **resolve_optics(params).to_dict(),
                               "supersampling": 6}
    assert run_sample(SampleSpec(render=params, optics=None)).label["optics"] == {
        "model": "ideal"}


def test_diffraction_renders_finer_with_the_stop_as_acceptance():
    params = _params()
    system = OpticalSystem(na=0.0087)
    fine, k = optics_grid(params, system)
    # k = ceil(2 * 4 NA p / lambda) = ceil(5.50) at 0.05 mm (cornersim.optics docs).
    assert k == 6
    # The frame's window (cornersim.pipeline.window): the frame holds the returned polygon but
    # not the whole glass, so it is extended by whole pixels where the glass reaches beyond it
    # (tests/test_optics_guard.py).
    window = optics_window(params, system)
    assert window and (fine.width, fine.height) == ((96 + window.left + window.right) * k,
                                                    (96 + window.top + window.bottom) * k)
    assert fine.pixel_mm == pytest.approx(0.05 / k, rel=1e-15)
    assert fine.acceptance_deg == pytest.approx(math.degrees(math.asin(0.0087)), rel=1e-12)
    # The finer render traces the camera's own beam cells (tests/test_render_cells.py).
    assert fine.cell_px == k and fine.samples() == params.samples()


@pytest.fixture(scope="module")
def ideal_and_diffraction():
    params = _params()
    ideal = run_sample(SampleSpec(render=params, optics=None))
    system = OpticalSystem(defocus=False)
    diff = run_sample(SampleSpec(render=params, optics=system))
    return params, ideal, diff, system


def test_diffraction_conserves_the_returned_power(ideal_and_diffraction):
    _, ideal, diff, _ = ideal_and_diffraction
    # The frame holds the polygon with a margin of >= 0.3 mm; the incoherent PSF's power beyond
    # r is ~ 2 lambda / (pi^2 NA r) (docs/optics.md), so at most ~2 % of the power near the
    # border spills out of the frame; over the whole polygon the loss is well below 1 %.
    ratio = diff.irradiance.sum() / ideal.irradiance.sum()
    assert 0.99 < ratio <= 1.0 + 1e-6


def test_diffraction_keeps_the_centroid(ideal_and_diffraction):
    _, ideal, diff, _ = ideal_and_diffraction

    def centroid(img):
        v, u = np.indices(img.shape)
        return np.array([(u * img).sum(), (v * img).sum()]) / img.sum()

    # A real, even PSF moves no centroid; what spills out of the frame can, by at most the
    # spilled fraction times the frame's half-width (< 1e-2 * 48 px); measured ~1e-3 px.
    assert np.max(np.abs(centroid(ideal.irradiance) - centroid(diff.irradiance))) < 0.02


def test_diffraction_blurs_the_edges(ideal_and_diffraction):
    _, ideal, diff, _ = ideal_and_diffraction
    # The ideal image has only box-pixel edges (values strictly between 0 and the level in one
    # pixel per edge row); the Airy blur (sigma ~ 17 um = 0.34 px) spreads every edge over a
    # few pixels, so more pixels are partly lit.
    def partial(img):
        level = np.median(img[img > 0.5 * img.max()])
        return int(np.count_nonzero((img > 0.02 * level) & (img < 0.98 * level)))

    assert partial(diff.irradiance) > 1.5 * partial(ideal.irradiance)


def test_label_describes_the_camera_and_the_optics(ideal_and_diffraction):
    params, ideal, diff, system = ideal_and_diffraction
    assert diff.label["pixel_mm"] == params.pixel_mm
    assert (diff.label["width"], diff.label["height"]) == (96, 96)
    assert diff.label["ideal_polygon"] == ideal.label["ideal_polygon"]
    assert diff.label["acceptance_deg"] == pytest.approx(system.acceptance_deg, rel=1e-12)
    assert diff.label["optics"] == {"model": "diffraction", **system.to_dict(),
                                    "supersampling": 6}


def test_frames_are_sensed_solved_and_scored():
    params = _params()
    res = run_sample(SampleSpec(
        render=params, optics=None, exposures=(Exposure("ideal", 0, quantization_step=0.0),
                                  Exposure("default", 3)),
        solve=__import__("solver.solve", fromlist=["SolveOptions"]).SolveOptions(
            params.pixel_mm, params.center[0], params.center[1], CubeCorner(L_MM))))
    assert [f.record["status"] for f in res.frames] == ["ok", "ok"]
    assert set(res.frames[0].errors) == {"geodesic", "normal", "theta", "phi", "gamma"}
    assert set(res.timing_s) == {"render", "optics", "sense", "solve"}


# -- the defocus map ----------------------------------------------------------------------------

def test_defocus_is_zero_at_b_and_the_focus_offset_shifts_it():
    R = rotation_matrix(*np.deg2rad([30.0, 25.0, 10.0]))
    cube = CubeCorner(12.1, 1.51)
    B = apex_exit_world(R, cube)
    assert face_defocus_mm(B[0], B[1], R, cube) == pytest.approx(0.0, abs=1e-12)
    # Focus 1.5 mm nearer the lens than B: B lies 1.5 mm behind the focus plane.
    assert face_defocus_mm(B[0], B[1], R, cube, focus_mm=1.5) == pytest.approx(1.5, abs=1e-12)


def test_defocus_grows_away_from_the_lens_along_the_tilt():
    # The face's normal N = R e_z leans towards azimuth phi; moving by s along (cos phi, sin phi)
    # from B goes down the face (away from the lens, +z in the world) by s tan(theta): the
    # defocus (> 0 farther from the lens) grows by s tan(theta); across it, nothing changes.
    phi, theta = np.deg2rad(30.0), np.deg2rad(25.0)
    R = rotation_matrix(phi, theta, 0.2)
    cube = CubeCorner(12.1, 1.51)
    B = apex_exit_world(R, cube)
    s = 3.0
    along = B[:2] + s * np.array([np.cos(phi), np.sin(phi)])
    across = B[:2] + s * np.array([-np.sin(phi), np.cos(phi)])
    assert face_defocus_mm(*along, R, cube) == pytest.approx(s * np.tan(theta), rel=1e-12)
    assert face_defocus_mm(*across, R, cube) == pytest.approx(0.0, abs=1e-12)


def test_defocus_is_the_distance_to_the_actual_face_plane():
    # Independent geometry: the face point above (x, y) from the body-frame plane z_b = l.
    R = rotation_matrix(*np.deg2rad([200.0, 35.0, -20.0]))
    t = np.array([0.3, -0.2, 5.0])
    cube = CubeCorner(7.0, 1.6)
    B = apex_exit_world(R, cube, t)
    rng = np.random.default_rng(np.random.SeedSequence(7))
    for x, y in rng.uniform(-4, 4, (5, 2)):
        # Solve R^T (w - t) . e_z = l for w = (x, y, z).
        n = R[:, 2]
        z = t[2] + (cube.l - n[0] * (x - t[0]) - n[1] * (y - t[1])) / n[2]
        assert np.dot(R.T @ (np.array([x, y, z]) - t), [0, 0, 1]) == pytest.approx(cube.l)
        assert face_defocus_mm(x, y, R, cube, t, focus_mm=0.7) == pytest.approx(
            B[2] + 0.7 - z, abs=1e-12)


def test_defocus_map_follows_the_pixel_grid():
    from solver.optics import defocus_map

    R = rotation_matrix(*np.deg2rad([0.0, 20.0, 0.0]))  # tilt towards +x
    cube = CubeCorner(4.0)
    grid = PixelGrid(8, 6, 0.1, 0.5, -0.2)
    z = defocus_map(grid, 2, R, cube)
    assert z.shape == (12, 16)
    # Columns grow with +x: the defocus rises along a row by d tan(theta) per sub-pixel.
    assert np.allclose(np.diff(z, axis=1), 0.05 * np.tan(np.deg2rad(20.0)), atol=1e-12)
    assert np.allclose(np.diff(z, axis=0), 0.0, atol=1e-12)


def test_the_float32_defocus_map_is_the_float64_one_rounded():
    # The pipeline's map (float32, the row and column terms of the plane added in float32):
    # float32 rounding of terms up to ~2 max|z| is ~2.4e-7 of max|z|; 1e-6 bounds it, while a
    # misplaced row or column would be off by a sub-pixel's d tan(theta) ~ 1e-3 mm.
    from solver.optics import defocus_map

    R = rotation_matrix(*np.deg2rad([30.0, 25.0, 10.0]))
    cube = CubeCorner(12.1, 1.51)
    grid = PixelGrid(64, 48, 0.2, 1.5, -0.7)
    z64 = defocus_map(grid, 3, R, cube, (0.2, -0.1, 0.0), focus_mm=0.4)
    z32 = defocus_map(grid, 3, R, cube, (0.2, -0.1, 0.0), focus_mm=0.4, dtype=np.float32)
    assert z32.dtype == np.float32 and z32.shape == z64.shape
    assert np.abs(z32 - z64).max() < 1e-6 * np.abs(z64).max()


def test_optics_system_rejects_bad_focus_and_fill():
    from solver.optics import OpticsError

    with pytest.raises(OpticsError, match="focus"):
        OpticalSystem(focus_mm=float("nan"))
    with pytest.raises(OpticsError, match="fill factor"):
        OpticalSystem(fill_factor=0.0)
    assert dataclasses.asdict(OpticalSystem())["fill_factor"] == 1.0


def test_coherent_image_matches_the_analytic_polygon_model():
    """Two independent routes to the coherent image of the same pose: the renderer through the
    optics stage, and the analytic polygon transform through the amplitude transfer
    (solver.imagefit.model). The render without the ghost (one round trip) is a uniform
    polygon up to the Fresnel variation of the level (< 2e-3 at 20 deg); the mean field per
    sub-pixel must be ``c sqrt(E)`` at a partly covered sub-pixel: ``sqrt(c E)`` (the naive
    field) puts the edges off by tens of millipixels and the pixels off by ~4 % of the level.
    """
    from cornersim.pipeline import coherent_field  # noqa: F401 - the function under test
    from solver.imagefit.model import model_image
    from solver.optics import optics_transfer

    params = dataclasses.replace(_params(width=96, pixel=0.04), round_trips=1)
    system = OpticalSystem(defocus=False, illumination="coherent")
    img = run_sample(SampleSpec(render=params, optics=system)).irradiance.astype(float)
    ideal = run_sample(SampleSpec(render=params, optics=None)).irradiance
    level = float(np.median(ideal[ideal > 0.5 * ideal.max()]))
    R = rotation_matrix(*np.deg2rad(POSE))
    poly = returned_polygon(R, CubeCorner(L_MM))
    grid = PixelGrid(96, 96, 0.04, *params.center)
    model = level * np.asarray(model_image(poly.vertices, grid, optics_transfer(system),
                                           system.cutoff, coherent=True))
    assert np.max(np.abs(img - model)) < 0.01 * level


def test_a_hollow_corner_goes_through_the_default_optics():
    # The optics stage's defocus map once built CubeCorner(l, n) from the render, which refuses
    # n = 1: a hollow corner's default (diffraction) render died with a traceback. It takes the
    # render's own corner. The power window is test_diffraction_conserves_the_returned_power's
    # (the PSF's tails carry < 1 % out of a frame with a 0.3 mm margin).
    hollow = CubeCorner(L_MM, 1.0, hollow=True)
    params = dataclasses.replace(_params(), cube=hollow, n=None, coating="aluminium")
    ideal = run_sample(SampleSpec(render=params, optics=None)).irradiance
    image = run_sample(SampleSpec(render=params)).irradiance
    assert image.shape == ideal.shape and ideal.sum() > 0
    assert 0.99 < image.sum() / ideal.sum() <= 1.0 + 1e-6, image.sum() / ideal.sum()
