"""EMVA 1288 measurements of the simulated `default` camera recover its configured parameters.

Frames are 256 x 256 (N = 65 536 pixels). The relative standard error of a temporal variance
from one frame pair is sqrt(2 / N) = 0.55 %; K is a slope through 12 such points, so its
standard error is ~0.2 %, eta's (= R / K, R from means with ~1e-4 relative error) the same,
and sigma_d's half of one variance's (0.3 %): all ten or more times below the 2 % / 5 %
tolerances. The seeds are fixed, so the test is deterministic.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cornersim.sensor import fixed_pattern, load_preset, sense
from cornersim.sensor.emva import (
    dark_current,
    nonuniformity,
    photon_transfer,
    temporal_mean_var,
)

SHAPE = (256, 256)
CAM = load_preset("default")


def _frames(params, mu_p, seed, n=2, shape=SHAPE):
    """``n`` flat-field frames of ``params`` at ``mu_p`` photons per pixel."""
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))
    irr = np.full(shape, mu_p / params.photons_at_unit_irradiance)
    pattern = fixed_pattern(params, shape)
    return [sense(irr, params, rng, pattern) for _ in range(n)]


@pytest.fixture(scope="module")
def transfer():
    q, eta = CAM.saturation_capacity_e, CAM.quantum_efficiency
    # 12 levels from 3 % to 65 % of saturation (inside the 70 % fit range), then a 0.5 % step sweep
    # through saturation on smaller frames to find the variance maximum
    fit_levels = np.linspace(0.03, 0.65, 12) * q / eta
    sat_levels = np.arange(0.90, 1.10, 0.005) * q / eta
    bright = [tuple(_frames(CAM, m, 100 + i)) for i, m in enumerate(fit_levels)]
    bright += [tuple(_frames(CAM, m, 200 + i, shape=(192, 192))) for i, m in enumerate(sat_levels)]
    dark = [tuple(_frames(CAM, 0.0, 99))]
    return photon_transfer(np.concatenate([fit_levels, sat_levels]), bright, dark)


def test_system_gain_and_quantum_efficiency_within_2_percent(transfer):
    assert transfer.fit.sum() == 12
    assert transfer.system_gain_dn_per_e == pytest.approx(CAM.system_gain_dn_per_e, rel=0.02)
    assert transfer.quantum_efficiency == pytest.approx(CAM.quantum_efficiency, rel=0.02)


def test_saturation_within_5_percent(transfer):
    """Full well from the plateau of the mean: the charge clips at exactly 10 500 e-, so the
    estimate is off only by K's error (~0.2 %) and the 0.1 e- of dark current.

    EMVA's saturation capacity sits at the variance maximum, where the clipped tail of the
    shot noise (sigma ~1 % of the full well, plus the 0.5 % PRNU spread) starts to cut the
    variance: about 3 sigma, i.e. 3-4 % below the full well, with ~1 % scatter from the
    0.5 % level steps and the 0.7 % variance error of 192 x 192 frames.
    """
    assert transfer.full_well_e == pytest.approx(CAM.saturation_capacity_e, rel=0.05)
    assert transfer.full_well_e == pytest.approx(CAM.saturation_capacity_e, rel=0.01)
    assert transfer.saturation_capacity_e == pytest.approx(CAM.saturation_capacity_e, rel=0.05)
    assert transfer.saturation_capacity_e < transfer.full_well_e


def test_dark_noise_within_5_percent(transfer):
    # at 2 ms the dark temporal noise also holds the dark current's shot noise (0.1 e-^2)
    expected = np.sqrt(CAM.dark_noise_e**2 + CAM.dark_current_e_per_s * CAM.exposure_time_s)
    assert transfer.dark_noise_e == pytest.approx(expected, rel=0.05)


def test_dark_current_and_read_noise_from_an_exposure_series():
    times = np.linspace(0.002, 1.0, 10)  # 0.1 .. 50 e- of dark current
    pairs = [tuple(_frames(dataclasses.replace(CAM, exposure_time_s=t), 0.0, 300 + i))
             for i, t in enumerate(times)]
    res = dark_current(times, pairs, CAM.system_gain_dn_per_e)
    # mean per frame pair: standard error ~sqrt(6.25 + 50) / 362 ~ 0.02 e-, slope error ~0.03 e-/s
    assert res.from_mean_e_per_s == pytest.approx(CAM.dark_current_e_per_s, rel=0.05)
    # variance slope: 0.55 % per point on up to 56 e-^2 -> ~1 % standard error
    assert res.from_variance_e_per_s == pytest.approx(CAM.dark_current_e_per_s, rel=0.05)
    assert res.dark_noise_e == pytest.approx(CAM.dark_noise_e, rel=0.05)
    assert res.offset_dn == pytest.approx(CAM.black_offset_dn, abs=0.05)


def test_dsnu_and_prnu_within_5_percent():
    """Stacks of L = 16 frames. DSNU: spatial variance 0.144 DN^2 measured on top of the
    temporal 0.98 / 16 DN^2, relative standard error ~0.8 % -> 0.4 % on DSNU; PRNU at 50 %
    saturation: 625 e-^2 over 5000 / 16 e-^2 temporal, ~0.4 % on PRNU."""
    n = 16
    half = 0.5 * CAM.saturation_capacity_e / CAM.quantum_efficiency
    dark = np.stack(_frames(CAM, 0.0, 400, n=n))
    bright = np.stack(_frames(CAM, half, 401, n=n))
    res = nonuniformity(dark, bright, CAM.system_gain_dn_per_e)
    assert res.dsnu_e == pytest.approx(CAM.dsnu_e, rel=0.05)
    assert res.prnu_percent == pytest.approx(CAM.prnu_percent, rel=0.05)
    # and the estimator sees a changed map: double DSNU and PRNU are measured as such
    cam2 = dataclasses.replace(CAM, dsnu_e=2 * CAM.dsnu_e, prnu_percent=2 * CAM.prnu_percent)
    res2 = nonuniformity(np.stack(_frames(cam2, 0.0, 402, n=n)),
                         np.stack(_frames(cam2, half, 403, n=n)), CAM.system_gain_dn_per_e)
    assert res2.dsnu_e == pytest.approx(2 * CAM.dsnu_e, rel=0.05)
    assert res2.prnu_percent == pytest.approx(2 * CAM.prnu_percent, rel=0.05)


def test_fill_factor_lowers_the_measured_quantum_efficiency():
    """EMVA's eta counts photons on the pixel area: a 50 % fill factor halves it."""
    cam = dataclasses.replace(CAM, fill_factor=0.5)
    levels = np.linspace(0.05, 0.6, 6) * CAM.saturation_capacity_e / CAM.quantum_efficiency
    bright = [tuple(_frames(cam, m, 500 + i, shape=(128, 128))) for i, m in enumerate(levels)]
    res = photon_transfer(levels, bright, [tuple(_frames(cam, 0.0, 499, shape=(128, 128)))])
    assert res.quantum_efficiency == pytest.approx(0.5 * CAM.quantum_efficiency, rel=0.02)


