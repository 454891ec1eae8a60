"""Dataset configs: every key known, typed and range-checked; poses reproducible per sample."""

import numpy as np
import pytest

from cornersim.dataset.config import load_config, validate_config
from cornersim.dataset.poses import noise_seed, pose_count, sample_pose
from cornersim.errors import CornersimError
from solver.cube_corner import CubeCorner


def test_defaults_are_filled_in():
    cfg = validate_config({})
    assert cfg["cube"]["l_mm"] == 12.1 and cfg["cube"]["n"] == 1.51
    assert cfg["render"]["width_px"] == 1024 and cfg["render"]["pixel_mm"] == 0.02
    assert cfg["poses"]["distribution"] == "uniform"
    # The physical default (issue 10, item 6), always named in the record.
    assert cfg["optics"] == {"model": "diffraction"}


@pytest.mark.parametrize(
    "raw, key",
    [
        ({"colour": 1}, "colour"),
        ({"cube": {"lenght_mm": 3}}, "cube.lenght_mm"),
        ({"wrong": {}}, "[wrong]"),
        ({"cube": {"n": 0.9}}, "cube.n"),
        ({"cube": {"l_mm": -1}}, "cube.l_mm"),
        ({"render": {"width_px": 0}}, "render.width_px"),
        ({"render": {"pixel_mm": "0.02"}}, "render.pixel_mm"),
        ({"render": {"integrator": "bdpt"}}, "render.integrator"),
        ({"poses": {"theta_max_deg": 90}}, "poses.theta_max_deg"),
        ({"poses": {"distribution": "grid", "phi_deg": [0], "theta_deg": [10]}},
         "poses.gamma_deg"),
        ({"poses": {"distribution": "list", "list_deg": [[0, 95, 0]]}}, "poses.list_deg"),
        ({"seed": -3}, "seed"),
        ({"seed": True}, "seed"),
    ],
)
def test_bad_config_names_the_key(raw, key):
    with pytest.raises(CornersimError, match=key.replace("[", r"\[").replace("]", r"\]")):
        validate_config(raw)


def test_load_config_errors(tmp_path):
    with pytest.raises(CornersimError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("seed = = 3\n")
    with pytest.raises(CornersimError, match="not valid TOML"):
        load_config(bad)


def test_shipped_configs_validate():
    import pathlib

    configs = sorted((pathlib.Path(__file__).parents[1] / "datasets").glob("*.toml"))
    assert configs, "datasets/ ships at least one config"
    for path in configs:
        load_config(path)


def test_uniform_poses_depend_only_on_seed_and_index():
    poses = validate_config({"poses": {"theta_max_deg": 30.0}})["poses"]
    a = [sample_pose(poses, 7, i) for i in range(50)]
    b = [sample_pose(poses, 7, i) for i in reversed(range(50))][::-1]
    assert a == b  # order of drawing does not matter
    assert sample_pose(poses, 8, 0) != a[0]
    assert all(0 <= p < 360 and 0 <= t <= 30 and -60 <= g < 60 for p, t, g in a)
    assert noise_seed(7, 3) == noise_seed(7, 3) != noise_seed(7, 4)


def test_uniform_normals_are_uniform_on_the_cap():
    # cos(theta) uniform on [cos 40 deg, 1]: its mean is (1 + cos 40 deg) / 2; with 4000 draws the
    # standard error is (1 - cos 40)/sqrt(12 * 4000) = 1.1e-3, so 5e-3 is a 4.6-sigma bound.
    poses = validate_config({"poses": {"theta_max_deg": 40.0}})["poses"]
    theta = np.array([sample_pose(poses, 1, i)[1] for i in range(4000)])
    mean_cos = np.mean(np.cos(np.deg2rad(theta)))
    assert mean_cos == pytest.approx((1 + np.cos(np.deg2rad(40))) / 2, abs=5e-3)


def test_grid_and_list():
    grid = validate_config({"poses": {"distribution": "grid", "phi_deg": [0, 90],
                                      "theta_deg": [10, 20, 30], "gamma_deg": [0]}})["poses"]
    assert pose_count(grid) == 6
    assert sample_pose(grid, 0, 5) == (90.0, 30.0, 0.0)
    listed = validate_config({"poses": {"distribution": "list",
                                        "list_deg": [[1, 2, 3], [4, 5, 6]]}})["poses"]
    assert pose_count(listed) == 2 and sample_pose(listed, 0, 1) == (4.0, 5.0, 6.0)


def test_shipped_default_config_is_the_embedded_demo_config():
    import pathlib

    from cornersim.cli.demo import demo_config

    path = pathlib.Path(__file__).parents[1] / "datasets" / "default.toml"
    assert load_config(path) == demo_config()


@pytest.mark.parametrize("name", ["default.toml", "grid_small.toml", "fused_silica_list.toml"])
def test_shipped_configs_keep_the_polygon_in_the_frame(name):
    # The solver rejects a polygon cut by the border, so every pose a shipped config can draw
    # must keep its returned polygon inside the image (checked with the exact forward model
    # over 2000 draws, or the whole grid or list), with the 4-pixel margin the solver needs.
    import pathlib

    from cornersim.dataset.task import render_params
    from solver.forward import returned_polygon
    from solver.pixel_grid import PixelGrid

    cfg = load_config(pathlib.Path(__file__).parents[1] / "datasets" / name)
    count = pose_count(cfg["poses"]) or 2000
    for i in range(count):
        params = render_params(cfg, sample_pose(cfg["poses"], cfg["seed"], i))
        poly = returned_polygon(params.rotation(), CubeCorner(params.l, params.index()))
        grid = PixelGrid(params.width, params.height, params.pixel_mm, *params.center)
        uv = grid.world_to_pixel(poly.vertices)
        assert uv.min() >= 4 and uv[:, 0].max() <= params.width - 4, (i, uv.min(), uv.max())
        assert uv[:, 1].max() <= params.height - 4, (i, uv.max())
