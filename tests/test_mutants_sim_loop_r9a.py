"""sim/compiled.py and sim/loop.py: what the sim-loop mutation run of round nine left alive there (the
progress bar's count, Python's answers to the x-y QPs, the period that keeps asking, an evaluation that
fails, one thread with the library, the divergence test's target at a period's end)."""

from __future__ import annotations

import numpy as np
import pytest

from gmt_mpc import config
from gmt_mpc.errors import SimulationError
from gmt_mpc.qp.problem import QPStatus
from gmt_mpc.sim import compiled, jit, loop, record
from gmt_mpc.sim import vehicle as veh
from gmt_mpc.sim.loop import simulate
from gmt_mpc.sim.record import GUIDANCE_COLUMNS, STATUS_COLUMN, status_code
from tests.conftest import LOW_START

QP_US = GUIDANCE_COLUMNS.index("qp_us")
#: 20 m up, 15 m off on x and on y: the x-y loops' bounds bind in the first periods, as the altitude's
FAR_START = ("initial.xi=[20.0,0.0,-15.0,0.0,-15.0,0.0]", "initial.allow_below_eq19=true")


class _Bar:
    """A progress bar that records, at each update, how far the run is (``clock()``) and its own count."""

    def __init__(self, clock) -> None:
        self.n, self.clock, self.seen = 0, clock, []

    def update(self, k: int) -> None:
        self.n += k  # as tqdm: a count that is not a number is an error
        self.seen.append((self.clock(), self.n))

    def close(self) -> None:
        pass


def _recorded(monkeypatch: pytest.MonkeyPatch, clock) -> list[_Bar]:
    """simulate's progress bars replaced by :class:`_Bar` reading ``clock``."""
    bars: list[_Bar] = []
    monkeypatch.setattr(loop, "_progress_bar", lambda total, progress: bars.append(_Bar(clock)) or bars[-1])
    return bars


def _final_periods(monkeypatch: pytest.MonkeyPatch):
    """A clock: the periods the run's logs were last told are final (RunLogs.done)."""
    final = [0]
    done = record.RunLogs.done

    def spy(self: record.RunLogs, periods: int) -> None:
        final.append(periods)
        done(self, periods)

    monkeypatch.setattr(record.RunLogs, "done", spy)
    return lambda: final[-1]


def _periods_guided(monkeypatch: pytest.MonkeyPatch, vehicles: int):
    """A clock: the guidance periods begun, from the vehicles' guidance steps (the python engines')."""
    steps = [0]
    step = veh.VehicleGuidance.step

    def spy(self, *args):
        steps[0] += 1
        return step(self, *args)

    monkeypatch.setattr(veh.VehicleGuidance, "step", spy)
    return lambda: steps[0] // vehicles


def test_the_compiled_engines_bar_counts_the_periods_done(monkeypatch):
    """Chunks and the periods flown alone (the 1 m start needs Python's altitude QPs) both advance the bar by
    the periods they made final: after each update it shows the periods in the logs, and at the end every
    guidance period of the run (11 for 1.05 s at 10 Hz, the last one short)."""
    bars = _recorded(monkeypatch, _final_periods(monkeypatch))
    res = simulate(config.load("paper-nominal", ["duration_s=1.05", *LOW_START]), progress=True, engine="compiled")
    assert res.python_qp_steps > 0  # periods were flown alone
    (bar,) = bars
    assert len(bar.seen) > 1 and all(n == final for final, n in bar.seen)
    assert bar.n == 11


def test_the_python_engines_bar_moves_25_periods_at_a_time(monkeypatch):
    """The python engine advances the bar at periods 0, 25, 50, ... to 25 periods further, capped at the run's
    periods: with 26 periods (2.6 s), to 25 once period 0 is flown and to 26 once period 25 is."""
    bars = _recorded(monkeypatch, _periods_guided(monkeypatch, 2))  # paper-nominal's two vehicles
    simulate(config.load("paper-nominal", ["duration_s=2.6", *LOW_START]), progress=True, engine="python")
    (bar,) = bars
    assert bar.seen == [(1, 25), (26, 26)]


def _needed(res, loops: str) -> int:
    """Loop-steps whose QP was called (status other than NONE) in a run's guidance logs."""
    none = status_code(QPStatus.NONE)
    return sum(int(np.count_nonzero(log.guidance_column(STATUS_COLUMN[name]) != none))
               for log in res.vehicles.values() for name in loops)


