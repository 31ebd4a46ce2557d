"""Round nine, sim-loop's new survivors (part B): compiled.py's loop Function, graph key and thread fan-out;
loop.py's progress bar and warning filter. Each test checks the code against an independent value: the
Python rule (ConstrainedMPC.first_move), a hand-made property, or the documented behaviour."""

from __future__ import annotations

import threading
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np
import pytest

from gmt_mpc import build, config, memory
from gmt_mpc.build import translational_mpc
from gmt_mpc.config.world import Disturbance, Target, TerrainConfig
from gmt_mpc.qp.problem import QPStatus
from gmt_mpc.sim import compiled, loop
from gmt_mpc.sim.loop import simulate
from gmt_mpc.sim.record import status_code
from gmt_mpc.sim.vehicle import NONE_CODE, VehicleGuidance

# a parameter of the constrained scenario's altitude loop whose closed form meets every checked bound
FREE = np.array([-0.047, 0.059, -0.066, -0.061, -0.16, 0.073])


@pytest.fixture(scope="module")
def z_loop():
    sc = config.load("constrained", ["duration_s=1"])
    lp = VehicleGuidance(sc, True, translational_mpc(sc)).loop("z")
    return lp, compiled._loop_function(lp, "t")


def test_a_parameter_on_a_bound_asks_the_qp_as_the_python_rule_does(z_loop):
    """At p = 0 every checked row is exactly 0: §4.2's rule (needs_qp: max >= 0) calls the QP, and so must
    the graph (called, status OPTIMAL, QP time NaN), not take the closed form."""
    lp, fn = z_loop
    p = np.zeros(lp.qp.B_q.shape[1])
    assert float(np.max(lp._check @ p)) == 0.0 and lp.needs_qp(p)
    e_a, code, _slack, us, unresolved, called = (float(o) for o in fn(p, np.zeros(compiled.OVERRIDE)))
    u_star, status, *_ = lp.first_move(p)
    assert status == QPStatus.OPTIMAL
    assert (code, called, unresolved) == (status_code(QPStatus.OPTIMAL), 1.0, 0.0)
    assert np.isnan(us) and e_a == pytest.approx(u_star, abs=1e-12)


def test_the_closed_form_costs_no_qp_time(z_loop):
    """Where the closed form holds, the graph's answer is first_move's: eq. (51)'s move, status NONE, no
    slack, QP time 0 (not timed, not NaN), nothing unresolved, no QP called."""
    lp, fn = z_loop
    assert not lp.needs_qp(FREE)
    u, status, slack, us = lp.first_move(FREE)
    assert (status, slack, us) == (QPStatus.NONE, 0.0, 0.0) and abs(u) > 0.01
    out = [float(o) for o in fn(FREE, np.zeros(compiled.OVERRIDE))]
    assert out[0] == pytest.approx(float(lp._k[0] @ FREE), rel=1e-12) == pytest.approx(u, rel=1e-12)
    assert out[1:] == [NONE_CODE, 0.0, 0.0, 0.0, 0.0]


def test_an_override_of_exactly_zero_replaces_a_closed_form_that_is_not(z_loop):
    """The given flag, not the answer, says an override is given: an answer of 0.0 replaces the closed
    form's (here about 0.05, not 0) where the closed form holds."""
    _lp, fn = z_loop
    code = status_code(QPStatus.OPTIMAL)
    out = [float(o) for o in fn(FREE, [1.0, 0.0, code, 0.5, 9.0])]
    assert out == [0.0, code, 0.5, 9.0, 0.0, 1.0]


