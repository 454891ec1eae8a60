"""Polarised rendering (issue 14) against the independent Jones reference.

The judge is :func:`cornersim.polarization.reference.sector_intensities` (numpy polarisation
ray tracing from the face normals, :mod:`solver.polarization`), which shares no code with the
renderer's Dr.Jit chain (:mod:`cornersim.render.polarized`) beyond the options' matrices. The
reference is the first pass only, so the renders use ``round_trips = 1``; the pixels compared
are those wholly inside one sector (:func:`solver.polarization.sectors.sector_of_pixels`).
"""

from __future__ import annotations

import numpy as np
import pytest

from cornersim.errors import CornersimError
from cornersim.polarization.options import parse_analyzer, parse_polarization, parse_waveplate
from cornersim.polarization.reference import back_face_index, sector_intensities
from cornersim.render import RenderParams, render
from solver.cube_corner import CubeCorner
from solver.pixel_grid import PixelGrid
from solver.polarization.jones import TRIPS
from solver.polarization.sectors import scalar_model_error, sector_of_pixels

SMALL = dict(width=128, height=128, pixel_mm=0.2, round_trips=1)

#: (source, analyzer, wave plate): every source state, both analyzers, with and without plate.
COMBOS = [
    ("unpolarized", None, None),
    ("linear:0", "linear:90", None),        # crossed polarisers
    ("linear:30", "linear:30", None),       # parallel polarisers at an angle
    ("circular", "pbs:0", "quarter:45"),    # an isolator: PBS, plate crossed twice
    ("linear:20", "pbs:20", None),          # PBS alone: the corner's depolarisation
    ("unpolarized", "linear:45", "quarter:10"),
]


def _sectors(p: RenderParams) -> np.ndarray:
    grid = PixelGrid(int(p.width), int(p.height), p.pixel_mm, *p.center)
    return sector_of_pixels(p.rotation(), CubeCorner(p.l, p.index()), grid, p.t)


def _eroded(sec: np.ndarray) -> np.ndarray:
    """Sector index of the pixels whose 3 x 3 neighbourhood lies in one sector, -1 elsewhere.

    A cell's footprint is a pixel-sized square at its exit point, so every cell that
    contributes to such a pixel lies wholly inside the sector: the pixel is exact in any
    render, however differently two renders refine their cells near a sector line.
    """
    out = sec.copy()
    for dv in (-1, 0, 1):
        for du in (-1, 0, 1):
            out = np.where(np.roll(np.roll(sec, dv, 0), du, 1) == sec, out, -1)
    out[[0, -1], :] = -1
    out[:, [0, -1]] = -1
    return out


def _reference(p: RenderParams) -> dict:
    return sector_intensities(
        p.rotation(), p.index(), p.coating, p.wavelength_nm,
        parse_polarization(p.polarization or "unpolarized"),
        parse_analyzer(p.analyzer or "none"),
        None if p.waveplate is None else parse_waveplate(p.waveplate),
        "ar" if p.ar_coating else "fresnel")


@pytest.mark.parametrize("coating", ["tir", "silver"])
@pytest.mark.parametrize("combo", COMBOS, ids=lambda c: "-".join(str(v) for v in c))
def test_sector_levels_match_the_jones_reference(coating, combo):
    # Inside a sector the Jones matrix is constant and the specular integrator tiles the
    # pixels exactly, so each pixel is the sector's level up to float32 rounding along the
    # chain (measured <= 1.1e-6 absolute); the issue asks for 1e-4 of the level. The sector
    # levels differ by up to 50x here, so a sign, axis or retardance error shows at once.
    src, ana, wp = combo
    p = RenderParams(phi_deg=10.0, theta_deg=20.0, gamma_deg=0.0, coating=coating,
                     polarization=src, analyzer=ana, waveplate=wp, **SMALL)
    img, label = render(p)
    assert label["polarization"]["model"] == "jones"
    sec = _sectors(p)
    ref = _reference(p)
    for i, trip in enumerate(TRIPS):
        vals = img[sec == i].astype(np.float64)
        assert vals.size > 100  # each sector is well sampled
        assert np.max(np.abs(vals - ref[trip])) < 1e-4 * max(ref[trip], 1e-2)


