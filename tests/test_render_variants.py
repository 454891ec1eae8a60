"""Variants, glass data, coatings and the scene description."""

from __future__ import annotations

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


def test_path_integrator_in_scalar_variant_matches_llvm():
    base = dict(theta_deg=10.0, width=24, height=24, pixel_mm=1.0, integrator="path", spp=16)
    a, la = render(RenderParams(**base, variant="scalar_rgb"))
    b, lb = render(RenderParams(**base))
    assert la["variant"] == "scalar_rgb" and lb["variant"].startswith("llvm")
    inner = (a > 0) & (b > 0)
    assert abs(a[inner].mean() - b[inner].mean()) < 0.03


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
