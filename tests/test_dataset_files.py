"""Dataset files for people and loaders (issue 13, items 4-7), from real small generate runs.

Images are 160 x 160 at 0.2 mm (a 32 mm field, centred on the polygon, holds it at any tilt up
to 40 degrees), so each sample renders in well under a second.
"""

import json
import os
import stat

import numpy as np
import pytest

from cornersim.dataset import layout
from cornersim.dataset.config import validate_config
from cornersim.dataset.generate import generate
from cornersim.errors import CornersimError
from cornersim.png import read_sbit

# The geometric image (ideal optics): these tests are about the files; at 0.2 mm the
# diffraction default would render 22 x 22 sub-pixels per pixel.
TINY = {"name": "tiny", "seed": 5, "samples": 3,
        "render": {"width_px": 160, "height_px": 160, "pixel_mm": 0.2},
        "poses": {"theta_max_deg": 40.0}, "optics": {"model": "ideal"}}

NUISANCE = {"apex_x_mm": {"uniform": [-0.5, 0.5]}, "apex_y_mm": {"normal": [0.0, 0.3]},
            "exposure_scale": {"uniform": [0.5, 1.5]},
            "sensor_preset": {"choice": ["default", "lowcost8"]}}


def tiny(**sections):
    raw = json.loads(json.dumps(TINY))
    for section, values in sections.items():
        if isinstance(values, dict):
            raw.setdefault(section, {}).update(values)
        else:
            raw[section] = values
    return validate_config(raw)


def labels(root):
    return [json.loads(p.read_text()) for p in sorted((root / layout.LABELS).glob("*.json"))]


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    root = tmp_path_factory.mktemp("plain") / "ds"
    generate(tiny(license="cc-by-4.0"), root, show_progress=False)
    return root


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    root = tmp_path_factory.mktemp("noisy") / "ds"
    generate(tiny(nuisance=NUISANCE, preview={"outline": True}), root, n=4, show_progress=False)
    return root


# -- item 4: images people can open ------------------------------------------------------------

def test_sensor_pngs_carry_sbit_and_previews_exist(plain):
    import cv2

    for i in range(3):
        data = (plain / layout.image_name(i)).read_bytes()
        assert read_sbit(data) == (12,)  # the default sensor's 12-bit ADC in a 16-bit PNG
        preview = cv2.imread(str(layout.preview_path(plain, i)), cv2.IMREAD_UNCHANGED)
        assert preview.dtype == np.uint8 and preview.shape == (160, 160)
        # tone-mapped: black background, the polygon shown bright
        assert preview.min() == 0 and preview.max() == 255


def test_outline_option_draws_on_the_preview(noisy, plain):
    import cv2

    outlined = cv2.imread(str(layout.preview_path(noisy, 0)), cv2.IMREAD_UNCHANGED)
    assert outlined.ndim == 3 and (outlined[..., 2] > outlined[..., 0]).any()  # red outline


def test_dataset_card_has_front_matter_counts_columns_and_licence(plain):
    import pyarrow.parquet as pq
    import yaml

    text = (plain / layout.CARD).read_text()
    assert text.startswith("---\n")
    front = yaml.safe_load(text.split("---\n")[1])
    assert front["license"] == "cc-by-4.0" and front["size_categories"] == ["n<1K"]
    assert front["configs"][0]["data_files"][0]["path"] == ["images/*.png", "metadata.jsonl"]
    names = [f["name"] for f in front["dataset_info"]["features"]]
    assert names == ["image", *pq.read_schema(plain / layout.LABELS_PARQUET).names]
    assert "**Samples:** 3" in text and "**Licence:** cc-by-4.0" in text
    assert '"seed": 5' in text  # the config, as recorded
    for column in ("qw", "R_row_major", "angles_deg_theta"):
        assert f"| `{column}` |" in text


def test_card_licence_defaults_to_unknown(noisy):
    assert "\nlicense: unknown\n" in (noisy / layout.CARD).read_text()


# -- item 5: labels a loader likes -------------------------------------------------------------

def test_parquet_quaternion_fixed_lists_and_types(plain):
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    from solver.conventions import rotation_from_quaternion

    schema = pq.read_schema(plain / layout.LABELS_PARQUET)
    assert not [f.name for f in schema if pa.types.is_null(f.type)]
    assert schema.field("R").type == pa.list_(pa.list_(pa.float64(), 3), 3)
    assert schema.field("R_row_major").type == pa.list_(pa.float64(), 9)
    table = pd.read_parquet(plain / layout.LABELS_PARQUET)
    for col in ("qw", "qx", "qy", "qz", "sensor_parameters_f_number", "beam_radius_1e2_mm"):
        assert table[col].dtype == np.float64
    assert table["width_px"].tolist() == table["width"].tolist() == [160] * 3
    for i, label in enumerate(labels(plain)):
        q = table.loc[i, ["qw", "qx", "qy", "qz"]].to_numpy(float)
        R = np.asarray(label["R"])
        assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
        # scalar first: 1e-12 is a few hundred ulps of the unit entries, rounding of the product
        assert np.abs(rotation_from_quaternion(q) - R).max() < 1e-12
        assert np.array_equal(table.loc[i, "R_row_major"], R.ravel())
        assert np.array_equal(np.stack(table.loc[i, "R"]), R)


