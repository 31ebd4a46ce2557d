"""sim/loop.py's simulate: what sim-loop's round-ten survivors (part A) found untested: the rule check reused
across a sweep worker's seeds, the memory check of a streamed run, and the note of a log stride of 2 (a file of its
own: mutmut 3.10 retries every verdict of the functions an edited test file covered). The Ctrl-C that lands
just before the logs' closing holds signals, which this reading found, is tests/test_held_whole.py's."""

from dataclasses import replace

import pytest

from gmt_mpc import build, config, memory
from gmt_mpc.errors import ConfigError
from gmt_mpc.sim.loop import simulate


def test_a_sweep_workers_runs_check_the_rules_once_per_scenario(monkeypatch):
    """A sweep worker calls simulate once per seed of one scenario: the rules (build._check) are checked on the
    first run only (check(reuse=True): 8 % of a compiled paper run each time otherwise), and every run still
    flies its own seed."""
    sc = config.load("paper-nominal", ["duration_s=0.5"])
    monkeypatch.setattr(build, "_PASSED", set())  # nothing passed yet in this process
    checked = []
    real = build._check
    monkeypatch.setattr(build, "_check", lambda s, logs: (checked.append(s.seed), real(s, logs)))
    for seed in (3, 4, 3):
        res = simulate(replace(sc, seed=seed), progress=False, engine="python")
        assert res.scenario.seed == seed and res.steps == 50
    assert checked == [3]


def test_a_streamed_run_is_checked_without_guidance_rows_in_memory(tmp_path, monkeypatch):
    """With --stream the guidance rows go to files only (RunLogs keeps none), and simulate's memory check counts
    them so: a machine with room for the run without its in-memory guidance rows, not with them, runs the
    streamed run and refuses the same run kept in memory, naming duration_s.

    By hand (memory's docstring: the logs twice over, 8 B a float): 5 s at 10 Hz guidance is 50 periods; the
    guidance rows of the two vehicles are 2 * 8 * 50 * 2 * 32 = 51,200 B; the whole in-memory log is
    2 * 8 * (500 * (2 * 23 + 40) + 50 * 2 * 32) = 739,200 B, about 739 kB."""
    sc = config.load("paper-nominal", ["duration_s=5"])
    full = sum(b for b, _ in memory.estimate(sc).values())
    assert memory.estimate(sc)["duration_s"][0] == 739_200
    assert sum(b for b, _ in memory.estimate(sc, memory.Logs(1, True)).values()) == full - 51_200
    monkeypatch.setattr(memory, "available", lambda: full - 25_600)
    res = simulate(sc, progress=False, stream=tmp_path / "logs")
    assert res.steps == 500 and res.notes == [] and sorted(res.streamed) == [
        "control.fixed-altitude", "control.proposed", "guidance.fixed-altitude", "guidance.proposed"]
    with pytest.raises(ConfigError, match=r"^duration_s \(5\.0\): the logs of 500 control steps at rates\.control_hz "
                                          r"\(100\) need about 739 kB of memory"):
        simulate(sc, progress=False)


@pytest.mark.parametrize("stream", [False, True])
def test_a_log_stride_of_two_is_said_in_the_notes(stream, tmp_path):
    """log_rate_hz = 50 on a 100 Hz control loop keeps every 2nd control step (50 of 1 s's 100), and the notes
    say the control-rate figures are over those, and where the full-rate series is when streamed."""
    res = simulate(config.load("paper-nominal", ["duration_s=1"]), progress=False, log_rate_hz=50.0,
                   stream=tmp_path / "logs" if stream else None)
    assert res.log_stride == 2 and res.vehicles["proposed"].control.shape[0] == 50
    assert res.notes == ["the control-rate figures are over 1 in 2 control steps (50 Hz, --log-rate), not every step"
                         + ("; the full-rate series is in control.<vehicle>.npy" if stream else "")]
