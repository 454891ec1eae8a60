"""``cornersim validate`` and ``cornersim score`` on real datasets made by the real CLI.

The dataset is tiny (128 x 128 px at 0.06 mm, l = 3 mm, so the polygon spans some 60 px at
tilts up to 30 degrees; the geometric image, ``model = "ideal"``, as these tests are about
validate and score, not the optics): three samples render in about a second. Every command
runs as a real process, so exit codes, one-line errors and what is left on disk are what a
user gets.
"""

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]

CONFIG = """
name = "tiny"
seed = 11
samples = 3
[cube]
l_mm = 3.0
[render]
width_px = 128
height_px = 128
pixel_mm = 0.06
[poses]
theta_max_deg = 30.0
[optics]
model = "ideal"
"""

#: float64 round trips (quaternion, matrix, angles) of a true rotation: errors of ~1e-15 rad,
#: 1e-9 arcsec is far above that and far below any real error.
EXACT_ARCSEC = 1e-6


def cli(*args: str, timeout: int = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT),
                                                        os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-m", "cornersim", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, env=env)


def make_dataset(path: Path, config: str = CONFIG) -> Path:
    toml = path.parent / f"{path.name}.toml"
    toml.write_text(config)
    res = cli("generate", toml, "--out", path)
    assert res.returncode == 0, res.stderr
    return path


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("vs") / "ds")


@pytest.fixture
def copy(dataset, tmp_path) -> Path:
    """A private copy of the dataset to damage."""
    return Path(shutil.copytree(dataset, tmp_path / "ds"))


def one_line_error(res: subprocess.CompletedProcess, code: int, fragment: str) -> None:
    assert res.returncode == code, (res.returncode, res.stdout, res.stderr)
    # libOpenEXR may print its own diagnostic for a damaged EXR before ours (issue 13, item
    # 13: silenced in the solver's reader); the command's own output is one line, the last.
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert lines[0].startswith("cornersim ") and fragment in lines[0], lines[0]


def truth(dataset: Path) -> pd.DataFrame:
    return pd.read_parquet(dataset / "labels.parquet")


def true_rotations(dataset: Path) -> list[np.ndarray]:
    return [np.array([list(r) for r in R], float) for R in truth(dataset)["R"]]


# -- generate records hashes --------------------------------------------------------------------

def test_generate_records_the_sha256_of_every_file(dataset):
    lines = (dataset / "sha256sums.txt").read_text().splitlines()
    listed = {name: digest for digest, name in (line.split("  ", 1) for line in lines)}
    expect = {str(p.relative_to(dataset)) for p in dataset.rglob("*") if p.is_file()} - {
        "dataset.json", "sha256sums.txt"}
    # config, metadata, labels.parquet and the dataset card; per sample (3 here) the image, the
    # linear EXR, the label and the preview.
    assert set(listed) == expect and len(listed) == 4 + 3 * 4
    for name, digest in listed.items():
        assert hashlib.sha256((dataset / name).read_bytes()).hexdigest() == digest
    if shutil.which("sha256sum"):  # the coreutils format: checkable without cornersim
        res = subprocess.run(["sha256sum", "--quiet", "-c", "sha256sums.txt"], cwd=dataset,
                             capture_output=True, text=True)
        assert res.returncode == 0, res.stdout + res.stderr


# -- validate: context, bound, --out, the Parquet join ------------------------------------------

