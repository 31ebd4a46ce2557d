"""The command stops on a Ctrl-C that OSQP takes (tests/test_library_sigint.py checks each adapter).

OSQP is set so that it never ends a solve by itself (no termination check, 10^9 iterations): the run is
stuck in the first altitude QP from then on, so a Ctrl-C sent after that lands inside OSQP, which takes it
with its own handler. Unfixed, the run went on (the fallback answered, and the next solve was stuck again):
the test's ten seconds. Were the machine so slow that the run had not reached its first QP, the signal
would be Python's and the test would pass without exercising the fix; it cannot fail falsely.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")


def test_ctrl_c_inside_an_osqp_solve_stops_the_cli_run(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "gmt_mpc.cli", "run", "constrained", "--no-plots", "--quiet", "--out", str(out),
         "--set", "duration_s=60", "--set", 'translational.qp_solver="osqp"', "--set",
         "translational.qp_settings={eps_abs=1e-14, eps_rel=1e-14, max_iter=1000000000, check_termination=0}"],
        stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONFAULTHANDLER": "1"})
    time.sleep(12.0)
    assert proc.poll() is None, "the run ended before the interrupt"
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()  # SIGTERM would wait for the stuck solve to return: it never does
        _, err = proc.communicate()
        pytest.fail(f"the run went on after Ctrl-C (OSQP took it):\n{err[-2000:]}")
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] is True and s["complete"] is False and 0 < s["simulated_s"] < 60
    assert s["qp_solver"] == "osqp"
