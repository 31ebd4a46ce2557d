"""The NMPC's deadline is pre-emptive where the solver allows it (a reviewer's finding: a long solve had been
counted late only after it returned): IPOPT and sqpmethod are cut at the first iteration that ends after the
step's deadline, a fallback started before it is cut at the same deadline, the real-time iteration does not
retry a failed QP after it; a run with every solve cut completes and counts each step."""

import math

import numpy as np
import pytest

from gmt_mpc import build
from gmt_mpc.metrics import summarise
from gmt_mpc.nmpc import Outcome
from gmt_mpc.nmpc import solver as nsolver
from gmt_mpc.nmpc.ocp import FovOCP, InputLimits, inputs_of
from gmt_mpc.sim.loop import simulate

TS, P, G = 0.1, 10, 9.81
TAN = math.tan(math.radians(30))
LIMITS = InputLimits(3.9, 15.7, 0.4, 0.4)


@pytest.fixture(scope="module")
def problem():
    return FovOCP(TS, P, (30.0, 10.0, 30.0), (30.0, 10.0, 0.0), 1.0, (TAN, TAN), (0.415, 0.415), LIMITS, G, 1e4)


#: a far, constrained start: 1 m off-centre at 1 m, the target accelerating (IPOPT needs ~20 iterations)
FAR = np.array([0.9, -0.5, 1.0, 0.0, 0.5, -0.3, 0.0, 0.0, 0.0, -1.0, 0.5, 0.0, -0.3, 0.5])
NEAR = np.array([0.3, -0.2, 3.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.3, 2.8])  # the same yaw


@pytest.mark.parametrize("name", ["ipopt", "sqpmethod:piqp"])
def test_a_solve_past_the_deadline_is_cut_and_the_shifted_plan_applied(problem, name):
    s = nsolver.NMPCSolver(problem, name, {}, math.inf, 200, 1e-8)
    assert s.step(NEAR).outcome == Outcome.OK
    plan = s.last_x[:3 * P].reshape(P, 3)
    full = nsolver.NMPCSolver(problem, name, {}, math.inf, 200, 1e-8).step(FAR)
    assert full.iterations >= 3  # uncut, this start takes several iterations
    s.deadline_s = 0.0  # passed before the first iteration ends
    move = s.step(FAR)
    assert move.outcome == Outcome.LATE and move.iterations <= 1
    assert s.solver.stats()["return_status"] == "User_Requested_Stop"
    np.testing.assert_array_equal(move.u, inputs_of(plan[1]))


def test_a_fallback_started_before_the_deadline_is_cut_at_it(problem, monkeypatch):
    """The solver fails before the deadline, the fallback (IPOPT) starts and is cut at the step's deadline,
    not given a deadline of its own: the step is late, after at most one of IPOPT's iterations."""
    s = nsolver.NMPCSolver(problem, "sqpmethod:piqp", {}, math.inf, 50, 1e-8, fallback=["ipopt"])
    checks = []

    def passed():  # the chain's check before the fallback says "not yet"; IPOPT's first callback says "passed"
        checks.append(1)
        return len(checks) > 1

    class Failing:  # a solver that fails at once, without asking the deadline
        def __call__(self, **args):
            return {}

        def stats(self):
            return {"success": False, "iter_count": 1}

    s.chain[0] = (Failing(), True)
    monkeypatch.setattr(s.deadline, "passed", passed)
    s.deadline_s = 1.0
    move = s.step(FAR)
    fallback = s.chain[1][0]
    assert fallback.stats()["return_status"] == "User_Requested_Stop" and fallback.stats()["iter_count"] == 0
    assert move.outcome == Outcome.FAILED  # no answer (the clock itself had not passed 1 s)
    assert len(checks) == 2


def test_the_real_time_iteration_does_not_retry_a_failed_qp_after_the_deadline(problem, monkeypatch):
    s = nsolver.NMPCSolver(problem, "sqp-rti:qpoases", {}, math.inf, 1, 1e-8, fallback=[])
    rti = s.solver
    calls = []

    def fail(qp):
        calls.append(1)
        return {"x": np.zeros(problem.nx), "lam_a": np.zeros(9 * P), "lam_x": np.zeros(problem.nx)}, False

    monkeypatch.setattr(rti, "_solve", fail)
    first = rti.conic
    s.deadline_s = 0.0
    assert s.step(NEAR).outcome == Outcome.LATE
    assert calls == [1] and rti.conic is first  # no fresh solver, no second QP
    s.deadline_s = math.inf
    assert s.step(NEAR).outcome == Outcome.FAILED
    assert calls == [1, 1, 1] and rti.conic is not first  # before the deadline: retried on a fresh solver


def test_a_run_with_every_solve_cut_completes_and_counts_each_step():
    sc = build.load("paper-nominal", ['vehicles=["proposed", "nmpc-fov"]', "duration_s=2.0",
                                      'nmpc.solver="sqpmethod:piqp"', "nmpc.max_iter=200", "nmpc.tolerance=1e-12",
                                      "nmpc.deadline_fraction=1e-9"])
    run = simulate(sc, progress=False)
    v = summarise(run)["vehicles"]["nmpc-fov"]
    assert v["nlp_solves"] == 20 and v["nlp_deadline_misses"] == 20 and v["nlp_iterations"]["max"] <= 1
    assert v["fov_retention"] == 1.0  # the plan, then the safe input, flew the 2 s