def test_x_y_and_altitude_qps_all_left_to_python_fly_the_python_engines_run(monkeypatch):
    """With MAX_REGIONS = 1 no QP has a law in the graph, so each QP a period needs is asked of Python: x-y
    first, then the altitude's (whose bounds need the x-y commands), the period evaluated again after each.
    The run is the python engine's, and the steps Python solved are the python engine's QP calls, loop by
    loop: each once (none forgotten, none solved twice)."""
    sc = config.load("constrained", ["duration_s=1.05", *FAR_START])
    monkeypatch.setattr(compiled, "MAX_REGIONS", 1)
    monkeypatch.setattr(compiled, "_ENGINES", {})  # a graph built under the smaller limit
    a = simulate(sc, progress=False, engine="compiled")
    b = simulate(sc, progress=False, engine="python")
    assert all(_needed(b, name) > 0 for name in "xyz")  # every loop's QP went to Python
    assert a.python_qp_steps == _needed(b, "xyz") == _needed(a, "xyz")
    assert a.steps == b.steps == 105
    for v in a.vehicles:
        np.testing.assert_allclose(a.vehicles[v].control, b.vehicles[v].control, rtol=0.0, atol=1e-9)
        ga, gb = (np.delete(r.vehicles[v].guidance, QP_US, 1) for r in (a, b))
        np.testing.assert_allclose(ga, gb, rtol=0.0, atol=1e-9)


def test_a_period_that_keeps_asking_for_answers_is_an_error_after_one_try_per_loop(monkeypatch):
    """A period whose x loop stays unresolved whatever Python answers (a broken graph, made here by setting the
    flag after each evaluation of a single period) is given an answer at most once per loop, then refused with
    a message that says so: len(LOOPS) + 1 evaluations, not an endless loop."""
    evaluations = []
    call = compiled._Call.__call__
    lay = compiled.PeriodLayout

    def asking(self: compiled._Call) -> None:
        call(self)
        if self.args[1].size == compiled.HEAD:  # a single period (a chunk's head holds CHUNK periods')
            evaluations.append(1)
            self.res[-1][lay.UNRESOLVED] = 1.0

    monkeypatch.setattr(compiled._Call, "__call__", asking)
    with pytest.raises(SimulationError) as err:  # the 1 m start needs Python's altitude QPs: a period alone
        simulate(config.load("paper-nominal", ["duration_s=1", *LOW_START]), progress=False, engine="compiled")
    assert str(err.value) == "the compiled period kept asking for QP answers it was given"
    assert len(evaluations) == len(compiled.LOOPS) + 1


def _failing(tmp_path, monkeypatch, fn):
    """``fn`` compiled with its C function returning 5 after evaluating (as a failed evaluation does), loaded
    as a CasADi external."""
    import casadi as ca

    monkeypatch.delenv("GMT_MPC_CC", raising=False)
    cc = jit.compiler()
    if cc is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("GMT_MPC_CACHE", str(tmp_path))
    source = jit.c_source(fn)
    name = fn.name()
    body = "  return casadi_f0(arg, res, iw, w, mem);\n}"
    start = source.index(f"CASADI_SYMBOL_EXPORT int {name}(")
    assert source.index(body, start) > start
    source = source[:start] + source[start:].replace(body, "  casadi_f0(arg, res, iw, w, mem);\n  return 5;\n}", 1)
    path, _ = jit.compile_source(source, cc)
    return ca.external(name, str(path))


def test_a_period_that_fails_to_evaluate_is_an_error_with_casadis_code(tmp_path, monkeypatch):
    import casadi as ca

    x = ca.SX.sym("x", 2)
    call = compiled._Call(_failing(tmp_path, monkeypatch, ca.Function("r9a_period", [x], [2 * x])))
    with pytest.raises(SimulationError) as err:
        call()
    assert str(err.value) == "the compiled period failed to evaluate (CasADi code 5)"


def test_an_inner_loop_that_fails_to_evaluate_is_an_error_with_casadis_code(tmp_path, monkeypatch):
    """The python engine's inner-loop period (state, inner state, command, W, TP -> state, inner state, log)."""
    import casadi as ca

    n = 3
    x, s, cmd, w, tp = (ca.SX.sym(k, *shape) for k, shape in
                        (("x", (12, 1)), ("s", (2, 1)), ("cmd", (4, 1)), ("W", (6, n)), ("TP", (3, n))))
    fn = ca.Function("r9a_inner", [x, s, cmd, w, tp], [x + 1, s, ca.repmat(x[:5], 1, n)])
    io = loop._PeriodBuffers(_failing(tmp_path, monkeypatch, fn), 1, n)
    with pytest.raises(SimulationError) as err:
        io.evaluate()
    assert str(err.value) == "the compiled inner loop failed to evaluate (CasADi code 5)"