def test_validate_reports_context_and_bound(dataset, tmp_path):
    from cornersim.bounds import lit_level
    from cornersim.io import read_exr
    from solver.crb import fisher_bound, image_jacobian
    from solver.cube_corner import CubeCorner
    from solver.pixel_grid import PixelGrid

    out = tmp_path / "rep"
    res = cli("validate", dataset, "--out", out)
    assert res.returncode == 0, res.stderr
    for fact in ("pixel size: 0.06 mm", "image: 128 x 128 px", "acceptance half-angle 0.5 deg",
                 "sensor: default, 12-bit", "electrons of a lit pixel", "tilt theta",
                 "(config: 0 .. 30)", "16 SHA-256 verified", "RMS / bound"):
        assert fact in res.stdout and fact in (out / "report.md").read_text(), fact
    assert not (dataset / "report.md").exists()  # --out: nothing in the dataset folder
    for name in ("errors.csv", "errors.parquet", "error_vs_theta.png", "error_map.png",
                 "sigma_vs_error.png"):
        assert (out / name).is_file()
    errors = pd.read_parquet(out / "errors.parquet")
    labels = truth(dataset)
    assert errors["sample_index"].tolist() == labels["sample_index"].tolist()
    joined = labels.merge(errors, on="sample_index", validate="one_to_one")
    assert len(joined) == 3 and errors["geodesic_arcsec"].dtype == np.float64
    # The bound of sample 0 from first principles: the label's sensor noise by hand, the apex
    # a nuisance (the default lsq solve fits it).
    label = json.loads((dataset / "labels/000000.json").read_text())
    p = label["sensor"]["parameters"]
    bright = lit_level(read_exr(dataset / "linear/000000.exr")) \
        * label["sensor"]["electrons_at_unit_irradiance"]
    cx, cy = label["image_center_mm"]
    jac = image_jacobian(np.array(label["R"]), PixelGrid(128, 128, 0.06, cx, cy),
                         CubeCorner(3.0, label["n"]), t_xy=label["t_mm"][:2], translation=True)
    crb = fisher_bound(jac, bright, read_e=float(np.hypot(p["dark_noise_e"], p["dsnu_e"])),
                       dark_e=p["dark_current_e_per_s"] * p["exposure_time_s"],
                       prnu=p["prnu_percent"] / 100, quant_e=1 / p["system_gain_dn_per_e"],
                       free_translation=True)
    assert "apex position fitted" in (out / "report.md").read_text()
    row = errors.iloc[0]
    assert row["bright_e"] == pytest.approx(bright, rel=1e-12)
    assert row["crb_geodesic_arcsec"] == pytest.approx(
        np.rad2deg(crb.geodesic_rms) * 3600, rel=1e-9)
    # RMS / bound: 3 samples x 3 rotation axes give ~9 squared terms, so an efficient solver's
    # ratio is sqrt(chi2_9 / 9): below 0.39 with probability 1e-3. The least-squares solver is
    # not better than the bound; at 60 px polygons it is within a few times it (docs/study.md).
    summary_line = next(line for line in res.stdout.splitlines()
                        if line.startswith("| geodesic"))
    ratio = float(summary_line.rstrip(" |").split("|")[-1])
    assert 0.39 < ratio < 10.0


