"""Ctrl-C (a real SIGINT) at the moments a streamed run writes its files: the files stay whole prefixes of
the run, the same length for every vehicle, and the summary says the run was interrupted; a Ctrl-C while the
compiled engine is built, before any file exists, leaves nothing."""

from __future__ import annotations

import json
import signal

import numpy as np
import pytest

from gmt_mpc import cli
from gmt_mpc.sim import compiled, record

RUN = ["run", "paper-nominal", "--stream", "--set", "duration_s=300", "--no-plots", "--quiet"]


def _full(tmp_path):
    assert cli.main([*RUN, "--out", str(tmp_path / "full")]) == 0
    return tmp_path / "full"


def _signal_on(monkeypatch, cls, name, at, before=True):
    """A SIGINT at the ``at``-th call of ``cls.name``, before or after the call's own work."""
    original, count = getattr(cls, name), [0]

    def hooked(self, *args):
        count[0] += 1
        if before and count[0] == at:
            signal.raise_signal(signal.SIGINT)
        out = original(self, *args)
        if not before and count[0] == at:
            signal.raise_signal(signal.SIGINT)
        return out

    monkeypatch.setattr(cls, name, hooked)


@pytest.mark.parametrize("where", ["mid-flush", "after-appends", "close"])
def test_a_signal_while_the_files_are_written_leaves_whole_prefixes(where, tmp_path, monkeypatch):
    full = _full(tmp_path)
    if where == "mid-flush":  # the first vehicle's files have the window, the second's not yet
        _signal_on(monkeypatch, record.ChunkedNpy, "append", 3)
    elif where == "after-appends":  # every file has the window, the window has not moved on
        _signal_on(monkeypatch, record.ChunkedNpy, "append", 4, before=False)
    else:
        _signal_on(monkeypatch, record.RunLogs, "close", 1)
    out = tmp_path / "part"
    assert cli.main([*RUN, "--out", str(out)]) == 130
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True
    rows = {}
    for kind in ("control", "guidance"):
        for v in ("proposed", "fixed-altitude"):
            part, whole = np.load(out / f"{kind}.{v}.npy"), np.load(full / f"{kind}.{v}.npy")
            rows.setdefault(kind, set()).add(part.shape[0])
            assert 0 < part.shape[0] <= whole.shape[0]
            same = part if kind == "control" else np.delete(part, record.GUIDANCE_COLUMNS.index("qp_us"), 1)
            want = whole[:part.shape[0]]
            want = want if kind == "control" else np.delete(want, record.GUIDANCE_COLUMNS.index("qp_us"), 1)
            np.testing.assert_array_equal(same, want, err_msg=f"{kind}.{v}")  # a prefix: no window twice
    assert len(rows["control"]) == len(rows["guidance"]) == 1  # every vehicle the same length


def test_a_signal_while_the_engine_is_built_writes_nothing(tmp_path, monkeypatch, capsys):
    real = compiled.engine

    def interrupted(scenario):
        signal.raise_signal(signal.SIGINT)
        return real(scenario)

    monkeypatch.setattr(compiled, "engine", interrupted)
    out = tmp_path / "part"
    assert cli.main([*RUN, "--out", str(out)]) == 130
    assert "nothing written" in capsys.readouterr().err
    assert not out.exists() or not any(out.iterdir())


def test_a_signal_before_the_first_period_is_done_gives_an_empty_partial_result(tmp_path, capsys):
    """Stopped at its first chunk: no period done, the summary says so (it had been an IndexError from the
    target's rows at no step), exit 130."""
    with pytest.MonkeyPatch.context() as mp:
        _signal_on(mp, compiled._Call, "__call__", 1)
        out = tmp_path / "part"
        assert cli.main([*RUN, "--out", str(out)]) == 130
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True
    assert any("interrupted at t = 0.00 s" in note for note in summary["notes"])
    assert summary["vehicles"]["proposed"]["fov_retention"] is None  # no step to count
    assert "Error" not in capsys.readouterr().err
