"""A stop counts where it arrived (review, round eight): a Ctrl-C a caller caught and went on from does not
stop the next NMPC step or QP solve; an error a library makes of a stop during a run (CasADi's
``DM.__array__`` returns a SystemError "returned a result with an exception set" when the signal's handler
ran inside it) is the stop: the run keeps its partial results and says it was interrupted."""

import math
import signal

import pytest

from gmt_mpc import config, stops
from gmt_mpc.nmpc import solver as nsolver
from gmt_mpc.nmpc.ocp import FovOCP, InputLimits
from gmt_mpc.sim.loop import simulate
from gmt_mpc.sim.vehicle import VehicleGuidance
from tests.test_nmpc_interrupt import FAR, TAN


def test_stops_received_counts_and_since_marks(monkeypatch):
    with stops.stopping_on_signals():
        mark = stops.stops_received()
        assert mark == 0 and not stops.stopped_by_signal(RuntimeError("x"), mark)
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
        assert stops.stops_received() == 1
        assert stops.stopped_by_signal(RuntimeError("x"), 0) and not stops.stopped_by_signal(RuntimeError("x"), 1)
        assert stops.stopped_by_signal(KeyboardInterrupt(), 1)  # a KeyboardInterrupt is always a stop
    assert stops.stops_received() == 0  # cleared as the outermost block ends


@pytest.mark.parametrize("name", ["ipopt", "sqpmethod:qrqp"])
def test_an_nmpc_step_after_a_caught_stop_solves(name):
    problem = FovOCP(0.1, 10, (30.0, 10.0, 30.0), (30.0, 10.0, 0.0), 1.0, (TAN, TAN), (0.415, 0.415),
                     InputLimits(3.9, 15.7, 0.4, 0.4), 9.81, 1e4)
    s = nsolver.NMPCSolver(problem, name, {}, math.inf, 200, 1e-10)
    with stops.stopping_on_signals():
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
        try:
            move = s.step(FAR)
        except KeyboardInterrupt:
            pytest.fail("the caught stop stopped a later step")
    assert move.outcome.solved


def test_an_error_a_library_makes_of_a_stop_keeps_the_partial_run(monkeypatch):
    """A guidance step of the third period records a SIGINT and raises SystemError, as CasADi's DM.__array__
    does: the run ends interrupted after the two periods done, with their logs (before: the SystemError left
    simulate, and the CLI said "nothing written")."""
    sc = config.load("paper-nominal", ["duration_s=1"])
    nv, calls = len(sc.vehicles), []
    inner = VehicleGuidance.step

    def library(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 2 * nv + 1:  # the first vehicle's step of the third period
            with pytest.raises(KeyboardInterrupt):
                signal.raise_signal(signal.SIGINT)
            raise SystemError("<method '__array__' of 'DM' objects> returned a result with an exception set")
        return inner(self, *args, **kwargs)

    monkeypatch.setattr(VehicleGuidance, "step", library)
    with stops.stopping_on_signals():
        res = simulate(sc, progress=False, engine="python")
    assert res.interrupted and res.steps == 2 * sc.rates.steps_per_guidance
    assert all(v.control.shape[0] == res.steps for v in res.vehicles.values())


def test_an_error_without_a_stop_still_raises(monkeypatch):
    def library(self, *args, **kwargs):
        raise SystemError("a library's own failure")

    monkeypatch.setattr(VehicleGuidance, "step", library)
    with stops.stopping_on_signals(), pytest.raises(SystemError, match="a library's own failure"):
        simulate(config.load("paper-nominal", ["duration_s=1"]), progress=False, engine="python")