def test_validate_bound_matches_how_the_samples_were_solved(dataset, tmp_path):
    """The default lsq solve fits the apex: its errors are divided by the free-apex bound;
    ``--apex-on-axis`` (and the methods that take the apex on the axis) by the known-apex one.

    In-process (:func:`cornersim.validate.validate`, what the CLI calls) for the summary's
    keys; each per-sample bound against :func:`solver.crb.crb_image` computed here, both
    kinds. With the apex a nuisance the Fisher information of the angles can only drop (the
    Schur complement of the extra rows), and on these 60-px polygons it drops clearly: the
    centroid no longer fixes the tilt (docs/solver.md: 12-22 % on such images). Each run's
    ratio is its RMS error over its own bound's RMS.
    """
    from cornersim.bounds import lit_level, noise_terms
    from cornersim.io import read_exr
    from cornersim.sensor import SensorParams
    from cornersim.validate import validate
    from solver.crb import fisher_bound, image_jacobian
    from solver.cube_corner import CubeCorner
    from solver.pixel_grid import PixelGrid

    free = validate(dataset, "lsq", tmp_path / "free")
    known = validate(dataset, "lsq", tmp_path / "known", apex_on_axis=True)
    paper = validate(dataset, "paper", tmp_path / "paper")
    assert (free["bound_apex"], known["bound_apex"], paper["bound_apex"]) == (
        "free", "known", "known")
    assert "apex known" in (tmp_path / "known" / "report.md").read_text()
    assert "--apex-on-axis" in (tmp_path / "known" / "report.md").read_text()
    rows = {k: pd.read_parquet(tmp_path / k / "errors.parquet") for k in ("free", "known",
                                                                           "paper")}
    ratios = []
    for i in range(3):
        label = json.loads((dataset / f"labels/{i:06d}.json").read_text())
        bright = lit_level(read_exr(dataset / f"linear/{i:06d}.exr")) \
            * label["sensor"]["electrons_at_unit_irradiance"]
        cx, cy = label["image_center_mm"]
        jac = image_jacobian(np.array(label["R"]), PixelGrid(128, 128, 0.06, cx, cy),
                             CubeCorner(3.0, label["n"]), translation=True)
        noise = noise_terms(SensorParams(**label["sensor"]["parameters"]))
        arcsec = {f: np.rad2deg(fisher_bound(jac, bright, **noise, free_translation=f)
                                .geodesic_rms) * 3600 for f in (True, False)}
        assert rows["free"]["crb_geodesic_arcsec"][i] == pytest.approx(arcsec[True], rel=1e-9)
        for k in ("known", "paper"):
            assert rows[k]["crb_geodesic_arcsec"][i] == pytest.approx(arcsec[False], rel=1e-9)
        ratios.append(arcsec[True] / arcsec[False])
    # A nuisance never tightens a bound; here it loosens it by more than the 1e-9 above.
    assert all(1.05 < r < 3.0 for r in ratios), ratios
    for s in (free, known, paper):
        g, b = s["geodesic"], s["bound"]["geodesic"]
        assert b["ratio"] == pytest.approx(g["rms"] / b["rms"], rel=1e-12)
    # Divided by the known-apex bound, the same free-apex errors would read this much higher.
    assert free["bound"]["geodesic"]["rms"] / known["bound"]["geodesic"]["rms"] > 1.05
    # score: the same two bounds for external predictions (free by default, known with
    # apex_on_axis); a 10-arcsec rotation of the truth scores 10 arcsec over each.
    from cornersim.predictions import score_predictions

    pred = _write(tmp_path / "p.jsonl", [{"sample_index": i, "R": (_rot_x(10.0) @ R).tolist()}
                                         for i, R in enumerate(true_rotations(dataset))])
    for kind, on_axis, ref in (("free", False, free), ("known", True, known)):
        sc = score_predictions(dataset, pred, tmp_path / f"score-{kind}", True, on_axis)
        assert sc["bound_apex"] == kind
        assert sc["bound"]["geodesic"]["rms"] == pytest.approx(ref["bound"]["geodesic"]["rms"],
                                                               rel=1e-12)
        assert sc["bound"]["geodesic"]["ratio"] == pytest.approx(
            10.0 / ref["bound"]["geodesic"]["rms"], rel=1e-6)


def test_validate_default_keeps_the_dataset_folder(copy):
    """Without --out validate writes DIR/report.md, DIR/errors.csv as before (the contract)."""
    res = cli("validate", copy, "--no-bound")
    assert res.returncode == 0, res.stderr
    assert (copy / "report.md").is_file() and (copy / "errors.parquet").is_file()
    assert "bound RMS" in (copy / "report.md").read_text()


def test_validate_exits_1_on_failed_samples(tmp_path):
    """A polygon outside the frame cannot be solved: exit 1, or 0 with --allow-failures."""
    bad = make_dataset(tmp_path / "off", CONFIG.replace("samples = 3", "samples = 1")
                       .replace("pixel_mm = 0.06", "pixel_mm = 0.06\ncenter_x_mm = 50.0"))
    res = cli("validate", bad, "--out", tmp_path / "r1")
    assert res.returncode == 1 and "failures: 1 of 1" in res.stdout, res.stdout + res.stderr
    res = cli("validate", bad, "--out", tmp_path / "r2", "--allow-failures")
    assert res.returncode == 0 and "failures: 1 of 1" in res.stdout