def test_the_library_on_one_thread_flies_the_run_of_two(monkeypatch):
    """GMT_MPC_THREADS=1 with the compiled library runs the vehicles' chunks in turn (no pool): the run made on
    two threads, bit for bit (the library is in the binary cache after the first run)."""
    monkeypatch.delenv("GMT_MPC_CC", raising=False)
    if jit.compiler() is None:
        pytest.skip("no C compiler")
    sc = config.load("paper-nominal", ["duration_s=1.05", *LOW_START])
    runs = []
    for threads in ("2", "1"):
        monkeypatch.setenv("GMT_MPC_THREADS", threads)
        monkeypatch.setattr(compiled, "_ENGINES", {})
        runs.append(simulate(sc, progress=False, engine="compiled"))
    two, one = runs
    assert one.compiled_c and two.compiled_c and one.python_qp_steps == two.python_qp_steps > 0
    for v in one.vehicles:
        assert np.array_equal(one.vehicles[v].control, two.vehicles[v].control, equal_nan=True)
        assert np.array_equal(np.delete(one.vehicles[v].guidance, QP_US, 1),
                              np.delete(two.vehicles[v].guidance, QP_US, 1), equal_nan=True)


@pytest.mark.parametrize(("name", "overrides", "far", "diverges"), [
    ("paper-nominal", LOW_START, 2.0, True),  # from 1 m up: 2 m from the target at 0.6 s
    ("constrained", (), 4.0, False),  # the target off at 1.5 m/s^2 (6.75 m in 3 s), the vehicles within 4 m
])
def test_the_divergence_test_reads_the_target_at_each_periods_end(name, overrides, far, diverges, monkeypatch):
    """With DIVERGED_RANGE made small a run is 'diverged' once a vehicle is that far from the target on an axis:
    the compiled engine (the target's end positions from its blocks of inputs) stops where the python engine
    (the target row at the period's end) stops, or flies the whole run with it."""
    monkeypatch.setattr(veh, "DIVERGED_RANGE", far)
    monkeypatch.setattr(compiled, "_ENGINES", {})  # a graph with the smaller range
    sc = config.load(name, ["duration_s=3", *overrides])
    a = simulate(sc, progress=False, engine="compiled")
    b = simulate(sc, progress=False, engine="python")
    assert (b.diverged_at_s is not None) is diverges and b.steps == (round(b.diverged_at_s * 100) if diverges else 300)
    assert (a.diverged_at_s, a.diverged_vehicle, a.steps) == (b.diverged_at_s, b.diverged_vehicle, b.steps)


def test_a_roll_kick_in_the_last_periods_padding_diverges_as_on_the_python_engine():
    """A run that ends one control step into its last guidance period (1.01 s) flies that period whole, its
    last step's disturbance repeated (as the python engine pads it), and tests the end for a divergence. A
    roll disturbance of 1000 from t = 1.00 s (the last step) flips the vehicles within those ten steps
    (about 1000 * 0.1^2 / 2 = 5 rad; one step of it alone gives well under pi / 2): both engines say the
    vehicles diverged at the run's end."""
    quiet = [f"disturbance.{c}={{amplitude = 0.0}}" for c in ("x", "y", "z", "theta", "psi")]
    sc = config.load("paper-nominal", ["duration_s=1.01", *quiet,
                                       "disturbance.phi={amplitude = 1000.0, start_s = 1.0, wave = 'cos', "
                                       "omega_rad_s = 0.0}"])
    a = simulate(sc, progress=False, engine="compiled")
    b = simulate(sc, progress=False, engine="python")
    assert b.diverged_at_s == 1.01 and b.steps == 101
    assert (a.diverged_at_s, a.diverged_vehicle, a.steps) == (b.diverged_at_s, b.diverged_vehicle, b.steps)


def test_small_chunks_and_input_blocks_fly_the_same_run(monkeypatch):
    """CHUNK and INPUT_PERIODS only cut the run into calls: 4-period chunks and 8-period input blocks (blocks
    that end inside the run, and a last one past its end) give the run of the defaults, bit for bit."""
    sc = config.load("paper-nominal", ["duration_s=3.05", *LOW_START])
    whole = simulate(sc, progress=False, engine="compiled")
    monkeypatch.setattr(compiled, "CHUNK", 4)
    monkeypatch.setattr(compiled, "INPUT_PERIODS", 8)
    monkeypatch.setattr(compiled, "_ENGINES", {})  # chunk Functions of 4 periods
    small = simulate(sc, progress=False, engine="compiled")
    assert whole.steps == 305 and (small.steps, small.python_qp_steps) == (whole.steps, whole.python_qp_steps)
    for v in whole.vehicles:
        assert np.array_equal(small.vehicles[v].control, whole.vehicles[v].control, equal_nan=True)
        assert np.array_equal(np.delete(small.vehicles[v].guidance, QP_US, 1),
                              np.delete(whole.vehicles[v].guidance, QP_US, 1), equal_nan=True)
