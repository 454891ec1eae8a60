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
    return subprocess.run([sys.executable, "-m", "cornersim", "render", "--phi", "10",
                           "--theta", "20", "--gamma", "0", "--width", "64", "--height", "64",
                           "--pixel-size", "0.4", *args, "--out", str(tmp_path / "a.exr")],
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