def test_validate_out_under_a_file_is_one_line(dataset, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    one_line_error(cli("validate", dataset, "--out", blocker / "sub"), 2, "is a file, not a folder")


@pytest.fixture
def tiny_disk(tmp_path):
    """A 64 KiB tmpfs (a full disk for a report); skipped where mounting is not allowed."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)],
                         capture_output=True, text=True)
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {res.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=True)


def test_validate_on_a_full_disk_is_one_line_and_leaves_nothing(dataset, tiny_disk):
    res = cli("validate", dataset, "--out", tiny_disk / "rep", "--no-bound")
    one_line_error(res, 2, f"cannot write the report in {tiny_disk / 'rep'}: No space left")
    assert list(tiny_disk.iterdir()) == []


# -- validate: integrity ------------------------------------------------------------------------

def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _flip(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def _edit_json(path: Path, change) -> None:
    obj = json.loads(path.read_text())
    change(obj)
    path.write_text(json.dumps(obj))


def _no_manifest(root: Path) -> None:
    (root / "sha256sums.txt").unlink()


def _huge_png(path: Path) -> None:
    """A valid PNG header claiming 100000 x 100000 16-bit pixels (more than OpenCV decodes)."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    path.write_bytes(b"\x89PNG\r\n\x1a\n"
                     + chunk(b"IHDR", struct.pack(">IIBBBBB", 100000, 100000, 16, 0, 0, 0, 0))
                     + chunk(b"IDAT", zlib.compress(b"\0" * 100)) + chunk(b"IEND", b""))


DAMAGES = {
    "missing image": (lambda r: (r / "images/000001.png").unlink(), "000001.png is missing"),
    "truncated EXR": (lambda r: _truncate(r / "linear/000000.exr"), "000000.exr is corrupt"),
    "changed image byte": (lambda r: _flip(r / "images/000002.png"), "000002.png is corrupt"),
    "missing EXR, old dataset": (
        lambda r: (_no_manifest(r), (r / "linear/000002.exr").unlink()), "000002.exr is missing"),
    "corrupt EXR, old dataset": (
        lambda r: (_no_manifest(r), _truncate(r / "linear/000001.exr")), "000001.exr"),
    "corrupt PNG, old dataset": (
        lambda r: (_no_manifest(r), _truncate(r / "images/000000.png")), "000000.png is corrupt"),
    "PNG claiming 100000 x 100000, old dataset": (
        lambda r: (_no_manifest(r), _huge_png(r / "images/000001.png")),
        "header claims 100000 x 100000 pixels"),
    "missing metadata.jsonl": (lambda r: (r / "metadata.jsonl").unlink(),
                               "metadata.jsonl is missing"),
    "missing labels.parquet": (lambda r: (r / "labels.parquet").unlink(),
                               "labels.parquet is missing"),
    "garbage labels.parquet, old dataset": (
        lambda r: (_no_manifest(r), (r / "labels.parquet").write_bytes(b"PAR1 nonsense")),
        "labels.parquet is corrupt"),
    "metadata row edited, old dataset": (
        lambda r: (_no_manifest(r), (r / "metadata.jsonl").write_text(
            (r / "metadata.jsonl").read_text().replace('"pixel_mm": 0.06', '"pixel_mm": 0.07',
                                                       1))),
        "metadata.jsonl: row 0 disagrees"),
    "angles disagree with R": (
        lambda r: _edit_json(r / "labels/000001.json",
                             lambda o: o["angles_deg"].update(theta=o["angles_deg"]["theta"] + 1)),
        "angles_deg disagree with R"),
    "corrupt label JSON": (lambda r: (r / "labels/000002.json").write_text("{not json"),
                           "000002.json is corrupt"),
    "corrupt dataset.json": (lambda r: (r / "dataset.json").write_text("{"),
                             "dataset.json is corrupt"),
    "wrong sample count": (lambda r: _edit_json(r / "dataset.json",
                                                lambda o: o.update(samples=2)),
                           "says 2 samples"),
}


@pytest.mark.parametrize("case", list(DAMAGES))
def test_validate_refuses_a_damaged_dataset(copy, case):
    damage, fragment = DAMAGES[case]
    damage(copy)
    before = sorted(p.name for p in copy.iterdir())
    res = cli("validate", copy, "--no-bound")
    one_line_error(res, 2, fragment)
    assert sorted(p.name for p in copy.iterdir()) == before  # no report, nothing partial


# -- score --------------------------------------------------------------------------------------