def test_metadata_jsonl_has_the_new_columns(plain):
    rows = [json.loads(line) for line in (plain / layout.METADATA_JSONL).read_text().splitlines()]
    assert {"qw", "qx", "qy", "qz", "R_row_major", "width_px", "height_px"} <= set(rows[0])
    assert len(rows[0]["R_row_major"]) == 9


def test_huggingface_load_typed_with_the_card_features(plain, monkeypatch):
    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    datasets = pytest.importorskip("datasets")
    if not hasattr(datasets, "load_dataset"):
        pytest.skip("Hugging Face datasets is not installed")
    from datasets.info import DatasetInfosDict
    from huggingface_hub import DatasetCard

    card = DatasetCard.load(plain / layout.CARD)
    features = DatasetInfosDict.from_dataset_card_data(card.data)["default"].features
    ds = datasets.load_dataset("imagefolder", data_dir=str(plain), split="train",
                               features=features)
    assert len(ds) == 3  # previews/ are not samples
    null = [k for k, v in ds.features.items() if getattr(v, "dtype", "") == "null"]
    assert null == [] and ds.features["R_row_major"].length == 9
    assert ds[0]["qw"] == pytest.approx(json.loads(
        (plain / "metadata.jsonl").read_text().splitlines()[0])["qw"], abs=0)


# -- item 6: poses and nuisances ---------------------------------------------------------------

def test_nuisances_are_recorded_and_applied(noisy):
    import pandas as pd

    from cornersim.dataset.nuisance import sample_nuisances

    config = tiny(nuisance=NUISANCE, preview={"outline": True})
    table = pd.read_parquet(noisy / layout.LABELS_PARQUET)
    presets = set()
    for i, label in enumerate(labels(noisy)):
        drawn = label["nuisance"]
        assert drawn == sample_nuisances(config, i)  # from (seed, index) alone
        assert label["t_mm"] == [drawn["apex_x_mm"], drawn["apex_y_mm"], 0.0]
        assert -0.5 <= drawn["apex_x_mm"] <= 0.5 and 0.5 <= drawn["exposure_scale"] <= 1.5
        assert label["sensor"]["exposure_scale"] == drawn["exposure_scale"]
        assert label["sensor"]["parameters"]["name"] == drawn["sensor_preset"]
        bits = label["sensor"]["parameters"]["bits"]
        image = (noisy / label["sample"]["image"]).read_bytes()
        assert read_sbit(image) == (None if bits in (8, 16) else (bits,))
        presets.add(drawn["sensor_preset"])
        assert table.loc[i, "nuisance_apex_y_mm"] == drawn["apex_y_mm"]
    assert presets == {"default", "lowcost8"}  # seed 5 draws both in 4 samples


def test_nuisance_draws_do_not_depend_on_each_other_or_n():
    from cornersim.dataset.nuisance import sample_nuisances

    config = tiny(nuisance=NUISANCE)
    only_x = tiny(nuisance={"apex_x_mm": NUISANCE["apex_x_mm"]})
    for i in range(20):
        a, b = sample_nuisances(config, i), sample_nuisances(only_x, i)
        assert a["apex_x_mm"] == b["apex_x_mm"]
        assert b["exposure_scale"] == 1.0 and b["sensor_preset"] == "default"
    assert sample_nuisances(tiny(), 0) is None  # no [nuisance]: today's samples


def test_normal_nuisance_is_truncated_to_the_allowed_range():
    from cornersim.dataset.nuisance import sample_nuisances

    config = tiny(nuisance={"exposure_scale": {"normal": [0.1, 1.0]}})
    draws = np.array([sample_nuisances(config, i)["exposure_scale"] for i in range(300)])
    assert draws.min() > 0  # the key allows only positive scales
    assert (draws < 0.1).any() and (draws > 1.0).any()  # yet it is a spread, not a clip


@pytest.mark.parametrize("nuisance", [
    {"apex_x_mm": {"uniform": [1, -1]}},
    {"apex_x_mm": {"normal": [0, -0.1]}},
    {"apex_x_mm": {"gauss": [0, 1]}},
    {"apex_x_mm": 0.3},
    {"exposure_scale": {"fixed": 0}},
    {"sensor_preset": {"uniform": [1, 2]}},
    {"sensor_preset": {"choice": []}},
])
def test_bad_distributions_name_the_key(nuisance):
    key = next(iter(nuisance))
    with pytest.raises(CornersimError, match=rf"^config key nuisance\.{key} must be a "
                                             "distribution"):
        tiny(nuisance=nuisance)


