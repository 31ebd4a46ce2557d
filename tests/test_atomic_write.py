"""Atomic writing (gmt_mpc/output.py): a write that fails midway leaves the old file and no temporary file."""

import json
import os
import stat

import pytest

from gmt_mpc import output


class BoomError(RuntimeError):
    pass


def failing_write(text):
    """A writer that writes part of the file, then fails (a full disk, a bug, Ctrl-C)."""
    def write(path):
        path.write_text(text[: len(text) // 2])
        raise BoomError("disk full")
    return write


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "summary.json"
    output.write_text(path, "old\n")
    with pytest.raises(BoomError):
        output.atomic_write(path, failing_write("new content that never lands\n"))
    assert path.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_a_failed_first_write_leaves_nothing(tmp_path):
    path = tmp_path / "sub" / "timeseries.csv"
    with pytest.raises(BoomError):
        output.atomic_write(path, failing_write("a,b\n1,2\n"))
    assert not path.exists()
    assert list(path.parent.iterdir()) == []  # the folder is made, and holds no temporary


def test_the_file_appears_only_complete(tmp_path):
    """While the writer runs, the target still holds the old content; the new one is written elsewhere."""
    path = tmp_path / "scenario.toml"
    output.write_text(path, "old")
    seen = {}

    def write(tmp):
        tmp.write_text("new")
        seen["target during write"] = path.read_text()
        seen["tmp"] = tmp
    output.atomic_write(path, write)
    assert seen["target during write"] == "old"
    assert seen["tmp"].parent == path.parent and seen["tmp"] != path  # same folder: the rename is atomic
    assert path.read_text() == "new" and not seen["tmp"].exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scenario.toml"]


def test_written_files_are_ordinary_readable_files(tmp_path):
    path = tmp_path / "a.txt"
    output.write_text(path, "héllo\n")
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o644
    assert path.read_bytes() == "héllo\n".encode()


def test_json_with_nan_is_refused_and_the_old_file_kept(tmp_path):
    path = tmp_path / "summary.json"
    output.write_json(path, {"a": 1.5, "b": [1, None]})
    assert path.read_text() == '{\n  "a": 1.5,\n  "b": [\n    1,\n    null\n  ]\n}\n'
    with pytest.raises(ValueError):
        output.write_json(path, {"a": float("nan")})
    assert json.loads(path.read_text()) == {"a": 1.5, "b": [1, None]}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]