def _rot_x(arcsec: float) -> np.ndarray:
    a = np.deg2rad(arcsec / 3600.0)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def _quat_rows(Rs):
    from scipy.spatial.transform import Rotation

    rows = []
    for i, R in enumerate(Rs):
        x, y, z, w = Rotation.from_matrix(R).as_quat()
        rows.append({"sample_index": i, "qw": w, "qx": x, "qy": y, "qz": z})
    return rows


def _angle_rows(Rs):
    from solver.conventions import angles_from_rotation

    return [dict(zip(("file_name", "phi_deg", "theta_deg", "gamma_deg"),
                     (f"images/{i:06d}.png", *np.rad2deg(angles_from_rotation(R))), strict=True))
            for i, R in enumerate(Rs)]


def _write(path: Path, rows: list[dict]) -> Path:
    frame = pd.DataFrame(rows)
    if path.suffix == ".csv":
        frame.to_csv(path, index=False)
    elif path.suffix == ".parquet":
        frame.to_parquet(path, index=False)
    else:
        path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return path


@pytest.mark.parametrize("form", ["quaternion.csv", "matrix.csv", "R.jsonl", "angles.parquet"])
def test_score_reads_every_pose_form(dataset, tmp_path, form):
    """A known 10-arcsec rotation about x added to the truth scores as 10 arcsec geodesic."""
    Rs = [_rot_x(10.0) @ R for R in true_rotations(dataset)]
    kind = form.split(".")[0]
    if kind == "quaternion":
        rows = _quat_rows(Rs)
        rows[1] = {k: (-v if k != "sample_index" else v) for k, v in rows[1].items()}  # -q = q
    elif kind == "matrix":
        rows = [{"index": i, **{f"r{a}{b}": R[a, b] for a in range(3) for b in range(3)}}
                for i, R in enumerate(Rs)]
    elif kind == "R":
        rows = [{"sample_index": i, "R": R.tolist()} for i, R in enumerate(Rs)][::-1]
    else:
        rows = _angle_rows(Rs)
    pred = _write(tmp_path / f"{kind}{Path(form).suffix}", rows)
    out = tmp_path / "rep"
    res = cli("score", dataset, pred, "--out", out, "--no-bound")
    assert res.returncode == 0, res.stderr
    errors = pd.read_parquet(out / "errors.parquet")
    assert errors["sample_index"].tolist() == [0, 1, 2]
    np.testing.assert_allclose(errors["geodesic_arcsec"], 10.0, rtol=1e-6)
    assert "# Score of" in (out / "report.md").read_text()


