"""sim/loop.py, sim/compiled.py, sim/exogenous.py and sim/jit.py: what their mutation run (tools/mutation.py
sim-loop, round seven's sample) found untested."""

import numpy as np
import pytest

from gmt_mpc import config
from gmt_mpc.errors import SimulationError
from gmt_mpc.sim import jit
from gmt_mpc.sim.exogenous import generate
from gmt_mpc.sim.loop import simulate
from gmt_mpc.sim.record import CONTROL_COLUMNS, GUIDANCE_COLUMNS
from tests.conftest import LOW_START
from tests.test_jit_cache import _script, _tiny, cache  # noqa: F401  (cache: a fixture)

WALL_TIMES = [GUIDANCE_COLUMNS.index("qp_us")]  # the only column that is not a function of the scenario


def _run(duration_s: float, engine: str, *overrides: str):
    scenario = config.load("paper-nominal", [f"duration_s={duration_s}", *LOW_START, *overrides])
    return simulate(scenario, progress=False, engine=engine)


@pytest.mark.parametrize("engine", ["python", "stepwise", "compiled"])
@pytest.mark.parametrize(("rates", "short", "whole"), [
    ((), 1.05, 1.1),  # 10 steps a guidance period: the last period of 1.05 s has 5
    (("rates.control_hz=60",), 1.05, 1.1),  # 6 steps a period (as many as the wind's columns): the last has 3
])
def test_a_short_last_guidance_period_is_the_start_of_a_whole_one(engine, rates, short, whole):
    """A run whose duration ends inside a guidance period flies that period's first steps only: its logs are
    the first rows of a run one period longer (the plant is causal, and the scenario's sequences of the two
    runs agree where both have them), every engine."""
    a, b = _run(short, engine, *rates), _run(whole, engine, *rates)
    steps = round(short * (60.0 if rates else 100.0))
    for v in a.vehicles:
        assert a.vehicles[v].control.shape[0] == steps
        np.testing.assert_array_equal(a.vehicles[v].control, b.vehicles[v].control[:steps])
        ga, gb = (np.delete(r.vehicles[v].guidance, WALL_TIMES, axis=1) for r in (a, b))
        assert ga.shape[0] == gb.shape[0] == 11
        np.testing.assert_array_equal(ga, gb)


def test_of_two_segments_that_start_together_the_later_one_is_flown():
    """target.segments may share a start (TargetConfig.validate: starts in order, equal allowed); the later in
    the list wins, so the target flies as with that segment alone. Its acceleration, by hand: x = x0 + v t +
    a t^2 / 2 after the start, sampled at the start of each control step (the exact double integrator)."""
    both = "target.segments=[{start_s = 0.5, accel_mps2 = [1.0, 0.0]}, {start_s = 0.5, accel_mps2 = [0.0, 2.0]}]"
    alone = "target.segments=[{start_s = 0.5, accel_mps2 = [0.0, 2.0]}]"
    a, b = (generate(config.load("paper-nominal", ["duration_s=1", "target.velocity_mps=[0.0, 0.0]", s]))
            for s in (both, alone))
    np.testing.assert_array_equal(a.target, b.target)
    t = a.t
    y = np.where(t > 0.5, 0.5 * 2.0 * np.maximum(t - 0.5, 0.0) ** 2, 0.0)
    np.testing.assert_allclose(a.target[:, [2, 4]], np.c_[np.zeros_like(t), y] + a.target[0, [2, 4]], atol=1e-12)


@pytest.mark.usefixtures("cache")  # an empty binary cache of its own
def test_a_compiler_killed_by_a_signal_is_named_by_the_signal(tmp_path):
    cc = _script(tmp_path / "killedcc", "kill -KILL $$\n")
    with pytest.raises(SimulationError, match=r"failed \(killed by SIGKILL, no output\)$"):
        jit.compile_source(jit.c_source(_tiny(2.0)), cc)


