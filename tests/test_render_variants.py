"""Variants, glass data, coatings and the scene description.

The Monte-Carlo path renders are compared, between variants and against the deterministic
specular render, by their image mean over several seeds, with a tolerance of K_SIGMA
standard errors estimated from the seeds' spread.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from cornersim.errors import CornersimError
from cornersim.render import RenderParams, render
from cornersim.render.coatings import fresnel_conductor, fresnel_dielectric, metal_index
from cornersim.render.glass import refractive_index


def test_glass_indices():
    assert abs(refractive_index("N-BK7", 632.8) - 1.51509) < 2e-5
    assert abs(refractive_index("fused-silica", 632.8) - 1.45702) < 2e-5
    assert abs(refractive_index("N-BK7", 587.6) - 1.5168) < 1e-4  # catalogue n_d
    with pytest.raises(CornersimError):
        refractive_index("N-BK7", 5000.0)


def test_fresnel_limits():
    assert abs(fresnel_dielectric(np.array(1.0), 1.5) - 0.04) < 1e-12
    assert fresnel_dielectric(np.array(0.1), 1 / 1.5) == 1.0  # TIR
    # A conductor with k = 0 is a dielectric.
    c = np.linspace(0.05, 1.0, 20)
    np.testing.assert_allclose(fresnel_conductor(c, 1.7, 0.0), fresnel_dielectric(c, 1.7))
    m = metal_index("silver", 632.8)
    assert abs(fresnel_conductor(np.array(1.0), m.real, m.imag)
               - abs((m - 1) / (m + 1)) ** 2) < 1e-12


def test_specular_integrator_refuses_scalar_variant():
    with pytest.raises(CornersimError, match="llvm"):
        render(RenderParams(width=8, height=8, pixel_mm=4.0, variant="scalar_rgb"))


#: The Monte-Carlo comparisons: the stock path integrator at a pose whose glint (tilted by
#: 2 theta = 20 deg) and double pass are outside the acceptance, so that its expectation is the
#: specular integrator's image (docs/renderer.md, "Gather vs splat").
PATH = dict(theta_deg=10.0, width=24, height=24, pixel_mm=1.0, integrator="path", spp=16)
#: Independent renders (seeds) per variant. The compared quantity is the image mean (the
#: returned power over the window, per pixel); each seed gives an unbiased, independent
#: estimate of it, and their spread gives its standard error.
SEEDS = 16
#: Allowed difference, in estimated standard errors. With 16 seeds the error estimate has
#: 15 degrees of freedom (30 for two variants): a Student t beyond 4 has probability ~1e-3
#: (4e-4), so a failure means a bias, not noise. The seeds are fixed: the test is repeatable.
K_SIGMA = 4.0


@cache
def _path_means(variant: str | None, first_seed: int) -> tuple[np.ndarray, str]:
    """Image means of SEEDS path renders (seeds first_seed, first_seed + 1, ...), and the
    variant that ran them."""
    means, used = [], None
    for seed in range(first_seed, first_seed + SEEDS):
        img, label = render(RenderParams(**PATH, variant=variant, seed=seed))
        means.append(float(img.astype(np.float64).mean()))
        used = label["variant"]
    return np.array(means), used


def _mean_and_se(means: np.ndarray) -> tuple[float, float]:
    return float(means.mean()), float(means.std(ddof=1) / np.sqrt(means.size))


def test_path_integrator_in_scalar_variant_matches_llvm():
    a, va = _path_means("scalar_rgb", 0)
    b, vb = _path_means(None, SEEDS)  # other seeds: independent of the scalar renders
    assert va == "scalar_rgb" and vb.startswith("llvm")
    (ma, sa), (mb, sb) = _mean_and_se(a), _mean_and_se(b)
    se = float(np.hypot(sa, sb))
    # The comparison must resolve a 2 % bias of the mean to mean anything at all.
    assert 0.0 < K_SIGMA * se < 0.02 * ma
    assert abs(ma - mb) <= K_SIGMA * se, (ma, mb, se)


def test_path_render_matches_the_specular_one():
    # The specular render is deterministic and exact to ~1e-4 of the level at the edges
    # (test_render_fidelity), far below the path renders' standard error: only the latter
    # counts.
    spec, label = render(RenderParams(**{**PATH, "integrator": "specular", "spp": None}))
    assert label["integrator"] == "specular"
    means, _ = _path_means(None, SEEDS)
    m, se = _mean_and_se(means)
    target = float(spec.astype(np.float64).mean())
    assert 0.0 < K_SIGMA * se < 0.02 * target
    assert abs(m - target) <= K_SIGMA * se, (m, target, se)


def _has_cuda() -> bool:
    from cornersim.render.llvm import configure_llvm

    configure_llvm()
    import mitsuba as mi

    if "cuda_ad_mono" not in mi.variants():
        return False
    try:
        import drjit as dr

        return bool(dr.has_backend(dr.JitBackend.CUDA))
    except Exception:  # noqa: BLE001
        return False


@pytest.mark.skipif(not _has_cuda(), reason="no CUDA device")
def test_cuda_variant_matches_llvm():
    base = dict(phi_deg=10.0, theta_deg=20.0, width=64, height=64, pixel_mm=0.4)
    a, _ = render(RenderParams(**base, variant="cuda_ad_mono"))
    b, _ = render(RenderParams(**base))
    assert np.abs(a - b).max() < 1e-4


def test_xml_scene_matches_dict_scene():
    import os

    from cornersim.render import integrator_dict, scene_spec, select_variant
    from cornersim.render.scene import sensor_to_world

    p = RenderParams(phi_deg=10.0, theta_deg=20.0, width=48, height=48, pixel_mm=0.6,
                     round_trips=1)
    select_variant(None)
    import mitsuba as mi

    a, _ = render(p)
    spec = scene_spec(p)
    R = spec.R * spec.l
    to_world = np.eye(4)
    to_world[:3, :3] = R
    xml = os.path.join(os.path.dirname(os.path.dirname(__file__)), "scenes", "cube_corner.xml")
    scene = mi.load_file(  # optimize=False: keep the two faces' meshes apart (no merging)
        xml, optimize=False, to_world=" ".join(f"{v:.17g}" for v in to_world.ravel()),
        sensor_to_world=" ".join(f"{v:.17g}" for v in sensor_to_world(spec, 40.0).ravel()),
        width=str(p.width), height=str(p.height), n=str(p.n or 1.51))
    b = np.array(mi.render(scene, integrator=mi.load_dict(integrator_dict(p)), spp=1))
    # The XML meshes are scaled by to_world in float32, the dict's are exact: vertices differ
    # by ~1e-6 mm, which moves a few edge cells' refinement; interiors agree exactly.
    np.testing.assert_allclose(b[..., 0], a, atol=2e-3)
    assert abs(b.sum() / a.sum() - 1.0) < 1e-5