@pytest.mark.parametrize("pose, coating, ar", [((130.0, 8.0, 25.0), "silver", True),
                                               ((250.0, 14.0, -40.0), "aluminium", False),
                                               ((95.0, 30.0, 0.0), "tir", False)])
def test_other_poses_coatings_and_the_ar_face(pose, coating, ar):
    p = RenderParams(phi_deg=pose[0], theta_deg=pose[1], gamma_deg=pose[2], coating=coating,
                     ar_coating=ar, polarization="linear:60", analyzer="linear:-15", **SMALL)
    img, _ = render(p)
    sec, ref = _sectors(p), _reference(p)
    for i, trip in enumerate(TRIPS):
        vals = img[sec == i].astype(np.float64)
        assert vals.size > 50
        assert np.max(np.abs(vals - ref[trip])) < 1e-4 * max(ref[trip], 1e-2)


@pytest.mark.parametrize("coating", ["tir", "silver"])
def test_unpolarized_differs_from_the_scalar_image_by_the_mueller_scalar_difference(coating):
    # Unpolarised light without an analyzer is the scalar image times (1 + the reference's
    # scalar_model_error) in each sector (docs/polarization.md): -2.4e-5..+4.5e-5 (TIR) and
    # -7.2e-4..-5.5e-4 (silver) at this pose. Each image carries the float32 rounding of
    # its exit points (1 ulp at 10 mm is 1e-6 mm, 5e-6 of a 0.2 mm pixel per footprint
    # edge; measured up to 9e-6 in either image, 1.2e-5 in their ratio), which averages
    # out over a sector's ~600 pixels (sector means: measured < 1e-6).
    kw = dict(phi_deg=95.0, theta_deg=20.0, gamma_deg=0.0, coating=coating, **SMALL)
    scalar, label_s = render(RenderParams(**kw))
    jones, _ = render(RenderParams(polarization="unpolarized", **kw))
    assert "polarization" not in label_s  # the scalar render's label is as before
    p = RenderParams(**kw)
    sec = _eroded(_sectors(p))
    model = scalar_model_error(p.rotation(), p.index(), back_face_index(coating))
    spread = max(model.values()) - min(model.values())
    assert spread > 1e-5  # the sectors really differ at this pose
    for i, trip in enumerate(TRIPS):
        inside = sec == i
        rel = jones[inside].astype(np.float64) / scalar[inside].astype(np.float64) - 1.0
        assert rel.size > 300
        assert abs(rel.mean() - model[trip]) < 2e-6
        assert np.max(np.abs(rel - model[trip])) < 2.5e-5


@pytest.mark.parametrize("round_trips", [1, 3])
def test_analyzer_halves_add_up_to_the_unanalysed_image(round_trips):
    # A polariser and the crossed one split the light without loss: no reference needed.
    # First pass only, in every pixel (edges, sector lines and the centroid, where all six
    # meet, included) to float32 rounding of three renders (measured 1.5e-7). With the
    # ghosts (three trips, their own sector lines across the primary's), the three renders
    # refine different cells, so pixels where ghost lines cross keep different sampling
    # errors (measured 1.6e-5, 1 % of the ghost's level): there the total power is compared
    # (measured 1.4e-9 relative; float32 pixel sums of ~5000 pixels: 1e-6).
    kw = dict(phi_deg=200.0, theta_deg=12.0, gamma_deg=-20.0, width=96, height=96,
              pixel_mm=0.25, polarization="circular", round_trips=round_trips)
    whole, _ = render(RenderParams(**kw))
    a, _ = render(RenderParams(analyzer="linear:35", **kw))
    b, _ = render(RenderParams(analyzer="linear:125", **kw))
    assert whole.max() > 0.5
    assert np.min(a) >= 0.0 and np.min(b) >= 0.0
    both = a.astype(np.float64) + b
    if round_trips == 1:
        np.testing.assert_allclose(both, whole, rtol=0, atol=1e-6)
    assert abs(both.sum() / whole.astype(np.float64).sum() - 1.0) < 1e-6


