"""Write failures are one line with their real reason, and leave nothing behind (issue 13,
items 12 and 19): a full disk (a real, tiny tmpfs; skipped where mounting is not allowed) and
an output path below a regular file."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cornersim.errors import CornersimError
from cornersim.io import write_exr, write_image

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# The geometric image (--optics ideal): the file sizes below are the ideal image's.
POSE = ("--phi", "10", "--theta", "20", "--gamma", "0", "--optics", "ideal")


def _render(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cornersim", "render", *POSE, *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)


@contextlib.contextmanager
def _tiny_disk(tmp_path: Path, size: str):
    """A tmpfs of ``size`` mounted on a folder of ``tmp_path`` (skips if not permitted)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=True)


def _one_line(r: subprocess.CompletedProcess) -> str:
    assert r.returncode == 2, (r.returncode, r.stderr[-800:])
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr[-800:]
    return lines[0]


def test_full_disk_exr_is_one_line_and_leaves_nothing(tmp_path):
    # Was: an OpenEXR RuntimeError traceback.
    with _tiny_disk(tmp_path, "16k") as disk:
        line = _one_line(_render("--width", "512", "--height", "512",
                                 "--out", str(disk / "x.exr")))
        assert line.endswith("cannot write " + str(disk / "x.exr") + ": No space left on device")
        assert os.listdir(disk) == []


def test_full_disk_after_the_png_removes_the_png(tmp_path):
    # 1024^2: the noisy 12-bit sensor PNG (1.07 MB) fits in 1200 kB, the EXR after it
    # (1.48 MB) does not. Was: the PNG stayed behind.
    with _tiny_disk(tmp_path, "1200k") as disk:
        line = _one_line(_render("--width", "1024", "--height", "1024", "--sensor", "default",
                                 "--out", str(disk / "x.exr")))
        assert "x.exr: No space left on device" in line
        assert os.listdir(disk) == []


def test_full_disk_image_names_the_reason_not_the_encoder(tmp_path):
    # Was: "the .png encoder failed".
    img = np.random.default_rng(np.random.SeedSequence(3)).integers(0, 4096, (256, 256))
    with _tiny_disk(tmp_path, "16k") as disk:
        with pytest.raises(CornersimError, match="x.png: No space left on device$"):
            write_image(disk / "x.png", img.astype(np.uint16))
        with pytest.raises(CornersimError, match="x.exr: No space left on device$"):
            write_exr(disk / "x.exr", img.astype(np.float32))
        assert os.listdir(disk) == []


def test_output_below_a_regular_file_says_so(tmp_path):
    # Was: "output directory ... does not exist".
    (tmp_path / "afile").write_text("")
    line = _one_line(_render("--width", "32", "--height", "32",
                             "--out", str(tmp_path / "afile" / "sub" / "x.exr")))
    assert f"{tmp_path / 'afile'} is a file, not a directory" in line
    with pytest.raises(CornersimError, match="is a file, not a directory"):
        write_image(tmp_path / "afile" / "x.png", np.zeros((4, 4), np.uint8))


def test_images_encode_to_the_same_bytes_as_before(tmp_path):
    # write_image encodes in memory now (cv2.imencode); the files must stay the bytes that
    # cv2.imwrite gave, or datasets would change.
    import cv2

    rng = np.random.default_rng(np.random.SeedSequence(4))
    for suffix, dtype in ((".png", np.uint8), (".png", np.uint16), (".tif", np.uint16),
                          (".tiff", np.float32)):
        img = (rng.random((37, 53)) * 200).astype(dtype)
        ours, ref = tmp_path / f"a{suffix}", tmp_path / f"b{suffix}"
        write_image(ours, img)
        assert cv2.imwrite(str(ref), img)
        assert ours.read_bytes() == ref.read_bytes(), suffix
