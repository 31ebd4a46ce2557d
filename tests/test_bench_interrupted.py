"""A closed-loop benchmark whose run a stop cut short stops (a reviewer's finding, round nine: each Ctrl-C
ended only the current backend's run, and the bench tabled the cut-short runs as whole ones, exit 0)."""

import pytest

from gmt_mpc.bench import closed_loop


class _Cut:
    interrupted = True


@pytest.mark.parametrize("bench", [closed_loop.closed_loop_benchmark, closed_loop.nmpc_closed_loop_benchmark])
def test_a_cut_short_run_stops_the_benchmark(monkeypatch, bench):
    runs = []
    monkeypatch.setattr(closed_loop, "simulate", lambda sc, progress: runs.append(sc) or _Cut())
    with pytest.raises(KeyboardInterrupt):
        bench("paper-nominal", ["exact", "osqp"] if bench is closed_loop.closed_loop_benchmark else ["ipopt"])
    assert len(runs) == 1  # the next backend is not flown


def test_a_whole_run_is_tabled():
    table = closed_loop.closed_loop_benchmark("paper-nominal", ["exact"], ["duration_s=2"])
    assert set(table) == {"exact"} and table["exact"]["wall_s"] > 0
