"""A process killed by a signal Python has no name for (a real-time signal) is reported, not a crash.

A helper's finding (round nine): ``signal.Signals(40)`` raises ValueError, so a compiler killed by signal 40
crashed ``jit.compiled`` instead of falling back with a CompileWarning, and a sweep worker killed by it would
have crashed the sweep instead of being one failed row.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import stat
import sys
import time

import casadi as ca
import pytest

from gmt_mpc import workers
from gmt_mpc.errors import CompileWarning
from gmt_mpc.sim import jit
from gmt_mpc.stops import signal_name

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux's real-time signals")

#: a real-time signal: between SIGRTMIN and SIGRTMAX, and neither of them (the two Python names)
RT = signal.SIGRTMIN + 6


def test_signal_names_by_hand():
    assert signal_name(9) == "SIGKILL" and signal_name(int(signal.SIGTERM)) == "SIGTERM"
    assert signal_name(RT) == f"signal {RT}"
    with pytest.raises(ValueError):  # why: Python has no name for it
        signal.Signals(RT)


def test_a_compiler_killed_by_a_real_time_signal_falls_back_with_a_warning(tmp_path, monkeypatch):
    cc = tmp_path / "rtcc"
    cc.write_text(f"#!/bin/sh\nkill -s {RT} $$\n")
    cc.chmod(cc.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("GMT_MPC_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("GMT_MPC_CC", str(cc))
    monkeypatch.setattr(jit, "_WARNED", set())
    x = ca.SX.sym("x", 2)
    f = ca.Function("gmt_period", [x], [2 * x])
    with pytest.warns(CompileWarning, match=f"killed by signal {RT}"):
        (fn,), path, secs = jit.compiled(f)
    assert fn is f and path is None and secs == 0.0


def _sleep() -> None:
    time.sleep(60)


def test_a_worker_killed_by_a_real_time_signal_is_lost_with_its_number():
    proc = multiprocessing.get_context("fork").Process(target=_sleep, daemon=True)
    proc.start()
    parent, child = multiprocessing.Pipe()
    child.close()
    os.kill(proc.pid, RT)  # its default action ends the process
    lost = workers._reap(proc, parent)
    assert lost == workers.Lost(f"killed by signal {RT}")


def test_the_name_of_a_named_signal_is_kept_for_a_lost_worker():
    proc = multiprocessing.get_context("fork").Process(target=_sleep, daemon=True)
    proc.start()
    parent, child = multiprocessing.Pipe()
    child.close()
    os.kill(proc.pid, signal.SIGKILL)
    assert workers._reap(proc, parent) == workers.Lost("killed by SIGKILL")