def test_tir_retardance_between_crossed_polarisers_at_normal_incidence():
    # At theta = 0 behind an AR face the TIR trips are pure retarders of retardance 104.2 deg
    # for n = 1.51 (docs/polarization.md), with axes that differ between sectors: crossed
    # polarisers see a six-fold pattern of large levels, which the render must reproduce.
    p = RenderParams(theta_deg=0.0, ar_coating=True, polarization="linear:0",
                     analyzer="linear:90", **SMALL)
    img, _ = render(p)
    sec, ref = _sectors(p), _reference(p)
    assert max(ref.values()) > 0.1  # TIR's retardance shows between crossed polarisers
    for i, trip in enumerate(TRIPS):
        vals = img[sec == i].astype(np.float64)
        assert np.max(np.abs(vals - ref[trip])) < 1e-4 * max(ref[trip], 1e-2)


@pytest.mark.parametrize("bad, match", [
    (dict(polarization="linear"), r"^--polarization: "),
    (dict(analyzer="pbs:north"), r"^--analyzer: "),
    (dict(waveplate="half:10"), r"^--waveplate: "),
    (dict(polarization="circular", integrator="path"), r"need the specular integrator"),
])
def test_bad_options_are_one_line_errors(bad, match):
    with pytest.raises(CornersimError, match=match) as info:
        RenderParams(**bad).validate()
    assert "\n" not in str(info.value)


def test_dataset_config_keys_reach_the_render_parameters():
    from cornersim.dataset.config import validate_config
    from cornersim.dataset.task import render_params

    config = validate_config({"polarization": {"source": "linear:10", "analyzer": "pbs:10",
                                               "waveplate": "quarter:55"},
                              "spectrum": {"source": "led:630:20", "nodes": 3}})
    p = render_params(config, (10.0, 20.0, 0.0))
    assert (p.polarization, p.analyzer, p.waveplate) == ("linear:10", "pbs:10", "quarter:55")
    assert (p.spectrum, p.spectrum_nodes) == ("led:630:20", 3)
    plain = validate_config({})
    assert "polarization" not in plain and "spectrum" not in plain  # recorded as before
    p = render_params(plain, (10.0, 20.0, 0.0))
    assert (p.polarization, p.analyzer, p.waveplate, p.spectrum) == (None,) * 4
    with pytest.raises(CornersimError, match=r"^config key polarization.analyzer: "):
        validate_config({"polarization": {"analyzer": "linear"}})


def test_front_glint_through_an_isolator_at_normal_incidence():
    # At theta = 0 the entrance face's glint returns along +z inside the acceptance (the
    # reference leaves it out). Behind circular -> PBS(0) -> quarter(45) the glint is a
    # mirror: the plate's double pass turns the linear 0 into 90, which the PBS sends to the
    # camera, so it adds R/2 exactly (R = ((n - 1)/(n + 1))^2, half of the circular source
    # passes the PBS), the same in every sector; with the AR face it vanishes.
    for ar in (False, True):
        p = RenderParams(theta_deg=0.0, ar_coating=ar, polarization="circular",
                         analyzer="pbs:0", waveplate="quarter:45", **SMALL)
        img, _ = render(p)
        sec, ref = _sectors(p), _reference(p)
        n = p.index()
        glint = 0.0 if ar else 0.5 * ((n - 1.0) / (n + 1.0)) ** 2
        for i, trip in enumerate(TRIPS):
            vals = img[sec == i].astype(np.float64)
            assert vals.size > 100
            assert np.max(np.abs(vals - ref[trip] - glint)) < 1e-4 * ref[trip]