def test_the_binary_cache_defaults_to_the_xdg_cache_then_the_home_cache(tmp_path, monkeypatch):
    monkeypatch.delenv("GMT_MPC_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert jit.cache_dir() == tmp_path / "xdg" / "gmt-mpc"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert jit.cache_dir() == tmp_path / "home" / ".cache" / "gmt-mpc"
    monkeypatch.setenv("GMT_MPC_CACHE", str(tmp_path / "mine"))
    assert jit.cache_dir() == tmp_path / "mine"


def test_the_engines_build_time_leaves_out_the_compile(monkeypatch):
    """Engine.build_s is the graph's build and code generation only (benchmarks/closed_loop.py prints it beside
    the compile): a compile of 0.3 s inside the build is left out of it, and the two together are the build's
    wall time measured around it."""
    import time
    from pathlib import Path

    from gmt_mpc.sim import compiled

    def slow_compile(*functions, extra=""):
        time.sleep(0.3)
        return list(functions), Path("never-loaded.so"), 0.3

    monkeypatch.setattr(jit, "compiled", slow_compile)
    t0 = time.perf_counter()
    eng = compiled._build(config.load("paper-nominal", ["duration_s=1"]))
    outer = time.perf_counter() - t0
    assert eng.compile_s == 0.3 and eng.binary == Path("never-loaded.so")
    assert 0.0 < eng.build_s <= outer - 0.3


@pytest.mark.parametrize("engine", ["python", "stepwise", "compiled"])
def test_a_scenario_moved_12_km_east_flies_the_same_run(engine):
    """Everything the loop computes is relative to the target, so the target and the vehicles moved 12 km east
    (beyond DIVERGED_RANGE = 1e4 m from the origin: a divergence test comparing an axis with another axis's
    target coordinate stops the run at once) give the same run, moved, to rounding at 12 km (1e-11 seen)."""
    here = _run(1.0, engine)  # LOW_START: 1 m up at (0.5, 0.5), the target at the origin
    east = _run(1.0, engine, "initial.xi=[1.0,0.0,12000.5,0.0,0.5,0.0]", "target.position_m=[12000.0, 0.0]")
    x = CONTROL_COLUMNS.index("x")
    for v in here.vehicles:
        moved = east.vehicles[v].control.copy()
        assert moved.shape == here.vehicles[v].control.shape == (100, len(CONTROL_COLUMNS))  # no divergence
        moved[:, x] -= 12000.0
        np.testing.assert_allclose(moved, here.vehicles[v].control, rtol=0.0, atol=1e-9)



@pytest.mark.parametrize(("u", "status", "slack"), [(0.0, "softened", 0.25), (-0.7, "failed", 0.0),
                                                    (0.0, "none", 0.0)])
def test_a_loops_override_is_taken_whole_whatever_its_answer(u, status, slack):
    """The compiled loop's override ``[given, u, status code, slack, us]`` (Python's answer to a QP the graph
    could not settle) replaces each output, by hand: an answer of exactly 0 included (the flag, not the
    answer, says it is given); nothing is left unresolved; the QP counts as called unless its status is NONE.
    Without the flag, the graph's own answer: the loop's first_move where the closed form holds."""
    from gmt_mpc.qp.problem import QPStatus
    from gmt_mpc.sim import compiled
    from gmt_mpc.sim.record import status_code

    scenario = config.load("constrained", ["duration_s=1"])
    loop = compiled.engine(scenario).guid[0].loop("z")
    fn = compiled._loop_function(loop, "t")
    p = np.zeros(loop.qp.B_q.shape[1])  # (16 rows, 6 parameters)
    code = status_code(QPStatus(status))
    e_a, got_code, got_slack, us, unresolved, called = (float(o) for o in fn(p, [1.0, u, code, slack, 17.0]))
    assert (e_a, got_code, got_slack, us, unresolved, called) == (u, code, slack, 17.0, 0.0, float(status != "none"))
    # a parameter whose closed form breaks a bound: the graph settles the QP itself (called, timed as NaN)
    p = np.array([0.3, -0.1, 0.05, -2.0, 0.5, 0.5])
    free = [float(o) for o in fn(p, np.zeros(5))]
    u_star, settled, *_ = loop.first_move(p)
    assert settled == QPStatus.OPTIMAL
    np.testing.assert_equal(free, [u_star, status_code(QPStatus.OPTIMAL), 0.0, np.nan, 0.0, 1.0])