# -- graph_key: the graph depends on neither the labels, the seed, the duration, nor the world ---------
@pytest.mark.parametrize("change", [
    {"name": "another"}, {"description": "another"}, {"seed": 7}, {"duration_s": 3.0},
    {"target": Target(position_m=(1.0, 2.0), velocity_mps=(0.5, -0.5))},
    {"terrain": TerrainConfig(kind="hills")},
    {"disturbance": replace(Disturbance(), translational_scale=0.5)},
    {"sensors": None},  # replaced below by another Sensors
    {"initial": None},  # replaced below by another Initial
])
def test_scenarios_that_differ_only_outside_the_graph_share_its_key(change):
    sc = config.load("paper-nominal", [])
    if "sensors" in change:
        change = {"sensors": replace(sc.sensors, uav_error_m=(0.3, 0.3, 0.3), dropout_probability=0.1)}
    if "initial" in change:
        change = {"initial": replace(sc.initial, xi=(5.0, 0.0, 1.0, 0.0, 1.0, 0.0))}
    other = replace(sc, **change)
    assert other != sc
    assert compiled.graph_key(other) == compiled.graph_key(sc)
    # and a change the graph does depend on (the MPC's horizon) gives another key
    tr = replace(sc.translational, N=sc.translational.N + 1)
    assert compiled.graph_key(replace(sc, translational=tr)) != compiled.graph_key(sc)


# -- _together: a Ctrl-C while waiting for the other threads is raised once they are done ----------------
class _Slow:
    def __init__(self, done: list[str], tag: str, fail: BaseException | None = None) -> None:
        self.done, self.tag, self.fail = done, tag, fail

    def __call__(self) -> None:
        threading.Event().wait(0.05)
        self.done.append(self.tag)
        if self.fail is not None:
            raise self.fail


def _interrupted_wait(monkeypatch):
    real, hits = compiled.wait, []

    def wait(fs):  # the first wait is Ctrl-C'd, the second one waits
        if not hits:
            hits.append(1)
            raise KeyboardInterrupt
        return real(fs)

    monkeypatch.setattr(compiled, "wait", wait)
    return hits


def test_a_ctrl_c_while_the_other_threads_finish_is_raised_after_them(monkeypatch):
    hits = _interrupted_wait(monkeypatch)
    done: list[str] = []
    with ThreadPoolExecutor(2) as pool, pytest.raises(KeyboardInterrupt):
        compiled._together([_Slow(done, "a"), _Slow(done, "b"), _Slow(done, "c")], pool)
    assert hits == [1] and sorted(done) == ["a", "b", "c"]


def test_the_first_calls_error_is_raised_even_if_ctrl_c_comes_while_waiting(monkeypatch):
    _interrupted_wait(monkeypatch)
    done: list[str] = []
    with ThreadPoolExecutor(1) as pool, pytest.raises(ValueError, match="first"):
        compiled._together([_Slow(done, "a", ValueError("first")), _Slow(done, "b")], pool)
    assert sorted(done) == ["a", "b"]


# -- loop.py -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("tty", [True, False])
def test_the_bar_is_shown_by_default_only_on_a_terminal(monkeypatch, tty):
    import sys

    monkeypatch.setattr(sys.stderr, "isatty", lambda: tty, raising=False)
    bar = loop._progress_bar(10, None)
    try:
        assert (bar is not None) == tty
        if tty:
            assert bar.total == 10
    finally:
        if bar is not None:
            bar.close()


def _warned_inside_check(monkeypatch):
    real = memory.check

    def check(scenario, logs=memory.FULL):  # build.check's own call passes logs=None (simulate's does not)
        if logs is None:
            warnings.warn("some other warning", UserWarning, stacklevel=2)
        return real(scenario, logs)

    monkeypatch.setattr(memory, "check", check)


def test_simulate_silences_the_lemma_warning_and_nothing_else(monkeypatch):
    """simulate checks the scenario again with only LemmaWarning ignored (load has warned already): a
    scenario below Lemma 1's bound (dz0 2.8 m < L_C, Table 3) runs without warning or error, and any other
    warning of the check is still shown."""
    _warned_inside_check(monkeypatch)
    monkeypatch.setattr(build, "_PASSED", set())  # checked afresh, whatever ran before in this process
    sc = config.load("paper-nominal", ["duration_s=0.1", "guidance.dz0_m=2.8", 'description="check"'])
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        res = simulate(replace(sc, description="not passed yet"), progress=False, engine="python")
    assert res.steps > 0
    assert [str(w.message) for w in seen] == ["some other warning"]
