"""Atomic writes leave a whole file or none."""

import pytest

from cornersim.atomic import TEMP_PREFIX, atomic_path, remove_temporaries
from cornersim.errors import CornersimError
from cornersim.io import write_json


def test_failed_write_leaves_nothing(tmp_path):
    target = tmp_path / "out.json"
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("crash mid-write")
    assert list(tmp_path.iterdir()) == []


def test_success_and_sorted_json(tmp_path):
    write_json(tmp_path / "a.json", {"b": 1, "a": 2})
    assert (tmp_path / "a.json").read_text() == '{\n  "a": 2,\n  "b": 1\n}\n'
    assert not list(tmp_path.glob(f"{TEMP_PREFIX}*"))


def test_unwritable_folder(tmp_path):
    with pytest.raises(CornersimError, match="cannot write"):
        write_json(tmp_path / "missing" / "a.json", {})


def test_remove_temporaries(tmp_path):
    (tmp_path / f"{TEMP_PREFIX}abc.png").write_bytes(b"x")
    (tmp_path / "keep.png").write_bytes(b"x")
    assert remove_temporaries(tmp_path) == 1
    assert [p.name for p in tmp_path.iterdir()] == ["keep.png"]


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_files_honour_the_umask(tmp_path, umask):
    """A written file has mode 0o666 less the umask, like ``open(path, "w")`` gives."""
    import os
    import stat

    old = os.umask(umask)
    try:
        write_json(tmp_path / "a.json", {})
        (tmp_path / "plain.txt").write_text("x")
    finally:
        os.umask(old)
    mode = stat.S_IMODE((tmp_path / "a.json").stat().st_mode)
    assert mode == 0o666 & ~umask == stat.S_IMODE((tmp_path / "plain.txt").stat().st_mode)
