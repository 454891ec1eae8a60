"""Per-sample imperfections in dataset configs (issue 11, deliverable 6): schema, draws,
labels, the Parquet columns, and a generated dataset of a sampled corner."""

import subprocess
import sys

import numpy as np
import pytest

from cornersim.dataset.config import validate_config
from cornersim.dataset.imperfections import (
    NUISANCE_KEYS,
    STREAMS,
    check_config,
    cube_corner,
    sample_imperfections,
)
from cornersim.dataset.nuisance import STREAMS as OTHER_STREAMS
from cornersim.dataset.table import arrow_table, flatten_label
from cornersim.errors import CornersimError

RAW = {"cube": {"cut": "hex", "diameter_mm": 16.0},
       "nuisance": {"chamfer_mm": {"uniform": [0.0, 0.2]},
                    "dihedral_error_1_arcsec": {"normal": [0.0, 3.0]},
                    "wedge_arcsec": {"fixed": 10.0},
                    "apex_offset_x_mm": {"choice": [-0.05, 0.05]}}}


def test_ideal_config_records_nothing_new():
    c = validate_config({})
    assert "cut" not in c["cube"] and "nuisance" not in c  # config.json bytes unchanged
    assert sample_imperfections(c, 0) is None
    check_config(c)  # the ideal corner needs nothing from the renderer


def test_draws_have_units_ranges_and_own_streams():
    c = validate_config(RAW)
    assert set(STREAMS.values()).isdisjoint(OTHER_STREAMS.values()) and 0 not in STREAMS.values()
    a = [sample_imperfections(c, i) for i in range(200)]
    assert a[7] == sample_imperfections(c, 7)  # a function of (seed, index) only
    ch = np.array([x["chamfer_mm"] for x in a])
    assert ch.min() >= 0.0 and ch.max() <= 0.2 and ch.std() > 0.03  # uniform: sd 0.2/sqrt12
    d1 = np.array([x["dihedral_error_1_arcsec"] for x in a])
    # 200 normal draws of sd 3: the sample sd within +-25 % (5 sigma of its spread, 5 %)
    assert 2.25 < d1.std() < 3.75
    assert {x["wedge_arcsec"] for x in a} == {10.0}
    assert {x["apex_offset_x_mm"] for x in a} == {-0.05, 0.05}
    assert all(x["cut"] == "hex" and x["diameter_mm"] == 16.0 for x in a)
    assert set(a[0]) == {"cut", "diameter_mm", *NUISANCE_KEYS}
    # another key's draws do not move these
    more = validate_config({**RAW, "nuisance": {**RAW["nuisance"],
                                                "wedge_azimuth_deg": {"uniform": [0, 90]}}})
    assert sample_imperfections(more, 5)["chamfer_mm"] == a[5]["chamfer_mm"]


def test_sample_corner_and_label_columns():
    c = validate_config(RAW)
    v = sample_imperfections(c, 3)
    cube = cube_corner(c, v)
    assert cube.cut == "hex" and cube.diameter_mm == 16.0
    assert cube.chamfer_mm == v["chamfer_mm"]
    assert cube.dihedral_errors_arcsec == (v["dihedral_error_1_arcsec"], 0.0, 0.0)
    assert cube.apex_offset_mm == (v["apex_offset_x_mm"], 0.0) and cube.mount_diameter_mm is None
    rows = [flatten_label({"phi_deg": 1.0, "imperfections": sample_imperfections(c, i)})
            for i in range(3)]
    table = arrow_table(rows)
    assert "imperfections_chamfer_mm" in table.column_names
    assert table.column("imperfections_cut").to_pylist() == ["hex"] * 3


@pytest.mark.parametrize("raw, message", [
    ({"cube": {"cut": "oval"}}, "cube.cut"),
    ({"nuisance": {"wedge_arcsec": {"uniform": [-1.0, 2.0]}}}, "nuisance.wedge_arcsec"),
])
def test_bad_keys_fail_at_validation(raw, message):
    with pytest.raises(CornersimError, match=message):
        validate_config(raw)


def test_impossible_corner_is_one_line():
    c = validate_config({"nuisance": {"apex_offset_x_mm": {"fixed": 0.1}}})  # triangle cut
    with pytest.raises(CornersimError, match="^imperfections: "):
        cube_corner(c, sample_imperfections(c, 0))


@pytest.mark.slow  # one small render in a subprocess: ~10-25 s (kernel compile when cold)
def test_generate_renders_the_sampled_corner(tmp_path):
    # The sampled corner reaches the renderer: the label's cube description (the renderer's
    # own) holds the drawn chamfer and cut, the three dark bands are labelled, and the Parquet
    # table has the imperfection columns.
    import json

    import pandas as pd

    cfg = tmp_path / "c.toml"
    cfg.write_text('samples = 1\n[cube]\nl_mm = 2.0\ncut = "hex"\ndiameter_mm = 2.4\n'
                   '[render]\nwidth_px = 64\nheight_px = 64\npixel_mm = 0.06\n'
                   '[sensor]\npreset = "ideal"\n[optics]\nmodel = "ideal"\n'
                   '[nuisance]\nchamfer_mm = {uniform = [0.02, 0.05]}\n', encoding="utf-8")
    out = tmp_path / "ds"
    r = subprocess.run([sys.executable, "-m", "cornersim", "generate", str(cfg), "--out",
                        str(out), "--quiet"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, (r.stdout, r.stderr)
    label = json.loads(next((out / "labels").glob("*.json")).read_text(encoding="utf-8"))
    drawn = label["imperfections"]["chamfer_mm"]
    assert 0.02 <= drawn <= 0.05
    assert label["cube"]["chamfer_mm"] == drawn and label["cube"]["cut"] == "hex"
    assert len(label["dark_lines"]) == 3
    table = pd.read_parquet(out / "labels.parquet")
    assert table["imperfections_chamfer_mm"].iloc[0] == drawn


def test_diffuse_chamfer_finish_in_configs():
    # [cube] chamfer_finish / chamfer_albedo reach the sample's corner; an absorbing config's
    # imperfections block keeps its keys (and bytes): the finish keys appear only for diffuse.
    assert set(sample_imperfections(validate_config(RAW), 0)) == {"cut", "diameter_mm",
                                                                  *NUISANCE_KEYS}
    c = validate_config({**RAW, "cube": {**RAW["cube"], "chamfer_finish": "diffuse",
                                         "chamfer_albedo": 0.3}})
    v = sample_imperfections(c, 0)
    assert v["chamfer_finish"] == "diffuse" and v["chamfer_albedo"] == 0.3
    cube = cube_corner(c, v)
    assert cube.chamfer_finish == "diffuse" and cube.chamfer_albedo == 0.3
    with pytest.raises(CornersimError, match="chamfer_albedo"):
        validate_config({"cube": {"chamfer_finish": "diffuse", "chamfer_albedo": 2.0}})
    with pytest.raises(CornersimError, match="chamfer_finish"):
        validate_config({"cube": {"chamfer_finish": "matte"}})