def test_score_uses_validate_metrics(dataset, tmp_path):
    """The solver's own answers written as a predictions file score exactly as validate."""
    from cornersim.dataset.integrity import check_dataset
    from cornersim.validate import solve_dataset

    records = solve_dataset(dataset, check_dataset(dataset).labels, "lsq")
    rows = [{"sample_index": i, "R": rec["rotation"]} for i, rec in enumerate(records)]
    pred = _write(tmp_path / "lsq.jsonl", rows)
    assert cli("score", dataset, pred, "--out", tmp_path / "s").returncode == 0
    assert cli("validate", dataset, "--out", tmp_path / "v").returncode == 0
    s = pd.read_parquet(tmp_path / "s/errors.parquet")
    v = pd.read_parquet(tmp_path / "v/errors.parquet")
    for m in ("geodesic", "normal", "theta", "phi", "gamma"):
        np.testing.assert_allclose(s[f"{m}_arcsec"], v[f"{m}_arcsec"], rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(s[f"crb_{m}_arcsec"], v[f"crb_{m}_arcsec"])


def test_score_default_folder_never_overwrites(copy, tmp_path):
    pred = _write(tmp_path / "mine.csv", _quat_rows(true_rotations(copy)))
    for k in (1, 2):
        res = cli("score", copy, pred, "--no-bound")
        assert res.returncode == 0, res.stderr
        assert (copy / f"reports/mine-{k}/report.md").is_file()
        assert f"reports/mine-{k}/report.md" in res.stdout
    errors = pd.read_parquet(copy / "reports/mine-1/errors.parquet")
    assert float(errors["geodesic_arcsec"].max()) < EXACT_ARCSEC
    res = cli("validate", copy, "--no-bound")  # the reports do not disturb the integrity check
    assert res.returncode == 0, res.stderr


def test_score_failed_rows_exit_1(dataset, tmp_path):
    rows = _quat_rows(true_rotations(dataset))
    rows[2] = {"sample_index": 2, "qw": None, "qx": None, "qy": None, "qz": None,
               "error": "no polygon found"}
    for r in rows[:2]:
        r["error"] = ""
    pred = _write(tmp_path / "fails.jsonl", rows)
    res = cli("score", dataset, pred, "--out", tmp_path / "a", "--no-bound")
    assert res.returncode == 1 and "sample 2 (images/000002.png): no polygon found" in res.stdout
    res = cli("score", dataset, pred, "--out", tmp_path / "b", "--no-bound", "--allow-failures")
    assert res.returncode == 0


BAD_FILES = {
    "missing id": (lambda q: q[:2], "csv", "1 sample(s) have no prediction: 2"),
    "duplicate id": (lambda q: [*q, q[0]], "csv", "sample 0 appears twice"),
    "unknown id": (lambda q: [*q[:2], {**q[2], "sample_index": 7}], "csv", "no sample 7"),
    "unknown column": (lambda q: [{**r, "time_s": 1.0} for r in q], "csv",
                       "unknown column(s) time_s"),
    "NaN value": (lambda q: [*q[:2], {**q[2], "qx": float("nan")}], "jsonl_nan",
                  "qw/qx/qy/qz is not finite"),
    "infinite value": (lambda q: [*q[:2], {**q[2], "qx": float("inf")}], "parquet",
                       "is not finite"),
    "non-unit quaternion": (lambda q: [*q[:2], {**q[2], "qw": q[2]["qw"] * 1.1}], "csv",
                            "norm is"),
    "no id column": (lambda q: [{k: v for k, v in r.items() if k != "sample_index"} for r in q],
                     "csv", "exactly one sample-id column"),
    "two pose forms": (lambda q: [{**r, "phi_deg": 0.0, "theta_deg": 0.0, "gamma_deg": 0.0}
                                  for r in q], "csv", "exactly one pose"),
    "incomplete quaternion": (lambda q: [{k: v for k, v in r.items() if k != "qz"} for r in q],
                              "csv", "lacks column(s) qz"),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_score_refuses_a_bad_predictions_file(copy, tmp_path, case):
    change, kind, fragment = BAD_FILES[case]
    rows = change(_quat_rows(true_rotations(copy)))
    if kind == "jsonl_nan":  # JSON lines with a bare NaN, as Python's json writes it
        pred = tmp_path / "bad.jsonl"
        pred.write_text("".join(json.dumps(r) + "\n" for r in rows))
    else:
        pred = _write(tmp_path / f"bad.{kind}", rows)
    one_line_error(cli("score", copy, pred), 2, fragment)
    assert not (copy / "reports").exists()


@pytest.mark.parametrize("matrix, fragment", [
    (np.diag([1.0, 1.0, -1.0]), "a reflection"),
    (np.diag([1.0, 1.0, 1.01]), "not orthonormal"),
])
def test_score_refuses_a_matrix_that_is_no_rotation(copy, tmp_path, matrix, fragment):
    rows = [{"sample_index": i, **{f"r{a}{b}": (matrix if i == 1 else R)[a, b]
                                   for a in range(3) for b in range(3)}}
            for i, R in enumerate(true_rotations(copy))]
    one_line_error(cli("score", copy, _write(tmp_path / "m.csv", rows)), 2, fragment)
    assert not (copy / "reports").exists()


def test_score_refuses_unknown_format_and_missing_file(dataset, tmp_path):
    one_line_error(cli("score", dataset, tmp_path / "p.xlsx"), 2, "unknown predictions format")
    one_line_error(cli("score", dataset, tmp_path / "p.csv"), 2, "no such file")


def test_report_has_a_contact_sheet_of_the_previews(dataset, tmp_path):
    import cv2

    out = tmp_path / "sheet"
    res = cli("validate", dataset, "--out", out, "--no-bound")
    assert res.returncode == 0, res.stderr
    assert "![contact sheet](contact_sheet.png)" in (out / "report.md").read_text()
    sheet = cv2.imread(str(out / "contact_sheet.png"), cv2.IMREAD_UNCHANGED)
    # Three samples tile a 2 x 2 sheet of 256-px tiles (cornersim.preview.TILE_PX), 8-bit.
    assert sheet is not None and sheet.dtype == np.uint8
    assert sheet.shape[:2] == (512, 512)


@pytest.mark.slow  # ~25 s: the whole-polygon fit through the optics solves each sample
def test_validate_bound_goes_through_the_labels_optics(tmp_path):
    """A diffraction-limited dataset: validate's bound is taken through the label's optics
    (the default suite checks the same in-process: tests/test_dataset_optics.py)."""
    from cornersim.bounds import label_bound, lit_level
    from cornersim.io import read_exr

    config = (CONFIG.replace("samples = 3", "samples = 2").replace("l_mm = 3.0", "l_mm = 2.0")
              .replace("_px = 128", "_px = 80")
              .replace('model = "ideal"', 'model = "diffraction"\ndefocus = false'))
    ds = make_dataset(tmp_path / "diffr", config)
    out = tmp_path / "rep"
    res = cli("validate", ds, "--out", out)
    assert res.returncode == 0, res.stderr
    assert "through the label's optics" in (out / "report.md").read_text()
    errors = pd.read_parquet(out / "errors.parquet")
    for i, row in errors.iterrows():
        label = json.loads((ds / f"labels/{i:06d}.json").read_text())
        assert label["optics"]["model"] == "diffraction"
        level = lit_level(read_exr(ds / f"linear/{i:06d}.exr"))
        box = label_bound({k: v for k, v in label.items() if k != "optics"}, level)
        box_arcsec = np.rad2deg(box["sigma"]["geodesic"]) * 3600
        # NA 0.0087 at 0.06 mm: lambda / (NA p) = 1.2, the edge spread (sigma ~ 0.28 px, with
        # the Airy pattern's long tails) loses information, so the bound is above the box
        # pixels' one (tests/test_crb_optics.py: by 14 % already at lambda / (NA p) = 0.2),
        # yet below the 2.35 times of the same stop at 0.02 mm, a 3 times wider blur in pixels.
        ratio = row["crb_geodesic_arcsec"] / box_arcsec  # measured 1.47, 1.56
        assert 1.2 < ratio < 2.35, (row["crb_geodesic_arcsec"], box_arcsec)


@pytest.mark.slow  # ~12 s: two renders of a round cut, the outline fit, the region's bound
def test_validate_scores_a_round_cut_on_what_it_measures(tmp_path):
    """A round cut's roll is not observable: the solver reports no rotation and the bound
    (solver.crb_cut) none for gamma; the report scores phi, theta and the normal."""
    config = (CONFIG.replace("samples = 3", "samples = 2")
              .replace("l_mm = 3.0", 'l_mm = 3.0\ncut = "round"\ndiameter_mm = 4.0'))
    ds = make_dataset(tmp_path / "round", config)
    out = tmp_path / "rep"
    res = cli("validate", ds, "--out", out)
    assert res.returncode == 0, res.stderr
    text = (out / "report.md").read_text()
    assert "solver.crb_cut" in text and "cut round" in text
    errors = pd.read_parquet(out / "errors.parquet")
    assert list(errors["bound_model"]) == ["region"] * 2
    for m in ("normal", "theta", "phi"):
        assert errors[f"{m}_arcsec"].notna().all() and (errors[f"crb_{m}_arcsec"] > 0).all()
    for m in ("geodesic", "gamma"):
        assert errors[f"{m}_arcsec"].isna().all() and errors[f"crb_{m}_arcsec"].isna().all()
    # The solver's own phi and theta sigmas and the bound describe the same image's noise:
    # they agree within a factor 1.5 (measured 1.08 to 1.11 on this dataset).
    for k in ("phi", "theta"):
        ratio = errors[f"sigma_{k}_arcsec"] / errors[f"crb_{k}_arcsec"]
        assert ((ratio > 1 / 1.5) & (ratio < 1.5)).all(), ratio