def test_temporal_statistics_agree_with_the_emva1288_package():
    """Cross-check the pair statistics against the `emva1288` reference package."""
    pytest.importorskip("emva1288")
    routines = pytest.importorskip("emva1288.process.routines")
    data_mod = pytest.importorskip("emva1288.process.data")
    levels = [0.0, 3000.0, 9000.0]
    frames = {m: _frames(CAM, m, 600 + i, shape=(64, 64)) for i, m in enumerate(levels)}
    temporal = {}
    for m, imgs in frames.items():
        d = routines.get_int_imgs(imgs)
        temporal[m] = {"sum": np.sum(d["sum"]), "pvar": np.sum(d["pvar"]), "dmean": d["dmean"]}
    spatial = {m: routines.get_int_imgs(frames[m]) for m in (0.0, 9000.0)}
    data = data_mod.Data1288({"width": 64, "height": 64,
                              "temporal": {CAM.exposure_time_s: temporal},
                              "spatial": {CAM.exposure_time_s: spatial}}).data["temporal"]
    ours = [temporal_mean_var(*frames[m]) for m in levels]
    np.testing.assert_allclose(data["u_y"], [s[0] for s in ours[1:]], rtol=1e-12)
    np.testing.assert_allclose(data["s2_y"], [s[1] for s in ours[1:]], rtol=1e-9)
    np.testing.assert_allclose(data["s2_ydark"][0], ours[0][1], rtol=1e-9)
