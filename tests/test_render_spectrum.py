"""Spectral renders (``--spectrum``) and the polarisation/spectrum command-line options."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from cornersim.polarization.options import parse_spectrum
from cornersim.polarization.spectrum import glass_indices, integrate, quadrature
from cornersim.render import RenderParams, render
from cornersim.render.coatings import fresnel_dielectric
from tests.test_render_radiometry import _interior

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
KW = dict(phi_deg=10.0, theta_deg=20.0, gamma_deg=0.0, glass="N-BK7", width=96, height=96,
          pixel_mm=0.25, round_trips=1)


def test_a_laser_line_is_the_monochromatic_render():
    img, label = render(RenderParams(spectrum="laser:600", **KW))
    mono, mono_label = render(RenderParams(wavelength_nm=600.0, **KW))
    assert np.array_equal(img, mono)  # one node of weight 1: the same bits
    assert label["wavelength_nm"] == 600.0 and label["n"] == mono_label["n"]
    assert label["spectrum"]["nodes_nm"] == [600.0] and label["spectrum"]["weights"] == [1.0]
    assert label["spectrum"]["quadrature_error"] == 0.0


def test_led_level_is_the_spectral_mean_of_the_closed_form():
    # The interior of the primary image is T(theta, n(lambda))^2 at each node (TIR), so the
    # spectral image's interior is the quadrature of that closed form (same nodes, the
    # Sellmeier index of N-BK7): float32 rounding of the renders, 1e-6.
    spec = "led:632.8:30"
    img, label = render(RenderParams(spectrum=spec, **KW))
    spectrum = parse_spectrum(spec)

    def level(_lam: float, n: float) -> float:
        return float((1.0 - fresnel_dielectric(np.cos(np.deg2rad(20.0)), n)) ** 2)

    expected = integrate(level, spectrum, "N-BK7", 2)
    inner = _interior(RenderParams(**KW))
    assert inner.sum() > 200
    assert abs(img[inner].astype(np.float64).mean() - expected) < 1e-6
    lam, w = quadrature(spectrum, 2)
    entry = label["spectrum"]
    np.testing.assert_allclose(entry["nodes_nm"], lam, rtol=0, atol=1e-12)
    np.testing.assert_allclose(entry["weights"], w, rtol=0, atol=1e-15)
    np.testing.assert_allclose(entry["n_at_nodes"], glass_indices("N-BK7", lam), atol=1e-15)
    assert label["wavelength_nm"] == 632.8 and entry["source"] == spec and entry["nodes"] == 2
    # The stated error (max over pixels of |Q3 - Q2|) is at least the interior's, which
    # is the closed form's, and small: the 30 nm line moves the edges by ~2 um here.
    interior_error = abs(integrate(level, spectrum, "N-BK7", 3) - expected)
    assert interior_error <= entry["quadrature_error"] + 1e-6
    assert 0.0 < entry["quadrature_error"] < 1e-3


def test_a_spectrum_node_outside_the_glass_data_is_refused():
    from cornersim.errors import CornersimError

    with pytest.raises(CornersimError, match=r"^--spectrum: node .* outside the range"):
        RenderParams(spectrum="led:320:100", glass="N-BK7").validate()


def _run(tmp_path, *args: str) -> subprocess.CompletedProcess:
    # The geometric image (--optics ideal): the renderer's options and their label, not optics.
    return subprocess.run([sys.executable, "-m", "cornersim", "render", "--phi", "10",
                           "--theta", "20", "--gamma", "0", "--width", "64", "--height", "64",
                           "--pixel-size", "0.4", "--optics", "ideal", *args,
                           "--out", str(tmp_path / "a.exr")],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_cli_polarization_options_reach_the_label(tmp_path):
    r = _run(tmp_path, "--polarization", "linear:0", "--analyzer", "pbs:0", "--waveplate",
             "quarter:45", "--spectrum", "laser:632.8")
    assert r.returncode == 0, r.stderr
    label = json.loads((tmp_path / "a.json").read_text())
    assert label["polarization"] == {
        "source": "linear:0", "analyzer": "pbs:0", "waveplate": "quarter:45",
        "model": "jones", "angles": "image plane, degrees from +x toward +y"}
    assert label["spectrum"]["source"] == "laser:632.8"


@pytest.mark.parametrize("args, match", [
    (("--polarization", "linear:x"), "--polarization: "),
    (("--analyzer", "circular"), "--analyzer: "),
    (("--waveplate", "quarter"), "--waveplate: "),
    (("--spectrum", "led:600"), "--spectrum: "),
    (("--spectrum", "missing.csv"), "--spectrum: cannot read"),
])
def test_cli_bad_options_exit_2_with_one_line(tmp_path, args, match):
    r = _run(tmp_path, *args)
    assert r.returncode == 2
    assert match in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []  # nothing on disk


def test_camera_response_weights_the_nodes(tmp_path):
    # A response rising linearly with wavelength (0 at 560 nm, 1 at 700 nm): the interior is
    # the closed form T(n(lambda))^2 averaged with the weights w_i q_i / sum w_i q_i, which
    # differs from the flat-response mean by far more than the renders' 1e-6 rounding here.
    qe = tmp_path / "qe.csv"
    qe.write_text("wavelength_nm,qe\n560,0\n700,1\n", encoding="utf-8")
    spec = "led:632.8:30"
    img, label = render(RenderParams(spectrum=spec, qe=str(qe), **KW))
    lam, w = quadrature(parse_spectrum(spec), 2)
    q = (lam - 560.0) / 140.0
    n = glass_indices("N-BK7", lam)
    t2 = (1.0 - fresnel_dielectric(np.cos(np.deg2rad(20.0)), n)) ** 2
    expected = float(np.sum(w * q * t2) / np.sum(w * q))
    flat = float(np.sum(w * t2))
    assert abs(expected - flat) > 2e-6  # the test can tell the weighting from none
    inner = _interior(RenderParams(**KW))
    assert abs(img[inner].astype(np.float64).mean() - expected) < 1e-6
    np.testing.assert_allclose(label["spectrum"]["detected_weights"], w * q / np.sum(w * q),
                               rtol=0, atol=1e-15)
    assert label["spectrum"]["qe"] == str(qe)


@pytest.mark.parametrize("rows, match", [
    ("wavelength_nm,qe\n640,0\n700,1\n", "covers 640-700 nm"),  # the LED's nodes lie below
    ("wavelength_nm,qe\n560,1\n550,1\n", "strictly increasing"),
])
def test_a_bad_camera_response_is_refused(tmp_path, rows, match):
    from cornersim.errors import CornersimError

    qe = tmp_path / "qe.csv"
    qe.write_text(rows, encoding="utf-8")
    with pytest.raises(CornersimError, match=match):
        RenderParams(spectrum="led:632.8:30", qe=str(qe), **KW).validate()


def test_a_camera_response_needs_a_spectrum(tmp_path):
    from cornersim.errors import CornersimError

    with pytest.raises(CornersimError, match="give --spectrum too"):
        RenderParams(qe=str(tmp_path / "qe.csv"), **KW).validate()
