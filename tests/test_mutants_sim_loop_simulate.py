"""sim/loop.py's simulate: what the second part of sim-loop's round-seven sample found untested (a file of its
own: mutmut 3.10 retries every verdict of the functions an edited test file covered, so a test file is not
edited once its tests have run under mutmut)."""

import pytest

from gmt_mpc import config
from gmt_mpc.sim.loop import simulate


def test_simulate_checks_memory_for_the_logs_as_the_run_keeps_them(tmp_path, monkeypatch):
    """A machine with room for a run's logs thinned and streamed, not for all of them in memory: simulate with
    --stream and --log-rate runs (the check counts the logs it keeps); without them it is refused, naming
    duration_s (memory.estimate's two totals, the machine's memory set between them)."""
    from gmt_mpc import memory
    from gmt_mpc.errors import ConfigError

    sc = config.load("paper-nominal", ["duration_s=20"])
    full = sum(b for b, _ in memory.estimate(sc).values())
    kept = sum(b for b, _ in memory.estimate(sc, memory.Logs(stride=100, streamed=True)).values())
    assert kept < full / 2
    monkeypatch.setattr(memory, "available", lambda: (kept + full) / 2)
    res = simulate(sc, progress=False, log_rate_hz=1.0, stream=tmp_path / "logs")
    assert res.log_stride == 100 and res.notes == [
        "the control-rate figures are over 1 in 100 control steps (1 Hz, --log-rate), not every step; the "
        "full-rate series is in control.<vehicle>.npy"]
    with pytest.raises(ConfigError, match=r"^duration_s \(20\.0\): the logs of 2e\+03 control steps"):
        simulate(sc, progress=False)


def test_a_thinned_run_in_memory_says_so_without_pointing_at_files():
    res = simulate(config.load("paper-nominal", ["duration_s=1"]), progress=False, log_rate_hz=10.0)
    assert res.notes == ["the control-rate figures are over 1 in 10 control steps (10 Hz, --log-rate), not every "
                         "step"]


def test_the_progress_bar_leaves_no_line_behind():
    from gmt_mpc.sim.loop import _progress_bar

    bar = _progress_bar(10, True)
    assert bar is not None and bar.leave is False and bar.total == 10
    bar.close()
