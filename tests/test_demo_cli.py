"""``cornersim demo``: its exit status follows the validation (issue 10, item 6).

The demo's own dataset (24 samples, 1024 x 1024, diffraction optics) takes minutes, so these
tests swap its embedded config for a tiny one (128 x 128 px at 0.06 mm, l = 3 mm, ideal
optics: the polygon spans some 60 px at tilts up to 30 degrees) and run the real generate and
validate behind the real command.
"""

import pytest

from cornersim.cli import demo, main
from cornersim.dataset.config import validate_config

TINY = {"name": "tiny", "seed": 11, "samples": 2, "cube": {"l_mm": 3.0},
        "render": {"width_px": 128, "height_px": 128, "pixel_mm": 0.06},
        "poses": {"theta_max_deg": 30.0}, "optics": {"model": "ideal"}}


def run_demo(monkeypatch, tmp_path, config):
    monkeypatch.setattr(demo, "demo_config", lambda: validate_config(config))
    return main(["demo", "--out", str(tmp_path / "demo"), "-n", "1"])


def test_demo_exits_0_when_every_sample_validates(monkeypatch, tmp_path, capsys):
    assert run_demo(monkeypatch, tmp_path, TINY) == 0
    out = capsys.readouterr()
    assert "failures: 0 of 1" in out.out and "failed validation" not in out.err


def test_demo_exits_1_with_a_summary_when_samples_fail(monkeypatch, tmp_path, capsys):
    # 24 px x 0.06 mm = 1.4 mm of frame cannot hold a polygon some 3.6 mm across: the solver
    # refuses a polygon cut by the border, so the sample fails.
    config = {**TINY, "render": {"width_px": 24, "height_px": 24, "pixel_mm": 0.06}}
    assert run_demo(monkeypatch, tmp_path, config) == 1
    # The last line (generate's progress bar is on stderr before it), and only it, says so.
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("cornersim demo: 1 of 1 samples failed validation"), err
    assert sum("failed validation" in line for line in err) == 1, err


def test_the_demo_images_through_the_diffraction_limited_stop():
    # The physical default (issue 10, item 6): incoherent light, defocus on, the default stop.
    from solver.optics.system import DEFAULT_NA

    config = demo.demo_config()
    assert config["optics"] == {"model": "diffraction"}
    from cornersim.dataset.config import optical_system

    system = optical_system(config)
    assert system.illumination == "incoherent" and system.defocus
    assert system.na == pytest.approx(DEFAULT_NA, rel=1e-12)  # asin(NA) = 0.5 deg, one stop
