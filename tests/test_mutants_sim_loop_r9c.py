"""sim/compiled.py: what the sim-loop mutation run of round nine left alive in _build (part A of its new
survivors): an uncompiled engine's compile and build times."""

from __future__ import annotations

import time

from gmt_mpc import config
from gmt_mpc.sim import compiled


def test_an_uncompiled_engine_spent_no_time_compiling_and_its_build_time_is_the_builds(monkeypatch):
    """With compiling off (GMT_MPC_CC=none) the engine has no binary, spent 0 s compiling (benchmarks/
    closed_loop.py reports a compile "now" for any nonzero compile_s) and its build_s is the wall time of the
    build, measured around it here: positive and no longer than that."""
    monkeypatch.setenv("GMT_MPC_CC", "none")
    t0 = time.perf_counter()
    eng = compiled._build(config.load("paper-nominal", ["duration_s=1"]))
    outer = time.perf_counter() - t0
    assert eng.binary is None
    assert eng.compile_s == 0.0
    assert 0.0 < eng.build_s <= outer
