"""A stop that lands as a run's logs are being closed (round ten: a reader of sim-loop's survivors found it).

``simulate`` closes its logs under :func:`gmt_mpc.stops.deferred_signals`. A SIGINT that landed in the few
bytecodes before the signals were held raised KeyboardInterrupt there: ``simulate`` returned a result marked
interrupted but with no vehicle logs, and the streamed files never got their last window (0 rows of a 1 s
run). :func:`gmt_mpc.stops.held_whole` now runs the closing again in that case. The handlers of
``deferred_signals`` and ``stopping_on_signals`` are restored when a stop lands while they are installed.
"""

from __future__ import annotations

import contextlib
import signal

import numpy as np
import pytest

from gmt_mpc import config, metrics, stops
from gmt_mpc.sim.loop import simulate


@pytest.fixture
def python_handler():
    """Python's default SIGINT handler, whatever this process inherited (a background job ignores SIGINT)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


@pytest.fixture
def signal_before_the_first_hold(monkeypatch):
    """The first ``deferred_signals`` block entered gets a SIGINT just before it holds the signals; the
    number of blocks entered is counted."""
    real, entered = stops.deferred_signals, []

    @contextlib.contextmanager
    def signalled_first():
        entered.append(1)
        if len(entered) == 1:
            signal.raise_signal(signal.SIGINT)  # Python's handler raises KeyboardInterrupt here
        with real():
            yield

    monkeypatch.setattr(stops, "deferred_signals", signalled_first)
    return entered


def test_a_stop_before_the_signals_are_held_runs_the_step_then(python_handler, signal_before_the_first_hold):
    calls = []
    assert stops.held_whole(lambda: calls.append(1) or "closed") == ("closed", True)
    assert calls == [1] and len(signal_before_the_first_hold) == 2


def test_a_stop_while_the_step_runs_is_held_and_counted(python_handler):
    calls = []

    def step() -> int:
        calls.append(1)
        signal.raise_signal(signal.SIGINT)  # held: no KeyboardInterrupt inside the step
        calls.append(2)
        return 7

    assert stops.held_whole(step) == (7, True)
    assert calls == [1, 2]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_no_stop_is_no_stop(python_handler):
    assert stops.held_whole(lambda: 3) == (3, False)


def test_a_keyboard_interrupt_the_step_raises_itself_is_raised_once(python_handler):
    calls = []

    def step() -> None:
        calls.append(1)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        stops.held_whole(step)
    assert calls == [1]


@pytest.mark.parametrize("block", ["deferred", "stopping"])
def test_a_stop_while_the_handlers_are_installed_restores_them(block, monkeypatch):
    """The second handler's installation is cut by a KeyboardInterrupt: the first is restored too."""
    before = {s: signal.getsignal(s) for s in stops.SIGNALS}
    real, calls = signal.signal, []

    def cut_at_the_second(signum, handler):
        calls.append(signum)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(signum, handler)

    monkeypatch.setattr(signal, "signal", cut_at_the_second)
    context = stops.deferred_signals() if block == "deferred" else stops.stopping_on_signals()
    with pytest.raises(KeyboardInterrupt), context:
        pytest.fail("the block ran")
    monkeypatch.undo()
    assert len(stops.SIGNALS) >= 2 and calls[:2] == list(stops.SIGNALS[:2])
    assert {s: signal.getsignal(s) for s in stops.SIGNALS} == before


@pytest.mark.parametrize("engine", ["python", "compiled"])
def test_a_ctrl_c_just_before_the_logs_are_closed_keeps_them_whole(engine, tmp_path,
                                                                  signal_before_the_first_hold):
    """The run's first deferred_signals block is the closing of its logs (its window is flushed then, at the
    end of a 1 s run): every row is in memory and in the streamed files, the run is marked interrupted, and
    its summary is made."""
    with stops.stopping_on_signals():  # as the CLI runs it
        res = simulate(config.load("paper-nominal", ["duration_s=1"]), progress=False, engine=engine,
                       stream=tmp_path)
    assert len(signal_before_the_first_hold) == 2
    assert res.interrupted and res.steps == 100
    assert res.notes[-1] == "interrupted at t = 1.00 s, as the logs were closed; logs kept up to there"
    assert set(res.vehicles) == {"proposed", "fixed-altitude"}
    for v, log in res.vehicles.items():
        control = np.load(tmp_path / f"control.{v}.npy")
        guidance = np.load(tmp_path / f"guidance.{v}.npy")
        assert control.shape[0] == 100 and guidance.shape[0] == 10  # 100 Hz and 10 Hz
        assert np.isfinite(control).all()
        np.testing.assert_array_equal(log.guidance_rows(0, 10), guidance)
    summary = metrics.summarise(res)
    assert summary["interrupted"] is True and summary["simulated_s"] == 1.0
