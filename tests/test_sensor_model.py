"""The EMVA 1288 sensor kernel: presets, validation, statistics, clipping and determinism."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from cornersim.errors import CornersimError
from cornersim.sensor import apply_sensor, fixed_pattern, load_preset, sense
from cornersim.sensor.model import make_rng
from cornersim.sensor.params import LIGHT_SPEED_M_S, PLANCK_J_S, SensorParams
from cornersim.sensor.presets import known_presets, load_sensor_file, resolve_sensor


def quiet(**changes) -> SensorParams:
    """A 16-bit sensor whose output is the electron count: K = 1, no offset, no read noise."""
    base = dict(name="quiet", photons_per_pixel=1.0, quantum_efficiency=1.0, dark_noise_e=0.0,
                dark_current_e_per_s=0.0, saturation_capacity_e=1e9, system_gain_dn_per_e=1.0,
                black_offset_dn=0.0, bits=16)
    base.update(changes)
    return SensorParams(**base)


# -- chi-square machinery (no scipy in the project) ------------------------------------------
def _gammaincc(a: float, x: float) -> float:
    """Regularised upper incomplete gamma Q(a, x) (series / Lentz continued fraction)."""
    if x < a + 1:
        term = total = 1.0 / a
        n = a
        while abs(term) > 1e-15 * abs(total):
            n += 1
            term *= x / n
            total += term
        return 1.0 - total * math.exp(-x + a * math.log(x) - math.lgamma(a))
    b, c, d = x + 1 - a, 1e300, 1 / (x + 1 - a)
    h = d
    for i in range(1, 10_000):
        an = -i * (i - a)
        b += 2
        d = 1 / (an * d + b)
        c = b + an / c
        h *= d * c
        if abs(d * c - 1) < 1e-15:
            break
    return math.exp(-x + a * math.log(x) - math.lgamma(a)) * h


def _poisson_pmf(k: np.ndarray, lam: float) -> np.ndarray:
    lg = np.array([math.lgamma(v + 1.0) for v in k])
    return np.exp(k * math.log(lam) - lam - lg)


def chi_square_poisson(counts: np.ndarray, lam: float, min_expected: float = 20.0):
    """Pearson chi-square of integer samples against Poisson(lam): (statistic, dof, p-value).

    Bins are single integers, merged from both tails until each expects >= ``min_expected``
    samples (the chi-square approximation then holds well); the outer bins take the tails.
    """
    n = counts.size
    kmax = int(max(counts.max(), lam + 12 * math.sqrt(lam) + 12))
    k = np.arange(kmax + 1)
    expected = _poisson_pmf(k, lam) * n
    expected[-1] += n - expected.sum()  # the upper tail beyond kmax
    observed = np.bincount(counts.ravel(), minlength=kmax + 1).astype(float)
    edges, acc = [], 0.0  # merge from the left
    for i, e in enumerate(expected):
        acc += e
        if acc >= min_expected:
            edges.append(i + 1)
            acc = 0.0
    edges[-1] = kmax + 1  # the last, short bin joins the one before
    exp_b = np.add.reduceat(expected, [0] + edges[:-1])
    obs_b = np.add.reduceat(observed, [0] + edges[:-1])
    stat = float(np.sum((obs_b - exp_b) ** 2 / exp_b))
    dof = len(exp_b) - 1
    return stat, dof, _gammaincc(dof / 2.0, stat / 2.0)


# -- presets and validation -------------------------------------------------------------------
def test_shipped_presets_match_the_issue():
    assert known_presets() == ["default", "ideal", "lowcost8"]
    d = load_preset("default")
    # ~1e4 e- in the bright area at irradiance 1.0, below the 10 500 e- full well
    assert d.electrons_at_unit_irradiance == pytest.approx(1e4, rel=0.01)
    assert d.bits == 12 and d.saturation_capacity_e == 10_500 and d.dark_noise_e == 2.5
    full_well_dn = d.system_gain_dn_per_e * d.saturation_capacity_e + d.black_offset_dn
    assert 0.97 * 4095 <= full_well_dn <= 4095
    low = load_preset("lowcost8")
    assert low.bits == 8 and low.output_dtype == np.uint8
    assert low.system_gain_dn_per_e * low.saturation_capacity_e + low.black_offset_dn <= 255
    assert load_preset("ideal").output_dtype == np.float32


def test_ideal_preset_outputs_the_irradiance():
    irr = np.random.default_rng(5).random((64, 80)).astype(np.float32) * 1.3
    img, meta = apply_sensor(irr, "ideal", seed=0)
    assert img.dtype == np.float32
    np.testing.assert_allclose(img, irr, rtol=1e-6, atol=0)  # float32 round-off of K*e
    json.dumps(meta)  # the metadata is JSON-ready


def test_unknown_preset_lists_the_known_ones():
    known = "known presets: default, ideal, lowcost8"
    with pytest.raises(CornersimError, match=f"unknown sensor preset 'nope' \\({known}\\)"):
        load_preset("nope")


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("base = 'default'\nbitz = 12\n", "bitz"),
        ("base = 'default'\nbits = 17\n", "bits"),
        ("base = 'default'\nbits = 0\n", "bits"),
        ("base = 'default'\nbits = 12.0\n", "bits"),
        ("base = 'default'\nquantum_efficiency = 1.2\n", "quantum_efficiency"),
        ("base = 'default'\nsystem_gain_dn_per_e = 0\n", "system_gain_dn_per_e"),
        ("base = 'default'\ndark_noise_e = -1\n", "dark_noise_e"),
        ("base = 'default'\npsf = 'gaussian'\npsf_sigma_px = 0\n", "psf_sigma_px"),
        ("base = 'default'\nfill_factor = 0\n", "fill_factor"),
        ("base = 'default'\nnoise_free = 1\n", "noise_free"),
    ],
)
def test_bad_sensor_file_names_the_key(tmp_path, text, key):
    path = tmp_path / "cam.toml"
    path.write_text(text)
    with pytest.raises(CornersimError, match=f"'{key}'"):
        load_sensor_file(path)


def test_sensor_file_inherits_from_base(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text("base = 'default'\nexposure_time_s = 0.004\nsensor_seed = 7\n")
    p = load_sensor_file(path)
    ref = load_preset("default")
    assert p.name == "mine" and p.exposure_time_s == 0.004 and p.sensor_seed == 7
    assert dataclasses.replace(p, name="default", exposure_time_s=0.002, sensor_seed=1288) == ref


@pytest.mark.parametrize(
    "bad", [np.nan, np.inf, -np.inf, -1e-3],
)
def test_bad_irradiance_is_a_one_line_error(bad):
    irr = np.ones((8, 8), np.float32)
    irr[3, 5] = bad
    with pytest.raises(CornersimError) as err:
        apply_sensor(irr, "default")
    assert "\n" not in str(err.value) and "(u=5, v=3)" in str(err.value)


def test_exposure_scale_and_seed_are_checked():
    irr = np.ones((4, 4), np.float32)
    for scale in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(CornersimError, match="exposure scale"):
            apply_sensor(irr, "default", exposure_scale=scale)
    with pytest.raises(CornersimError, match="seed"):
        apply_sensor(irr, "default", seed=-1)


def test_photons_from_beam_power():
    p = SensorParams(beam_power_w=1e-3, beam_area_mm2=100.0, wavelength_nm=632.8,
                     pixel_pitch_mm=0.02, exposure_time_s=1e-3)
    photon_j = PLANCK_J_S * LIGHT_SPEED_M_S / 632.8e-9
    expected = (1e-3 / 100.0) * 0.02**2 * 1e-3 / photon_j  # W/mm^2 * mm^2 * s / J
    assert p.photons_at_unit_irradiance == pytest.approx(expected, rel=1e-12)
    assert 1.27e7 < expected < 1.28e7  # hand value: 4e-12 J / 3.139e-19 J
    with pytest.raises(CornersimError, match="'beam_area_mm2'"):
        SensorParams(beam_power_w=1e-3)
    with pytest.raises(CornersimError, match="'photons_per_pixel' excludes"):
        SensorParams(photons_per_pixel=1.0, beam_power_w=1e-3, beam_area_mm2=1.0)


def test_exposure_scale_scales_photons_and_dark_current():
    p = load_preset("default").with_exposure_scale(2.5)
    assert p.exposure_time_s == pytest.approx(0.005)
    assert p.electrons_at_unit_irradiance == pytest.approx(2.5 * 1e4, rel=0.01)


# -- statistics --------------------------------------------------------------------------------
@pytest.mark.parametrize(("photons", "eta"), [(4.0, 0.6), (1500.0, 0.6)])
def test_shot_noise_with_qe_thinning_is_poisson(photons, eta):
    """Electrons = Binomial(Poisson(mu_p), eta) = Poisson(eta mu_p) exactly (thinning).

    With K = 1 and no other noise the output is the electron count, so a chi-square test
    against Poisson(eta mu_p) checks shot noise and binomial QE thinning together (Poisson
    times eta would give non-integers rounded onto a lattice: a huge chi-square). The seed is
    fixed, so the run is deterministic; alpha = 1e-3 means that if numpy ever changes its
    streams, the new fixed draw fails only with probability 0.001 for a correct model.
    """
    p = quiet(photons_per_pixel=photons, quantum_efficiency=eta)
    counts = sense(np.ones((200, 250)), p, make_rng(20240)).astype(np.int64)
    stat, dof, pval = chi_square_poisson(counts, eta * photons)
    assert pval > 1e-3, (stat, dof)
    # power: the same data reject a Poisson law whose mean is off by 10 standard errors of
    # the sample mean (a non-centrality of ~100 in the chi-square)
    lam_off = eta * photons + 10 * math.sqrt(eta * photons / counts.size)
    assert chi_square_poisson(counts, lam_off)[2] < 1e-3


def test_dark_current_electrons_are_poisson():
    # 0.3 e- mean: the event-by-event sampler; 40 e-: numpy's Poisson sampler
    for t, seed in ((0.003, 1), (0.4, 2)):
        p = quiet(photons_per_pixel=0.0, dark_current_e_per_s=100.0, exposure_time_s=t)
        counts = sense(np.zeros((200, 250)), p, make_rng(seed)).astype(np.int64)
        assert chi_square_poisson(counts, 100.0 * t)[2] > 1e-3


def test_quantisation_adds_one_twelfth_dn2():
    """Rounding a Gaussian of sigma = 1 DN adds 1/12 DN^2 (Sheppard; error ~exp(-2 pi^2))."""
    p = quiet(photons_per_pixel=0.0, dark_noise_e=1.0, black_offset_dn=100.0)
    y = sense(np.zeros((1024, 1024)), p, make_rng(11)).astype(np.float64)
    var = y.var()
    se = var * math.sqrt(2.0 / y.size)  # standard error of a variance, ~1.5e-3 DN^2
    assert abs(var - (1.0 + 1.0 / 12.0)) < 4 * se, var
    assert abs(y.mean() - 100.0) < 4 * math.sqrt(var / y.size)


def test_rounding_has_no_dither():
    for offset, expected in ((10.4, 10), (10.6, 11)):
        p = quiet(photons_per_pixel=0.0, black_offset_dn=offset)
        y = sense(np.zeros((32, 32)), p, make_rng(0))
        assert (y == expected).all()


def test_full_well_and_adc_clip():
    # full well: 1000 e- at K = 0.5 -> 500 DN + 20 DN offset, exactly (no read noise)
    p = quiet(photons_per_pixel=1e5, saturation_capacity_e=1000.5, system_gain_dn_per_e=0.5,
              black_offset_dn=20.0, quantum_efficiency=0.5)
    assert (sense(np.ones((16, 16)), p, make_rng(1)) == 520).all()
    # ADC: 12 bits clip at 4095 DN before the well fills
    p = quiet(photons_per_pixel=1e5, bits=12, system_gain_dn_per_e=1.0)
    y = sense(np.ones((16, 16)), p, make_rng(1))
    assert y.dtype == np.uint16 and (y == 4095).all()
    # below zero: a negative read-noise excursion with no offset clips at 0 DN
    p = quiet(photons_per_pixel=0.0, dark_noise_e=3.0, bits=8)
    y = sense(np.zeros((64, 64)), p, make_rng(1))
    assert y.dtype == np.uint8 and y.min() == 0 and (y == 0).mean() > 0.45


def test_fill_factor_scales_collected_photons():
    # mean of 65 536 Poisson(mu) counts: relative standard error 1/sqrt(mu N) ~ 1e-4
    means = []
    for ff in (1.0, 0.4):
        p = quiet(photons_per_pixel=1000.0, fill_factor=ff)
        means.append(sense(np.ones((256, 256)), p, make_rng(3)).mean())
    assert means[1] / means[0] == pytest.approx(0.4, rel=1e-3)


# -- determinism and the fixed pattern ---------------------------------------------------------
def test_same_seed_is_bit_identical_and_other_seeds_are_independent():
    irr = np.ones((256, 256), np.float32)
    p = dataclasses.replace(load_preset("default"), dsnu_e=0.0, prnu_percent=0.0)
    a1, a2, b = (apply_sensor(irr, p, seed=s)[0] for s in (4, 4, 5))
    assert a1.dtype == np.uint16 and np.array_equal(a1, a2)
    # flat field, no fixed pattern: the sample correlation of independent frames is
    # N(0, 1/N), N = 65 536 -> standard error 0.0039
    r = np.corrcoef(a1.ravel().astype(float), b.ravel().astype(float))[0, 1]
    assert abs(r) < 5 / 256


def test_fixed_pattern_is_the_sensor_s_not_the_frame_s():
    p = dataclasses.replace(load_preset("default"), dsnu_e=10.0, prnu_percent=2.0)
    shape = (128, 128)
    fp1, fp2 = fixed_pattern(p, shape), fixed_pattern(p, shape)
    assert np.array_equal(fp1.dark_e, fp2.dark_e) and np.array_equal(fp1.gain, fp2.gain)
    # the realised maps have exactly the configured spread (standardised white fields)
    assert fp1.dark_e.std(dtype=np.float64) == pytest.approx(10.0, rel=1e-5)
    assert fp1.gain.std(dtype=np.float64) == pytest.approx(0.02, rel=1e-5)
    other = fixed_pattern(dataclasses.replace(p, sensor_seed=p.sensor_seed + 1), shape)
    assert abs(np.corrcoef(fp1.dark_e.ravel(), other.dark_e.ravel())[0, 1]) < 5 / 128

    # in the frames: dark frames of different temporal seeds share the DSNU map. Means of
    # 4 frames: DSNU 10 e- against temporal sqrt(2.5^2 + 0.1) / 2 ~ 1.26 e- -> r ~ 0.98
    dark = np.zeros(shape, np.float32)

    def mean_frame(params, seeds):
        return np.mean([apply_sensor(dark, params, seed=s)[0] for s in seeds], axis=0).ravel()

    r_same = np.corrcoef(mean_frame(p, range(4)), mean_frame(p, range(4, 8)))[0, 1]
    p2 = dataclasses.replace(p, sensor_seed=99)
    r_other = np.corrcoef(mean_frame(p, range(4)), mean_frame(p2, range(4, 8)))[0, 1]
    assert r_same > 0.95
    assert abs(r_other) < 5 / 128  # independent maps: r ~ N(0, 1/16384)


def test_under_sampled_gaussian_psf_is_refused(tmp_path):
    # A 0.5 px Gaussian applied as sampled taps to pixel-averaged irradiance misses the exact
    # blurred edge by up to 8.9 % of the step and biased solved orientations by 10-16 arcsec.
    path = tmp_path / "narrow.toml"
    path.write_text("base = 'default'\npsf = 'gaussian'\npsf_sigma_px = 0.5\n")
    with pytest.raises(CornersimError, match="psf_sigma_px.*under-sampled"):
        resolve_sensor(path)
