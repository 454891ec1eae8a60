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


@pytest.fixture
def emva1288(monkeypatch):
    """The `emva1288` reference package (test extra), with the two numpy names it still uses.

    emva1288 1.0.2 calls ``np.asfarray`` (its least-squares fits) and ``np.int`` (rounding of
    reported values), both removed in numpy 2. The fixture puts them back for the test only;
    monkeypatch removes them again afterwards.
    """
    import emva1288 as package  # in the test extra: a missing package fails, never skips
    if not hasattr(np, "asfarray"):
        monkeypatch.setattr(np, "asfarray", lambda a, dtype=float: np.asarray(a, dtype=dtype),
                            raising=False)
    if not hasattr(np, "int"):
        monkeypatch.setattr(np, "int", int, raising=False)
    return package


def _int_sums(routines, frames, temporal):
    """emva1288's summed form of frames: sum and pseudo-variance images (spatial data), summed
    over the pixels for temporal data (as its loader does)."""
    d = routines.get_int_imgs([np.asarray(f) for f in frames])
    if temporal:
        d = {"sum": np.sum(d["sum"]), "pvar": np.sum(d["pvar"]), "dmean": d["dmean"]}
    return d


def test_estimates_agree_with_the_emva1288_package(emva1288):
    """K, eta, sigma_d, saturation, DSNU and PRNU: ours and emva1288's on the same frames.

    Both evaluate the EMVA 1288 equations on identical frames, so the results agree up to
    arithmetic: the temporal statistics to float64 summation order (rtol 1e-12 for means,
    1e-9 for variances, differences of ~1e4-size sums); the line fits through the origin
    (emva1288: MINPACK ``leastsq``; ours: the closed form) because the problem is linear, so
    the Levenberg-Marquardt step lands on the minimum at once (observed 7e-12; rtol 1e-9);
    DSNU and PRNU are the same formulas on the same sums (rtol 1e-12). Our own estimates are
    then checked against the configured camera.
    """
    from emva1288.process import Data1288, Results1288, routines

    shape = (96, 96)
    q, eta = CAM.saturation_capacity_e, CAM.quantum_efficiency
    levels = np.concatenate([np.linspace(0.05, 0.65, 8), np.arange(0.92, 1.10, 0.03)]) * q / eta
    bright = [_frames(CAM, m, 700 + i, shape=shape) for i, m in enumerate(levels)]
    dark = _frames(CAM, 0.0, 699, shape=shape)
    stack_dark = _frames(CAM, 0.0, 800, n=16, shape=shape)
    stack_half = _frames(CAM, 0.5 * q / eta, 801, n=16, shape=shape)
    t = CAM.exposure_time_s
    temporal = {0.0: _int_sums(routines, dark, True)}
    temporal.update({float(m): _int_sums(routines, b, True) for m, b in zip(levels, bright,
                                                                              strict=True)})
    spatial = {0.0: _int_sums(routines, stack_dark, False),
               float(0.5 * q / eta): _int_sums(routines, stack_half, False)}
    data = Data1288({"width": shape[1], "height": shape[0], "temporal": {t: temporal},
                     "spatial": {t: spatial}}).data
    ref = Results1288(data)

    ours = photon_transfer(levels, [tuple(b) for b in bright], [tuple(dark)])
    np.testing.assert_allclose(ours.mu_y, data["temporal"]["u_y"], rtol=1e-12)
    np.testing.assert_allclose(ours.var_y, data["temporal"]["s2_y"], rtol=1e-9)
    np.testing.assert_allclose(ours.var_y_dark[0], data["temporal"]["s2_ydark"][0], rtol=1e-9)
    assert ours.saturation_index == ref.index_u_ysat
    assert np.flatnonzero(ours.fit).max() == ref.index_sensitivity_max
    assert ours.system_gain_dn_per_e == pytest.approx(ref.K, rel=1e-9)
    assert ours.responsivity_dn_per_photon == pytest.approx(ref.R, rel=1e-9)
    assert 100 * ours.quantum_efficiency == pytest.approx(ref.QE, rel=1e-9)
    assert ours.dark_noise_e == pytest.approx(ref.sigma_d, rel=1e-9)
    assert ours.saturation_capacity_e == pytest.approx(ref.u_e_sat, rel=1e-9)

    nu = nonuniformity(np.stack(stack_dark), np.stack(stack_half), ref.K)
    assert nu.dsnu_e == pytest.approx(ref.DSNU1288, rel=1e-12)
    assert nu.prnu_percent == pytest.approx(ref.PRNU1288, rel=1e-12)
    # and they are the camera's values (9216-pixel frames: errors a few times the 256 x 256
    # tests', still well inside these tolerances)
    assert ours.system_gain_dn_per_e == pytest.approx(CAM.system_gain_dn_per_e, rel=0.03)
    assert ours.quantum_efficiency == pytest.approx(CAM.quantum_efficiency, rel=0.03)
    assert nu.dsnu_e == pytest.approx(CAM.dsnu_e, rel=0.1)
    assert nu.prnu_percent == pytest.approx(CAM.prnu_percent, rel=0.1)
