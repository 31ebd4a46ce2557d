"""Ctrl-C and SIGTERM during an NLP solve stop the run (a reviewer's finding: IPOPT swallowed the
KeyboardInterrupt its iteration callback raised, returning ``NonIpopt_Exception_Thrown``, and sqpmethod's
RuntimeError naming it was taken for a failed solve and the fallback tried): the signal is raised for real
inside the solve, from the deadline callback, and the step raises KeyboardInterrupt; the CLI exits 130 with
the partial results."""

import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from gmt_mpc import stops
from gmt_mpc.nmpc import solver as nsolver
from gmt_mpc.nmpc.ocp import FovOCP, InputLimits

TAN = math.tan(math.radians(30))
#: a far, constrained start (as tests/test_nmpc_deadline.py): several iterations, so the callback is called
FAR = np.array([0.9, -0.5, 1.0, 0.0, 0.5, -0.3, 0.0, 0.0, 0.0, -1.0, 0.5, 0.0, -0.3, 0.5])


@pytest.fixture(scope="module")
def problem():
    return FovOCP(0.1, 10, (30.0, 10.0, 30.0), (30.0, 10.0, 0.0), 1.0, (TAN, TAN), (0.415, 0.415),
                  InputLimits(3.9, 15.7, 0.4, 0.4), 9.81, 1e4)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("name", ["ipopt", "sqpmethod:qrqp"])
def test_a_stop_signal_during_a_solve_stops_the_step(problem, monkeypatch, name, sig):
    """The signal arrives at the solver's second iteration callback; neither the step's outcome nor the
    fallback (IPOPT, tried after a failed solve) is reached. SIGTERM is a stop under stopping_on_signals."""
    s = nsolver.NMPCSolver(problem, name, {}, math.inf, 200, 1e-10, fallback=["ipopt"] if name != "ipopt" else ())
    calls = []

    def passed():
        calls.append(1)
        if len(calls) == 2:
            signal.raise_signal(sig)
        return False

    monkeypatch.setattr(nsolver.Deadline, "passed", lambda self: passed())
    with stops.stopping_on_signals(), pytest.raises(KeyboardInterrupt):
        s.step(FAR)
    assert len(calls) == 2  # stopped at the callback that raised: no further iteration, no fallback
    assert s.age == 0  # the step did not count itself failed (nothing after the solve ran)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("name", ["ipopt", "sqpmethod:qrqp"])
def test_a_stop_signal_as_the_callback_is_entered_stops_the_step(problem, monkeypatch, name, sig):
    """The signal's handler runs as the callback is entered, before its ``try`` (Python runs pending
    handlers at a function's start): CasADi takes the KeyboardInterrupt for the callback's error and IPOPT
    ends the solve as a plain ``User_Requested_Stop``. Unfixed, the step counted as failed and the run went
    on (the CLI test below timed out in CI): the stop's record must stop it."""
    s = nsolver.NMPCSolver(problem, name, {}, math.inf, 200, 1e-10, fallback=["ipopt"] if name != "ipopt" else ())
    calls = []
    inner = nsolver.Deadline.eval_buffer

    def entered(self, arg, res):
        calls.append(1)
        if len(calls) == 2:
            signal.raise_signal(sig)
        return inner(self, arg, res)

    monkeypatch.setattr(nsolver.Deadline, "eval_buffer", entered)
    with stops.stopping_on_signals(), pytest.raises(KeyboardInterrupt):
        s.step(FAR)
    assert len(calls) == 2 and s.age == 0


def test_ctrl_c_during_an_ipopt_solve_stops_the_cli_run(tmp_path):
    """Long IPOPT solves (tolerance 1e-12, no deadline; the review's command): Ctrl-C lands in one and the run
    stops within seconds, exit 130, summary interrupted. Unfixed, the run went on (the test's timeout). A
    Ctrl-C that lands before the first step finished (a loaded machine) ends with nothing written; then it is
    tried again, later."""
    for attempt, delay in enumerate((6.0, 12.0, 24.0)):
        out = tmp_path / f"run{attempt}"
        proc = subprocess.Popen(
            [sys.executable, "-m", "gmt_mpc.cli", "run", "constrained", "--no-plots", "--quiet", "--out", str(out),
             "--set", "duration_s=60", "--set", 'nmpc.solver="ipopt"', "--set", 'vehicles=["proposed","nmpc-fov"]',
             "--set", "nmpc.horizon=60", "--set", "nmpc.deadline_fraction=1000", "--set", "nmpc.max_iter=3000",
             "--set", "nmpc.tolerance=1e-12"], stderr=subprocess.PIPE, text=True,
            env={**os.environ, "PYTHONFAULTHANDLER": "1"})
        time.sleep(delay)
        assert proc.poll() is None, "the run ended before the interrupt"
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGABRT)  # faulthandler prints where the run was
            _, err = proc.communicate()
            pytest.fail(f"the run went on after Ctrl-C; where it was:\n{err[-4000:]}")
        assert proc.returncode == 130, err
        assert "interrupted" in err and "Traceback" not in err
        if (out / "summary.json").exists():
            break
        assert "before any result was computed" in err
    else:
        pytest.fail("every interrupt landed before the first step finished")
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] is True and s["complete"] is False and 0 < s["simulated_s"] < 60
