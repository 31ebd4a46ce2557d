"""validate() and the fallback policy reject wrong answers for the right reason (gmt_mpc/qp/problem.py, policy.py).

The answers here pass the KKT test on purpose (the unconstrained optimum with zero multipliers is
stationary, dual feasible and complementary), so only the violation test can reject them, row by row.
"""

import numpy as np
import pytest

import gmt_mpc as g
from gmt_mpc.qp import ExactSolver, ParametricQP
from gmt_mpc.qp.policy import Fallback
from gmt_mpc.qp.problem import VALIDATION_TOL, QPData, QPResult, QPStatus, validate

# a box |u_j| <= 1 in two inputs: rows u0 <= 1, -u0 <= 1, u1 <= 1, -u1 <= 1
A = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
B = np.ones(4)


def box_qp(target, hard=()):
    """min 1/2 |u - target|^2 over the box: H = I, f = -target."""
    return QPData(np.eye(2), -np.asarray(target, dtype=float), A, B, hard)


def answer(u, lam=None, status=QPStatus.OPTIMAL, dropped=()):
    return QPResult(u=np.asarray(u, dtype=float), status=status, slack=0.0, active=(),
                    multipliers=None if lam is None else np.asarray(lam, dtype=float), solver="test", dropped=dropped)


@pytest.mark.parametrize("row", range(4))
@pytest.mark.parametrize("with_multipliers", [True, False])
def test_the_unconstrained_optimum_is_rejected_for_each_row_it_breaks(row, with_multipliers):
    target = 2.0 * A[row]  # outside the box through row `row` only, by 1
    qp = box_qp(target)
    res = validate(answer(target, np.zeros(4) if with_multipliers else None), qp)
    assert res.kkt_residual == 0.0  # stationary with zero multipliers: only the violation can reject it
    assert res.validated is False
    assert res.max_violation == 1.0 and res.primal_residual == 1.0


@pytest.mark.parametrize("row", range(4))
def test_the_optimum_with_its_multiplier_is_accepted(row):
    target = 2.0 * A[row]
    lam = np.zeros(4)
    lam[row] = 1.0  # H u + f + A' lam = A_row - 2 A_row + A_row = 0
    res = validate(answer(A[row], lam), box_qp(target))
    assert res.validated is True and res.max_violation == 0.0 and res.kkt_residual == 0.0


@pytest.mark.parametrize("row", range(4))
def test_violation_tolerance_is_relative_to_b(row):
    """Within tol (1 + max|b|) = 2e-6 a row may be broken; past it, not. The KKT residual of these answers
    (the shift over 1 + |f| + |H u| = 4) stays below tol, so the violation test alone decides."""
    target = 2.0 * A[row]
    lam = np.zeros(4)
    lam[row] = 1.0
    for shift, ok in ((1.5e-6, True), (2.5e-6, False)):
        res = validate(answer(A[row] * (1 + shift), lam), box_qp(target))
        assert res.kkt_residual < VALIDATION_TOL
        assert res.max_violation == pytest.approx(shift, rel=1e-9)
        assert res.validated is ok, (shift, res)


def test_dropped_rows_do_not_count_and_kept_ones_do():
    """A row with no input (A_j = 0) broken whatever u is, and reported dropped, does not fail an answer."""
    a = np.vstack([A, np.zeros(2)])
    qp = QPData(np.eye(2), np.zeros(2), a, np.r_[B, -1.0])
    assert validate(answer([0.0, 0.0], np.zeros(5), dropped=(4,)), qp).validated is True
    assert validate(answer([0.0, 0.0], np.zeros(5)), qp).validated is False


def test_failed_non_finite_and_wrong_status():
    qp = box_qp([0.5, 0.5])
    good = validate(answer([0.5, 0.5], np.zeros(4), status=QPStatus.FAILED), qp)
    assert good.validated is False and good.max_violation == 0.0 and good.kkt_residual == 0.0  # a false alarm
    assert validate(answer([np.nan, 0.5], np.zeros(4)), qp).validated is False
    assert validate(answer([np.inf, 0.5], np.zeros(4)), qp).validated is False
    off = validate(answer([0.4, 0.5], np.zeros(4)), qp)  # feasible, not optimal
    assert off.validated is False and off.kkt_residual == pytest.approx(0.1 / 2.0)  # over 1 + max|f| + max|H u|


def test_softened_answers_must_meet_the_hard_rows_only():
    """Rows 0, 1 hard (|u0| <= 1), rows 2, 3 soft: a softened answer may break the soft ones."""
    qp = box_qp([0.0, 5.0], hard=(0, 1))
    assert validate(answer([1.0, 3.0], status=QPStatus.SOFTENED), qp).validated is True
    inside = validate(answer([1.0 + 1.5e-6, 3.0], status=QPStatus.SOFTENED), qp)  # tol (1 + |b_hard|) = 2e-6
    assert inside.validated is True and inside.max_violation == pytest.approx(1.5e-6)
    broken = validate(answer([-1.0 - 2.5e-6, 3.0], status=QPStatus.SOFTENED), qp)
    assert broken.validated is False and broken.max_violation == pytest.approx(2.5e-6)
    assert validate(answer([np.nan, 3.0], status=QPStatus.SOFTENED), qp).validated is False


class Unconstrained:
    """A backend that ignores every row: the unconstrained optimum, zero multipliers, 'optimal'."""

    name = "unconstrained"

    def __init__(self, qp):
        self.qp = qp

    def solve(self, x):
        d = self.qp.instance(x)
        u = np.linalg.solve(d.H, -d.f)
        return QPResult(u=u, status=QPStatus.OPTIMAL, slack=0.0, active=(), multipliers=np.zeros(d.A.shape[0]),
                        solver=self.name)


def test_fallback_replaces_an_answer_that_ignores_the_bound():
    """On eq. (50) with the output bound active, the unconstrained answer is replaced by the exact one."""
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=10, N=3, Q=[30, 10, 30], R=1.0)
    qp = mpc.constraint_qp
    x = np.array([-1.95, -2.0, 0.0, -2.0])
    exact = ExactSolver(qp)
    ref = exact.solve(x)
    assert ref.status == QPStatus.OPTIMAL and ref.active  # the bound is active
    res, outcome, _ = Fallback(qp, Unconstrained(qp), exact).solve(x)
    assert outcome == QPStatus.INVALID
    np.testing.assert_array_equal(res.u, ref.u)
    positions = mpc.predict(x[:3], res.u)[:, 0]
    assert positions.min() >= -2.0 - 1e-9


def test_fallback_keeps_a_correct_answer():
    qp = ParametricQP(H=np.eye(2), A=A, F_q=-np.array([[0.5], [0.2]]), B_q=B[:, None])
    exact = ExactSolver(qp)
    res, outcome, _ = Fallback(qp, Unconstrained(qp), exact).solve(np.ones(1))  # inside the box: right
    assert outcome == QPStatus.OPTIMAL and res.solver == "unconstrained"
    np.testing.assert_allclose(res.u, [0.5, 0.2])
