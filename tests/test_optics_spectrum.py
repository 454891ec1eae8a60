"""Incoherent optics over a source spectrum: per-wavelength transfer, image and label."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cornersim.errors import CornersimError
from cornersim.pipeline import SampleSpec, optics_grid, optics_stage, render_stage, run_sample
from cornersim.render import RenderParams
from cornersim.render.spectral import check_spectrum, node_params, rules
from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.optics import OpticalSystem, OpticsError, optics_transfer, otf_grid
from solver.sidecar import label_values

NODES = (570.0, 630.0, 690.0)
WEIGHTS = (0.25, 0.5, 0.25)
SPECTRAL = OpticalSystem(na=0.0087, wavelength_nm=630.0, spectrum=(NODES, WEIGHTS))


def test_transfer_is_the_weighted_sum_of_the_monochromatic_otfs():
    fx = np.linspace(0.0, 1.2 * SPECTRAL.cutoff, 301)
    fy = np.full_like(fx, 3.0)
    for z in (0.0, 0.7):
        got = optics_transfer(SPECTRAL, z)(fx, fy)
        want = sum(w * otf_grid(fx, fy, OpticalSystem(na=0.0087, wavelength_nm=lam), z)
                   for lam, w in zip(NODES, WEIGHTS, strict=True))
        # The same sum in the same order: exact.
        np.testing.assert_array_equal(got, want)
    # The band edge is the shortest node's, 2 NA / 570 nm; the centre wavelength stays.
    assert SPECTRAL.cutoff == pytest.approx(2 * 0.0087 / 570e-6, rel=1e-15)
    assert SPECTRAL.wavelength_nm == 630.0
    # Between the 630 nm and 570 nm cutoffs (2 NA / lambda) the centre OTF is 0 while the
    # spectral one is the 570 nm node's alone (w = 1/4): at f = 2 NA / 600 nm,
    # v(570) = 570/600, MTF(v) = (2/pi)(acos v - v sqrt(1 - v^2)).
    f = np.array([2 * 0.0087 / 600e-6])
    centre = optics_transfer(OpticalSystem(na=0.0087, wavelength_nm=630.0))(f, 0 * f)
    v = 570.0 / 600.0
    want = 0.25 * (2 / math.pi) * (math.acos(v) - v * math.sqrt(1 - v * v))
    assert centre[0] == 0.0
    assert optics_transfer(SPECTRAL)(f, 0 * f)[0] == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize("bad, words", [
    (dict(illumination="coherent", spectrum=((600.0,), (1.0,))), "a laser is one line"),
    (dict(spectrum=((600.0, 610.0), (1.0,))), "as many weights"),
    (dict(spectrum=((600.0, -1.0), (0.5, 0.5))), "nodes must be finite"),
    (dict(spectrum=((600.0, 610.0), (1.5, -0.5))), "weights must be finite and >= 0"),
    (dict(spectrum=((600.0, 610.0), (0.5, 0.6))), "sum to 1"),
    (dict(spectrum="led"), "spectrum must be"),
])
def test_bad_spectra_are_one_line_errors(bad, words):
    with pytest.raises(OpticsError) as exc:
        OpticalSystem(**bad)
    assert words in str(exc.value) and "\n" not in str(exc.value)


def test_lists_become_tuples_and_the_system_stays_hashable():
    s = OpticalSystem(spectrum={"nodes_nm": [600, 650], "weights": [0.5, 0.5]})
    assert s.spectrum == ((600.0, 650.0), (0.5, 0.5))
    assert hash(s) == hash(OpticalSystem(spectrum=([600.0, 650.0], [0.5, 0.5])))


def _params(**kw) -> RenderParams:
    R = rotation_matrix(*np.deg2rad((10.0, 20.0, 0.0)))
    c = returned_polygon(R, CubeCorner(1.0)).centroid
    return RenderParams(phi_deg=10.0, theta_deg=20.0, gamma_deg=0.0, l=1.0, glass="N-BK7",
                        pixel_mm=0.05, width=40, height=40, round_trips=1,
                        center=(float(c[0]), float(c[1])), **kw)


@pytest.fixture(scope="module")
def spectral_sample():
    params = _params(spectrum="led:600:80", spectrum_nodes=2)
    system = OpticalSystem(na=0.004, wavelength_nm=600.0)
    return params, system, run_sample(SampleSpec(render=params, optics=system))


def test_spectral_image_is_the_weighted_sum_of_monochromatic_images(spectral_sample):
    params, system, result = spectral_sample
    nodes, weights = rules(check_spectrum(params), 2)[0]
    spectral = dataclasses.replace(system, spectrum=(tuple(nodes), tuple(weights)))
    fine, k = optics_grid(params, spectral)
    want = np.zeros((40, 40))
    for lam, w in zip(nodes, weights, strict=True):
        # Each node independently: its render, its glass index's depth map, its wavelength.
        image, _ = render_stage(node_params(fine, lam))
        mono = OpticalSystem(na=0.004, wavelength_nm=float(lam))
        want += w * optics_stage(image, mono, node_params(params, lam), k).astype(np.float64)
    got = result.irradiance.astype(np.float64)
    # float32 images (single-precision FFTs, round-off ~3e-7 of the peak) summed in float64.
    assert np.max(np.abs(got - want)) < 1e-6 * want.max()
    # Not the centre-wavelength system's image of the summed render (the old path): the edge
    # spread differs by +-7 % in lambda across the nodes.
    centre_fine, k0 = optics_grid(params, system)
    summed, _ = render_stage(centre_fine)
    old = optics_stage(summed, system, params, k0).astype(np.float64)
    assert np.max(np.abs(old - want)) > 1e-4 * want.max()


def test_label_round_trips_to_the_spectral_system(spectral_sample):
    params, system, result = spectral_sample
    label = result.label
    nodes, weights = rules(check_spectrum(params), 2)[0]
    assert label["optics"]["spectrum"] == {"nodes_nm": [float(v) for v in nodes],
                                           "weights": [float(v) for v in weights]}
    assert label["spectrum"]["nodes_nm"] == [float(v) for v in nodes]   # the render's entry
    back = OpticalSystem(**label_values(label)["optics"])
    assert back.spectrum == (tuple(float(v) for v in nodes), tuple(float(v) for v in weights))
    assert back.wavelength_nm == pytest.approx(600.0, rel=1e-12)
    assert back.cutoff == pytest.approx(2 * 0.004 / (min(nodes) * 1e-6), rel=1e-14)


def test_coherent_optics_with_a_spectrum_is_a_one_line_error():
    params = _params(spectrum="led:600:30")
    with pytest.raises(CornersimError) as exc:
        run_sample(SampleSpec(render=params, optics=OpticalSystem(illumination="coherent")))
    assert "one wavelength" in str(exc.value) and "\n" not in str(exc.value)


def test_edge_spread_per_wavelength():
    from solver.optics import EdgeSpread, esf_exact, lsf_exact

    x = np.linspace(-0.3, 0.3, 121)
    for z in (0.0, 2.0):
        monos = [(w, OpticalSystem(na=0.0087, wavelength_nm=lam))
                 for lam, w in zip(NODES, WEIGHTS, strict=True)]
        want = sum(w * esf_exact(x, m, z) for w, m in monos)
        # The same sums in the same order: exact.
        np.testing.assert_array_equal(esf_exact(x, SPECTRAL, z), want)
        np.testing.assert_array_equal(lsf_exact(x, SPECTRAL, z),
                                      sum(w * lsf_exact(x, m, z) for w, m in monos))
        table = EdgeSpread(SPECTRAL, z)
        # Hermite interpolation at lambda_min / (64 NA): ~4e-8 (solver.optics.edge docs).
        assert np.max(np.abs(table.value(x) - want)) < 2e-7
    # The 1/x tail is linear in lambda: the spectrum's mean wavelength, 630 nm here.
    assert table.tail_constant == pytest.approx(630e-6 / (math.pi**3 * 0.0087), rel=1e-14)
    # And the edge differs from the centre wavelength's by more than the table's error.
    centre = esf_exact(x, OpticalSystem(na=0.0087, wavelength_nm=630.0))
    assert np.max(np.abs(esf_exact(x, SPECTRAL) - centre)) > 1e-4
