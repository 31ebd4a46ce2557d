"""timeseries.csv written in blocks: the same file as one block, never a full-length table in memory, and the
partial-file rules of docs/reliability.md (an interrupted run's CSV holds the periods done; a stop while the
CSV is written leaves no partial CSV and a summary that does not list it)."""

import json
import os

import pandas as pd
import pytest

from gmt_mpc import config, output
from gmt_mpc.qp.problem import QPStatus
from gmt_mpc.sim.loop import simulate


@pytest.fixture(scope="module")
def run():
    return simulate(config.load("paper-nominal", ["duration_s=3.0", "seed=2"]), progress=False)


def test_blocks_give_the_same_file_as_one_block(run, tmp_path):
    whole, blocks = tmp_path / "whole.csv", tmp_path / "blocks.csv"
    n_g = -(-run.steps // run.scenario.rates.steps_per_guidance)
    output.write_csv(run, whole, block=n_g + 1)
    output.write_csv(run, blocks, block=7)  # 30 guidance steps: 4 full blocks and a short one
    assert whole.read_bytes() == blocks.read_bytes()
    table = pd.read_csv(blocks)
    cols, ref = output.guidance_table(run)
    assert list(table.columns) == cols and len(table) == n_g == ref.shape[0]
    statuses = {s.value for s in QPStatus}
    assert set(table["proposed.qp_status"]) <= statuses and set(table["fixed-altitude.qp_status_x"]) <= statuses


def test_no_block_is_longer_than_asked(run, tmp_path, monkeypatch):
    sizes = []
    real = output.guidance_table

    def recording(result, start=0, stop=None):
        cols, table = real(result, start, stop)
        sizes.append(table.shape[0])
        return cols, table

    monkeypatch.setattr(output, "guidance_table", recording)
    output.write_csv(run, tmp_path / "t.csv", block=8)
    assert sizes == [8, 8, 8, 6]


def test_an_interrupted_run_writes_the_periods_done(tmp_path, monkeypatch):
    import gmt_mpc.sim.loop as loop

    class Stop:  # a progress bar that is Ctrl-C'd at its second update (the Python engine's: every 25 periods)
        n = 0

        def update(self, k):
            if self.n:
                raise KeyboardInterrupt
            self.n += k

        def close(self):
            pass

    monkeypatch.setattr(loop, "_progress_bar", lambda total, progress: Stop())
    res = simulate(config.load("paper-nominal", ["duration_s=10.0"]), engine="python")
    assert res.interrupted
    output.write_csv(res, tmp_path / "t.csv", block=5)
    table = pd.read_csv(tmp_path / "t.csv")
    n_done = -(-res.steps // res.scenario.rates.steps_per_guidance)
    assert 25 <= len(table) == n_done < 100  # the periods done, each a whole row
    assert table["t"].is_monotonic_increasing and not table.isna().any().any()


def test_a_stop_while_the_csv_is_written_leaves_no_partial_csv(run, tmp_path, monkeypatch):
    real = output.guidance_table
    calls = []

    def interrupted(result, start=0, stop=None):
        calls.append(start)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(result, start, stop)

    monkeypatch.setattr(output, "CSV_BLOCK", 8)
    monkeypatch.setattr(output, "guidance_table", interrupted)
    with pytest.raises(KeyboardInterrupt):
        output.write_run(run, tmp_path, plots=False)
    assert sorted(os.listdir(tmp_path)) == ["scenario.toml", "summary.json"]  # no CSV, no temporary file
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["files"] == ["scenario.toml"] and "interrupted while writing" in summary["notes"][-1]
