"""A run folder's lock is never kept by a claim that did not succeed (a helper's finding, round seven): a
Ctrl-C while ``force`` deletes the previous result, or while the folder's writability is probed, left the
lock held until the process ended (a notebook's kernel: the folder then seemed "written by another run").
A file that cannot be deleted is a one-line OutputError, not a raw OSError."""

import os
import re
import tempfile
from pathlib import Path

import pytest

from gmt_mpc import config, output
from gmt_mpc.errors import OutputError


@pytest.fixture
def scenario():
    return config.load("paper-nominal", ["seed=7"])


def _previous_result(folder: Path) -> None:
    folder.mkdir()
    for name in ("summary.json", "scenario.toml", "timeseries.csv"):
        (folder / name).write_text("old")


def _claims_again(folder: Path, scenario) -> None:
    """The folder can be claimed again, by name, with force (which refuses a folder another claim holds)."""
    with output.run_folder(folder, scenario, force=True) as held:
        assert held.path == folder and held.note is None
        assert os.listdir(folder) == []


def test_ctrl_c_while_force_deletes_releases_the_lock(tmp_path, monkeypatch, scenario):
    folder = tmp_path / "run"
    _previous_result(folder)
    unlink = Path.unlink
    deleted: list[str] = []

    def interrupted(self, *args, **kwargs):
        if deleted:
            raise KeyboardInterrupt
        deleted.append(self.name)
        unlink(self, *args, **kwargs)

    monkeypatch.setattr(Path, "unlink", interrupted)
    with pytest.raises(KeyboardInterrupt):
        output.run_folder(folder, scenario, force=True)
    assert deleted == ["summary.json"]  # summary first: what is left is never described as a whole result
    assert sorted(os.listdir(folder)) == ["scenario.toml", "timeseries.csv"]
    monkeypatch.setattr(Path, "unlink", unlink)
    _claims_again(folder, scenario)


def test_ctrl_c_during_the_probe_releases_the_lock_and_removes_the_new_folder(tmp_path, monkeypatch, scenario):
    folder = tmp_path / "new"

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(tempfile, "TemporaryFile", interrupted)
        with pytest.raises(KeyboardInterrupt):
            output.run_folder(folder, scenario)
    assert not folder.exists()  # it was made for this claim, and left empty
    _previous_result(folder)
    _claims_again(folder, scenario)


def test_a_file_that_cannot_be_deleted_is_one_line_and_releases_the_lock(tmp_path, monkeypatch, scenario):
    folder = tmp_path / "run"
    _previous_result(folder)
    unlink = Path.unlink

    def refused(self, *args, **kwargs):
        if self.name == "timeseries.csv":
            raise PermissionError(13, "Permission denied")
        unlink(self, *args, **kwargs)

    with monkeypatch.context() as m:
        m.setattr(Path, "unlink", refused)
        with pytest.raises(OutputError) as info:
            output.run_folder(folder, scenario, force=True)
    assert str(info.value) == f"out {str(folder)!r}: 'timeseries.csv' could not be deleted: Permission denied"
    assert sorted(os.listdir(folder)) == ["timeseries.csv"]  # summary.json first, then scenario.toml
    _claims_again(folder, scenario)


def test_a_foreign_file_still_refuses_force_and_releases_the_lock(tmp_path, scenario):
    folder = tmp_path / "run"
    _previous_result(folder)
    (folder / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match=re.escape("holds 'notes.txt', which is not a run's file")):
        output.run_folder(folder, scenario, force=True)
    assert len(os.listdir(folder)) == 4  # nothing deleted
    (folder / "notes.txt").unlink()
    _claims_again(folder, scenario)


def test_the_cli_says_which_file_could_not_be_deleted(tmp_path, monkeypatch, capsys):
    """Through ``gmt-mpc run --force``: exit 3 (results not written) and the one line, no traceback."""
    from gmt_mpc import cli

    folder = tmp_path / "run"
    _previous_result(folder)
    unlink = Path.unlink

    def refused(self, *args, **kwargs):
        if self.name == "scenario.toml":
            raise PermissionError(13, "Permission denied")
        unlink(self, *args, **kwargs)

    monkeypatch.setattr(Path, "unlink", refused)
    code = cli.main(["run", "paper-nominal", "--out", str(folder), "--force", "--no-plots", "--quiet",
                     "--set", "duration_s=1"])
    err = capsys.readouterr().err
    assert code == 3, err
    assert err.strip().splitlines()[-1].endswith(f"out {str(folder)!r}: 'scenario.toml' could not be deleted: "
                                                 "Permission denied")
    assert "Traceback" not in err
