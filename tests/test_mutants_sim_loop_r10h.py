"""sim/loop.py's simulate after round ten's change to its end (stops.held_whole): what the rerun of its mutants
found untested by the fast tests: the wall time, the progress bar, the notes of an interrupted and of a diverged
run, and a stop caught before the run began (a file of its own: mutmut 3.10 retries every verdict of the
functions an edited test file covered)."""

from __future__ import annotations

import signal
import time

import pytest

from gmt_mpc import config, stops
from gmt_mpc.sim import loop
from gmt_mpc.sim.loop import simulate


def _one_second():
    return config.load("paper-nominal", ["duration_s=1"])


def test_the_wall_time_is_the_runs_own():
    before = time.perf_counter()
    res = simulate(_one_second(), progress=False, engine="python")
    elapsed = time.perf_counter() - before
    assert 0.0 < res.sim_wall_s <= elapsed


def test_a_progress_bar_asked_for_counts_the_guidance_steps_and_is_closed(monkeypatch, capsys):
    """progress=True shows a bar of 10 guidance steps (1 s at 10 Hz) on stderr, even when stderr is not a
    terminal (as here), and the run closes it."""
    bars = []
    real = loop._progress_bar
    monkeypatch.setattr(loop, "_progress_bar", lambda total, progress: bars.append(real(total, progress)) or bars[-1])
    simulate(_one_second(), progress=True, engine="python")
    err = capsys.readouterr().err
    assert "simulating" in err and "/10" in err
    assert len(bars) == 1 and bars[0] is not None and bars[0].total == 10
    assert bars[0].disable  # tqdm's close() sets it


def test_an_interrupted_run_says_when_in_its_notes(monkeypatch):
    """A stop after 4 guidance periods (of 10 control steps at 100 Hz): "interrupted at t = 0.40 s"."""

    def four_periods_then_a_stop(scenario, guid, engine, exo, x0, logs, outcome, bar):
        outcome.periods = 4
        raise KeyboardInterrupt

    monkeypatch.setattr(loop, "_run_python", four_periods_then_a_stop)
    res = simulate(_one_second(), progress=False, engine="python")
    assert res.interrupted and res.steps == 40
    assert res.notes == ["interrupted at t = 0.40 s; logs kept up to there"]


def test_an_error_after_a_stop_caught_before_the_run_is_raised(monkeypatch):
    """A stop that the caller caught and went on from (stops_received() was 1 when the run began) does not
    make this run's error a stop: the error is raised, not turned into an interrupted result."""

    def failing(*_args):
        raise RuntimeError("a failure of the run's own")

    monkeypatch.setattr(loop, "_run_python", failing)
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with stops.stopping_on_signals():
            with pytest.raises(KeyboardInterrupt):
                signal.raise_signal(signal.SIGINT)
            assert stops.stops_received() == 1
            with pytest.raises(RuntimeError, match="a failure of the run's own"):
                simulate(_one_second(), progress=False, engine="python")
    finally:
        signal.signal(signal.SIGINT, old)


def test_a_diverged_run_names_every_vehicle_and_the_time_in_its_notes():
    """paper-literal (Table 2's gains as printed) diverges at 0.30 s for both vehicles (docs/paper-notes.md)."""
    res = simulate("paper-literal", progress=False, engine="python")
    assert res.diverged_at_s == pytest.approx(0.3) and res.diverged_vehicle == "proposed"
    assert res.notes == ["proposed, fixed-altitude diverged at t = 0.30 s; the run stopped there"]
