"""Dataset configs' [optics] section: diffraction-limited samples, recorded in the labels."""

from __future__ import annotations

import json
import math

import pytest
from _dataset_helpers import config_from

from cornersim.dataset.config import optical_system
from cornersim.dataset.generate import generate
from cornersim.errors import CornersimError

RAW = {"name": "optics", "seed": 3, "cube": {"l_mm": 2.0},
       "render": {"width_px": 64, "height_px": 64, "pixel_mm": 0.06},
       "poses": {"theta_max_deg": 20.0}, "sensor": {"preset": "default"}}


def test_a_config_without_optics_is_diffraction_limited_and_says_so():
    # The physical default (issue 10, item 6): incoherent light, defocus on, the stop the
    # render's acceptance (0.5 deg); the record always names the model, so it stays truthful.
    from solver.optics import OpticalSystem

    config = config_from(RAW)
    assert config["optics"] == {"model": "diffraction"}
    assert optical_system(config) == OpticalSystem(na=math.sin(math.radians(0.5)),
                                                   wavelength_nm=632.8)


def test_ideal_optics_record_no_section_and_old_records_read_as_ideal():
    # The section holds only late keys: an ideal config records the bytes it always did, so the
    # datasets made before the flip still resume; and a record without the section (made
    # before the flip) is read back as the ideal geometric image it was made with.
    config = config_from(RAW, optics={"model": "ideal"})
    assert "optics" not in config
    assert optical_system(config) is None
    old = config_from(RAW)
    del old["optics"]
    assert optical_system(old) is None


def test_the_stop_is_the_acceptance_unless_na_is_given():
    system = optical_system(config_from(RAW, optics={"model": "diffraction"}))
    assert system.na == pytest.approx(math.sin(math.radians(0.5)), rel=1e-12)
    system = optical_system(config_from(RAW, render={"acceptance_deg": 1.0},
                                        optics={"model": "diffraction"}))
    assert system.na == pytest.approx(math.sin(math.radians(1.0)), rel=1e-12)
    system = optical_system(config_from(RAW, cube={"wavelength_nm": 850.0},
                                        optics={"model": "diffraction", "na": 0.02,
                                                "illumination": "coherent"}))
    assert (system.na, system.wavelength_nm, system.coherent) == (0.02, 850.0, True)


@pytest.mark.parametrize(("optics", "words"), [
    ({"model": "blurry"}, "optics.model"),
    ({"model": "diffraction", "na": 1.5}, "optics.na"),
    ({"model": "diffraction", "fill_factor": 0.0}, "optics.fill_factor"),
    ({"model": "diffraction", "focus_mm": 1e6}, "optics.focus_mm"),
    ({"model": "diffraction", "colour": "red"}, "colour"),
])
def test_bad_optics_fail_before_any_work(optics, words):
    with pytest.raises(CornersimError, match=words):
        config_from(RAW, optics=optics)


def test_diffraction_dataset_labels_its_optics(tmp_path):
    config = config_from(RAW, optics={"model": "diffraction", "defocus": False})
    generate(config, tmp_path / "ds", n=2, show_progress=False)
    label = json.loads((tmp_path / "ds" / "labels" / "000000.json").read_text())
    assert label["optics"]["model"] == "diffraction"
    assert label["optics"]["defocus"] is False
    # k = ceil(2 * 4 NA p / lambda) at 0.06 mm = ceil(6.6) = 7 sub-pixels per pixel.
    assert label["optics"]["supersampling"] == 7
    assert (label["pixel_mm"], label["width"]) == (0.06, 64)
    recorded = json.loads((tmp_path / "ds" / "config.json").read_text())["config"]
    assert recorded["optics"] == {"model": "diffraction", "defocus": False}


def test_per_sample_focus_nuisance_moves_the_focus_plane(tmp_path):
    config = config_from(RAW, optics={"model": "diffraction", "focus_mm": 0.5},
                         nuisance={"focus_mm": {"uniform": [-2.0, 2.0]}})
    generate(config, tmp_path / "ds", n=2, show_progress=False)
    for i in range(2):
        label = json.loads((tmp_path / "ds" / "labels" / f"00000{i}.json").read_text())
        drawn = label["nuisance"]["focus_mm"]
        assert -2.0 <= drawn <= 2.0
        # The sample's optics: the section's focus plus the sample's draw.
        assert label["optics"]["focus_mm"] == pytest.approx(0.5 + drawn, abs=1e-12)


def test_the_bound_of_a_diffraction_sample_goes_through_its_optics(tmp_path):
    # What validate does per sample (cornersim.bounds.label_bound), in-process; the CLI run
    # is tests/test_validate_score.py's slow test.
    from cornersim.bounds import label_bound, lit_level
    from cornersim.io import read_exr
    from cornersim.report import context

    config = config_from(RAW, optics={"model": "diffraction", "defocus": False})
    generate(config, tmp_path / "ds", n=2, show_progress=False)
    labels, rows = [], []
    for i in range(2):
        label = json.loads((tmp_path / "ds" / "labels" / f"{i:06d}.json").read_text())
        level = lit_level(read_exr(tmp_path / "ds" / "linear" / f"{i:06d}.exr"))
        optics = label_bound(label, level)
        box = label_bound({k: v for k, v in label.items() if k != "optics"}, level)
        # NA 0.0087 at 0.06 mm: lambda / (NA p) = 1.2; the Airy edge spread (Gaussian-equivalent
        # sigma 0.25 px, long tails) loses information: the bound rises above the box pixels'
        # (tests/test_crb_optics.py: by 14 % already at lambda / (NA p) = 0.2), though less
        # than the 2.35 times of the same stop at 0.02 mm, a 3 times wider blur in pixels.
        ratio = optics["sigma"]["geodesic"] / box["sigma"]["geodesic"]
        assert 1.2 < ratio < 2.35, ratio
        assert optics["bright_e"] == box["bright_e"]
        labels.append(label)
        rows.append({"bright_e": optics["bright_e"], "theta_true_deg": 10.0})
    text = dict(context({}, labels, rows, None))["bound"]
    assert "through the label's optics" in text
    plain = dict(context({}, [{k: v for k, v in lb.items() if k != "optics"} for lb in labels],
                         rows, None))["bound"]
    assert "optics" not in plain and "exact pixel coverage, the sensor's noise" in plain