def test_so3_is_uniform_on_the_zone_and_states_its_acceptance():
    from scipy import stats

    from cornersim.dataset.poses import sample_pose_draws

    poses = tiny(poses={"distribution": "so3", "theta_max_deg": 45.0})["poses"]
    drawn = [sample_pose_draws(poses, 9, i, 12.1, 1.51) for i in range(1500)]
    angles = np.array([a for a, _ in drawn])
    draws = np.array([d for _, d in drawn])
    assert drawn[7] == sample_pose_draws(poses, 9, 7, 12.1, 1.51)  # (seed, index) alone
    # Haar measure restricted to theta <= 45 deg: cos(theta) uniform, gamma uniform
    cos_t = np.cos(np.deg2rad(angles[:, 1]))
    assert stats.kstest(cos_t, stats.uniform(np.cos(np.pi / 4), 1 - np.cos(np.pi / 4)).cdf
                        ).pvalue > 1e-3
    assert stats.kstest(angles[:, 2], stats.uniform(-60, 120).cdf).pvalue > 1e-3
    # draws are geometric with p = the zone's share of SO(3), (1 - cos 45 deg) / 2 = 0.146
    # (light returns at every tilt up to 45 deg); 1 / mean within 4 standard errors
    p = (1 - np.cos(np.pi / 4)) / 2
    se = np.sqrt((1 - p) / p**2 / len(draws))
    assert abs(draws.mean() - 1 / p) < 4 * se


def test_so3_only_where_light_returns():
    from cornersim.dataset.poses import sample_pose_draws
    from solver.conventions import rotation_matrix
    from solver.forward import returned_polygon_batch

    poses = tiny(poses={"distribution": "so3", "theta_max_deg": 89.9})["poses"]
    angles = np.array([sample_pose_draws(poses, 2, i, 12.1, 1.51)[0] for i in range(400)])
    R = rotation_matrix(*np.deg2rad(angles.T))
    assert returned_polygon_batch(R, 12.1, 1.51).valid.all()
    assert angles[:, 1].max() > 45  # beyond the default cap: the whole aperture region


@pytest.mark.parametrize("distribution", ["uniform", "so3"])
def test_per_angle_ranges(distribution):
    from cornersim.dataset.poses import sample_pose_draws

    poses = tiny(poses={"distribution": distribution, "theta_min_deg": 10.0,
                        "theta_max_deg": 30.0, "phi_min_deg": 20.0, "phi_max_deg": 80.0,
                        "gamma_min_deg": -5.0, "gamma_max_deg": 15.0})["poses"]
    a = np.array([sample_pose_draws(poses, 4, i, 12.1, 1.51)[0] for i in range(200)])
    assert (a[:, 0] >= 20).all() and (a[:, 0] <= 80).all()
    assert (a[:, 1] >= 10).all() and (a[:, 1] <= 30).all()
    assert (a[:, 2] >= -5).all() and (a[:, 2] <= 15).all()
    assert np.ptp(a[:, 0]) > 50 and np.ptp(a[:, 2]) > 15  # spread over the ranges


def test_so3_dataset_records_its_draws(tmp_path):
    root = tmp_path / "so3"
    generate(tiny(poses={"distribution": "so3"}), root, n=2, show_progress=False)
    for label in labels(root):
        assert label["sample"]["pose_draws"] >= 1 and label["angles_deg"]["theta"] <= 40


def test_min_above_max_is_refused():
    with pytest.raises(CornersimError, match="poses.gamma_min_deg: larger than"):
        tiny(poses={"gamma_min_deg": 10.0, "gamma_max_deg": 0.0})


def test_configs_without_new_keys_record_what_they_did_before():
    """The late keys at their defaults are left out, so old datasets keep their config bytes."""
    config = tiny()
    assert set(config) == {"name", "seed", "samples", "description", "cube", "render",
                           "sensor", "poses"}
    assert set(config["poses"]) == {"distribution", "theta_max_deg", "theta_min_deg",
                                    "phi_deg", "theta_deg", "gamma_deg", "list_deg"}
    assert tiny(license="mit")["license"] == "mit"


# -- item 7: files readable by others ----------------------------------------------------------

@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_generated_files_honour_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        generate(tiny(), tmp_path / "ds", n=1, show_progress=False)
    finally:
        os.umask(old)
    files = [p for p in (tmp_path / "ds").rglob("*") if p.is_file()]
    assert len(files) >= 8
    modes = {str(p.relative_to(tmp_path)): stat.S_IMODE(p.stat().st_mode) for p in files}
    assert set(modes.values()) == {0o666 & ~umask}, modes
