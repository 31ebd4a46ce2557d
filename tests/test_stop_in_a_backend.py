"""A stop signal (Ctrl-C, SIGTERM) that arrives while an external QP backend solves stops the run, even when
the backend's C extension turns the KeyboardInterrupt into an error of its own (SWIG reports a RuntimeError
naming it; CasADi's conic plugins check for signals inside their calls). Before, the fallback policy took it
for a backend that raised, answered with the exact solver and the run went on (the NMPC's twin bug, found in
CI this round). Any other error of a backend is still a RAISED outcome, answered by the exact solver."""

import signal

import numpy as np
import pytest

from gmt_mpc import stops
from gmt_mpc.qp.policy import Fallback
from gmt_mpc.qp.problem import ParametricQP, QPStatus
from gmt_mpc.qp.registry import make_backend

#: at x = 1 the optimum (1, -0.5) by hand (tests/test_backend_crossed_bounds.py)
QP = ParametricQP(H=np.eye(2), A=np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]]), F_q=np.array([[-5.0], [0.5]]),
                  B_q=np.array([[1.0], [3.0], [1.0]]))


class Raising:
    """A backend whose solve raises RuntimeError: after a stop signal it received (as SWIG does), or not."""

    name = "raising"

    def __init__(self, sig: int | None) -> None:
        self.sig = sig

    def solve(self, x):
        if self.sig is None:
            raise RuntimeError("Error in Function::call for 'qp': the plugin failed")
        try:
            signal.raise_signal(self.sig)
        except KeyboardInterrupt as exc:
            raise RuntimeError("Error in Function::call for 'qp' [Qrqp] : KeyboardInterrupt") from exc


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_turned_into_a_backend_error_stops_the_solve(sig):
    policy = Fallback(QP, Raising(sig), make_backend("exact", QP))
    with stops.stopping_on_signals(), pytest.raises(KeyboardInterrupt):
        policy.solve(np.array([1.0]))


def _solved(policy):
    """``policy.solve`` at x = 1; a KeyboardInterrupt out of it fails the test (not the session)."""
    try:
        return policy.solve(np.array([1.0]))
    except KeyboardInterrupt:
        pytest.fail("the backend's error was taken for a stop")


def test_a_backend_error_without_a_stop_is_answered_by_the_exact_solver():
    policy = Fallback(QP, Raising(None), make_backend("exact", QP))
    with stops.stopping_on_signals():
        res, outcome, _ = _solved(policy)
    assert outcome == QPStatus.RAISED and res.solver == "exact"
    np.testing.assert_allclose(res.u, [1.0, -0.5], atol=1e-12)


def test_a_stop_caught_before_the_solve_does_not_count_again():
    """A caller that caught a Ctrl-C and went on (a notebook): a later backend error is a backend error."""
    policy = Fallback(QP, Raising(None), make_backend("exact", QP))
    with stops.stopping_on_signals():
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
        res, outcome, _ = _solved(policy)
    assert outcome == QPStatus.RAISED and res.solver == "exact"
    np.testing.assert_allclose(res.u, [1.0, -0.5], atol=1e-12)
