"""The exact solver's soft phase and its edges (round eight, issue 16): the least-violation LP's set-up (which
soft rows a box of hard bounds lets break, its scaling, the hard rows it passes as rows), the cutting planes'
failure paths and their second pass, the record's row-by-row feasibility test, the clip into the hard
bounds, and two kernels (least_violation, primal_active_set) on hand-derived cases.

Every expected value is derived by hand in the test's docstring, or checked against SciPy's linprog (an
LP solver of its own) where the answer is a least total violation. A few tests make a kernel report a
failure (monkeypatch) to reach the paths that a cycling active-set method takes, which small QPs never do.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import sparse
from scipy.optimize import linprog

import gmt_mpc.qp.exact as exact
from gmt_mpc.qp.exact import ExactSolver
from gmt_mpc.qp.kernels import TOL, highs, least_violation, primal_active_set
from gmt_mpc.qp.problem import ParametricQP, QPStatus

METHODS = ("regions", "nnls")


def total_violation(a: np.ndarray, b: np.ndarray, u: np.ndarray) -> float:
    return float(np.maximum(a @ u - b, 0.0).sum())


def least_total_violation(a_s: np.ndarray, b_s: np.ndarray, a_h: np.ndarray, b_h: np.ndarray) -> float:
    """min sum max(0, a_s u - b_s) over a_h u <= b_h, by SciPy's linprog (u free, one slack per soft row)."""
    n, ns = a_s.shape[1], a_s.shape[0]
    ref = linprog(np.r_[np.zeros(n), np.ones(ns)],
                  A_ub=np.block([[a_s, -np.eye(ns)], [a_h, np.zeros((a_h.shape[0], ns))]]),
                  b_ub=np.r_[b_s, b_h], bounds=[(None, None)] * n + [(0.0, None)] * ns, method="highs")
    assert ref.status == 0
    return float(ref.fun)


# -- least_violation: a general hard row beside input bounds ------------------------------------------------
def test_least_violation_keeps_each_general_hard_rows_own_bound():
    """Hard u1 <= 1 (an input bound, passed to HiGHS as a column bound) and u1 + u2 <= 0.5 (a general row,
    passed as a row); soft u1 >= 3 and u2 >= 3. The violation 6 - u1 - u2 is least, 5.5, on u1 + u2 = 0.5:
    the general row's own bound 0.5, not the input bound's 1 (which would allow 5)."""
    a_h, b_h = np.array([[1.0, 0.0], [1.0, 1.0]]), np.array([1.0, 0.5])
    a_s, b_s = -np.eye(2), np.array([-3.0, -3.0])
    u = least_violation(a_s, b_s, a_h, b_h, 2, highs())
    assert u is not None
    assert np.all(a_h @ u <= b_h + 1e-12)
    assert total_violation(a_s, b_s, u) == pytest.approx(5.5, abs=1e-12)
    assert least_total_violation(a_s, b_s, a_h, b_h) == pytest.approx(5.5, abs=1e-9)


# -- the record's row-by-row test of a soft answer -----------------------------------------------------------
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(("e", "status"), [(0.7e-9, QPStatus.OPTIMAL), (1.5e-9, QPStatus.SOFTENED)])
def test_a_soft_answer_within_the_row_tolerance_of_every_row_is_optimal(method, e, status):
    """Soft 0.01 u1 >= e and 0.01 u2 >= e (rows -0.01 u_i <= -e), hard u1 + u2 <= 0, H = I, f = 0: the rows
    are inconsistent by 2 e. The least violation 2 e is met on u1 + u2 = 0 with u_i <= 100 e; the least
    cost there is u = 0, where each soft row misses by e. The LP's answer is a vertex, (100 e, -100 e),
    where one row misses by 2 e > TOL (1 + |b|) (about 1e-9): so the soft phase answers, and its record
    tests the rows one by one, as rows_hold does: e = 0.7e-9 is within the tolerance of each row (status
    optimal, slack 0), e = 1.5e-9 is not (softened, slack e). The parameter x = 1 has size 1, which the
    solver does not rescale."""
    qp = ParametricQP(H=np.eye(2), A=np.array([[-0.01, 0.0], [0.0, -0.01], [1.0, 1.0]]), F_q=np.zeros((2, 1)),
                      B_q=np.array([[-e], [-e], [0.0]]), hard=(2,))
    r = ExactSolver(qp, method).solve(np.array([1.0]))
    assert r.status == status
    np.testing.assert_allclose(r.u, [0.0, 0.0], atol=1e-12)
    assert r.slack == (0.0 if status == QPStatus.OPTIMAL else pytest.approx(e, rel=1e-6))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(("e", "status"), [(1.5e-9, QPStatus.OPTIMAL), (3e-9, QPStatus.SOFTENED)])
def test_the_row_tolerance_of_a_soft_answer_is_relative_to_the_rows_bound(method, e, status):
    """As above with rows of bound about 1: soft 0.01 u1 >= 1 + e and 0.01 u2 >= -1 + e, hard u1 + u2 <= 0,
    f = (-100, 100) (the free optimum (100, -100)). The least violation 2 e is met on u1 + u2 = 0 with
    100 - 100 e <= u1 <= 100 + 100 e, and the least cost there is (100, -100), where each row misses by e;
    the LP's vertex puts 2 e on one row, beyond its tolerance TOL (1 + |b|) = 2e-9 for e = 1.5e-9. So
    e = 1.5e-9 is within that tolerance of each row (optimal: the 1 + |b| of rows_hold, about 2 TOL), and
    e = 3e-9 is not (softened, slack e)."""
    qp = ParametricQP(H=np.eye(2), A=np.array([[-0.01, 0.0], [0.0, -0.01], [1.0, 1.0]]),
                      F_q=np.array([[-100.0], [100.0]]), B_q=np.array([[-1.0 - e], [1.0 - e], [0.0]]), hard=(2,))
    r = ExactSolver(qp, method).solve(np.array([1.0]))
    assert r.status == status
    np.testing.assert_allclose(r.u, [100.0, -100.0], rtol=0.0, atol=1e-10)
    assert r.slack == (0.0 if status == QPStatus.OPTIMAL else pytest.approx(e, rel=1e-6))


@pytest.mark.parametrize("method", METHODS)
def test_inconsistent_hard_bounds_fail_with_the_slack_of_the_soft_rows_only(method):
    """Hard u <= -1 and u >= 1 cross: no input meets them, the LP has no answer, and the record is failed
    (the module docstring). Its u is the unconstrained optimum (0) clipped into the bounds in turn (to -1,
    then to 1); its slack is the largest violation of a soft row (QPResult): the soft row u <= 5 holds
    there, so 0 (the hard row u <= -1, broken by 2, is not a soft row)."""
    qp = ParametricQP(H=np.eye(1), A=np.array([[1.0], [-1.0], [1.0]]), F_q=np.zeros((1, 1)),
                      B_q=np.array([[-1.0], [-1.0], [5.0]]), hard=(0, 1))
    r = ExactSolver(qp, method).solve(np.array([1.0]))
    assert r.status == QPStatus.FAILED
    assert r.u.tolist() == [1.0] and r.slack == 0.0


@pytest.mark.parametrize("method", METHODS)
def test_a_parameter_overflowing_f_alone_gives_the_overflow_record(method):
    """No rows, f = (1e308, 1e308) x overflows to inf at x = (1, 1) while b (empty) is finite: the answer
    would be u = -inf, so the record is the overflow's (failed, NaN inputs, message 'overflow')."""
    qp = ParametricQP(H=np.eye(1), A=np.zeros((0, 1)), F_q=np.array([[1e308, 1e308]]), B_q=np.zeros((0, 2)))
    with np.errstate(all="ignore"):
        r = ExactSolver(qp, method).solve(np.array([1.0, 1.0]))
    assert r.status == QPStatus.FAILED and r.message == "overflow" and np.isnan(r.u).all()


def _far_optimum_qp() -> ParametricQP:
    """min 1/2 u^2 - 1e7 u subject to u <= 0, and a row with no input, 0 <= -1 (dropped, broken by 1)."""
    return ParametricQP(H=np.eye(1), A=np.array([[1.0], [0.0]]), F_q=np.array([[-1e7]]),
                        B_q=np.array([[0.0], [-1.0]]))


def test_a_feasible_qp_that_ldp_takes_for_infeasible_is_the_optimum_beside_a_broken_dropped_row():
    """The QP above: u = 0 with the row active, multiplier 1e7 (stationarity u - 1e7 + lambda = 0),
    softened with slack 1 for the dropped row. The optimum is 1e7 from the unconstrained one, so LDP's
    residual (about 1 / (1 + |z|^2)) is below its infeasibility threshold, and the nnls method's soft phase
    answers: its LP's input meets the kept row, so the answer is the ordinary optimum from it, with its
    active rows and multipliers (_soften's docstring), not the cutting planes' (active (), multipliers 0)."""
    r = ExactSolver(_far_optimum_qp(), "nnls").solve(np.array([1.0]))
    assert r.status == QPStatus.SOFTENED and r.slack == 1.0 and r.dropped == (1,)
    assert r.u.tolist() == [0.0] and r.active == (0,)
    np.testing.assert_allclose(r.multipliers, [1e7, 0.0], rtol=1e-12)


# -- the soft phase under partial boxes of hard bounds ------------------------------------------------------
def _partial_box_qp(lower: tuple[int, ...], upper: tuple[int, ...]) -> ParametricQP:
    """Three inputs, hard bounds u_j >= -1 (j in lower) and u_j <= 1 (j in upper), soft u1 + u2 >= 10."""
    rows = [-np.eye(3)[j] for j in lower] + [np.eye(3)[j] for j in upper]
    hard = tuple(range(len(rows)))
    A = np.vstack([*rows, [-1.0, -1.0, 0.0]])
    B_q = np.r_[np.ones(len(rows)), -10.0][:, None]
    return ParametricQP(H=np.eye(3), A=A, F_q=np.zeros((3, 1)), B_q=B_q, hard=hard)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(("lower", "upper"), [((0, 1), (0, 1)), ((0, 1), (0, 1, 2)), ((0, 1, 2), (0, 1)),
                                              ((0, 1, 2), (0, 1, 2)), ((), (0, 1))])
def test_the_soft_phase_under_full_and_partial_boxes(method, lower, upper):
    """Soft u1 + u2 >= 10 with u1, u2 <= 1 (u3 bounded or not): the least violation 8 is met only at
    u1 = u2 = 1, and the least norm puts u3 = 0. The same for every layout of the bounds: a box on some
    inputs, on some inputs from below and all from above, the converse, a full box, upper bounds only."""
    qp = _partial_box_qp(lower, upper)
    r = ExactSolver(qp, method).solve(np.array([1.0]))
    assert r.status == QPStatus.SOFTENED
    np.testing.assert_allclose(r.u, [1.0, 1.0, 0.0], atol=1e-9)
    assert r.u[0] <= 1.0 and r.u[1] <= 1.0  # exactly
    assert r.slack == pytest.approx(8.0, rel=1e-12)


# -- which soft rows the box lets break ---------------------------------------------------------------------
@pytest.mark.parametrize("method", METHODS)
def test_rows_that_cannot_break_do_not_hide_one_that_can(method):
    """Box u in [1, 2]^2; soft u1 + u2 >= 5 (its largest value in the box, -2, is above its bound -5: it can
    break) and 10 u1 >= 0 and u1 + u2 >= 0 (largest values -10 and -2, below their bounds 0: they hold in
    the whole box). The least violation is 1, only at u = (2, 2)."""
    A = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [-1.0, -1.0], [-10.0, 0.0], [-1.0, -1.0]])
    B_q = np.array([[2.0], [2.0], [-1.0], [-1.0], [-5.0], [0.0], [0.0]])
    qp = ParametricQP(H=np.eye(2), A=A, F_q=np.zeros((2, 1)), B_q=B_q, hard=(0, 1, 2, 3))
    r = ExactSolver(qp, method).solve(np.array([1.0]))
    assert r.status == QPStatus.SOFTENED
    np.testing.assert_allclose(r.u, [2.0, 2.0], atol=1e-9)
    assert r.slack == pytest.approx(1.0, rel=1e-9)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("loose", [1, 3])
def test_loose_rows_that_cannot_break_leave_the_least_violation_exact(method, loose):
    """A full box -4 <= u <= 4, soft u >= 5 and one or three rows u <= 1e12 ("no bound", as a loose output
    bound is written): no input in the box can break the loose rows, and the least violation is 1, at
    u = 4 only (slack 1). Beside rows of size 1e12, HiGHS's absolute tolerances would not see the row of
    size 1, which the soft phase's LP therefore leaves out (its comment)."""
    A = np.vstack([[1.0], [-1.0], [-1.0], np.ones((loose, 1))])
    B_q = np.r_[4.0, 4.0, -5.0, np.full(loose, 1e12)][:, None]
    qp = ParametricQP(H=np.eye(1), A=A, F_q=np.zeros((1, 1)), B_q=B_q, hard=(0, 1))
    r = ExactSolver(qp, method).solve(np.array([1.0]))
    assert r.status == QPStatus.SOFTENED
    assert r.u.tolist() == [4.0] and r.slack == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_a_row_that_can_break_only_near_a_lower_bound_below_one(method):
    """Box u in [0.5, 1]; soft u >= 0.75 (largest value of -u in the box: -0.5 > -0.75, it can break) and
    0.5 u <= 0.15. The total violation max(0, 0.75 - u) + max(0, 0.5 u - 0.15) is 0.6 - 0.5 u on
    [0.5, 0.75] and 0.5 u - 0.15 beyond: least, 0.225, only at u = 0.75 (where the slack is 0.225). Left
    out of the LP, the first row would leave u = 0.5 (total 0.35)."""
    A = np.array([[1.0], [-1.0], [-1.0], [0.5]])
    qp = ParametricQP(H=np.eye(1), A=A, F_q=np.zeros((1, 1)), B_q=np.array([[1.0], [-0.5], [-0.75], [0.15]]),
                      hard=(0, 1))
    r = ExactSolver(qp, method).solve(np.array([1.0]))
    assert r.status == QPStatus.SOFTENED
    assert r.u[0] == pytest.approx(0.75, abs=1e-9)
    assert r.slack == pytest.approx(0.225, rel=1e-9)


@pytest.mark.parametrize("method", METHODS)
def test_a_soft_qp_beyond_highs_infinite_bound_is_scaled(method):
    """Box 0 <= u <= x, soft u >= 3 x and u >= 2 x (two soft rows, two hard rows): u = x, slack 2 x, for
    x = 1 and for x = 2^70 (about 1.2e21, past the 1e20 that HiGHS reads as infinite): the QP is homogeneous
    in x, and the soft phase divides its LP by a power of two near the rows' typical size."""
    qp = ParametricQP(H=np.eye(1), A=np.array([[1.0], [-1.0], [-1.0], [-1.0]]), F_q=np.zeros((1, 1)),
                      B_q=np.array([[1.0], [0.0], [-3.0], [-2.0]]), hard=(0, 1))
    solver = ExactSolver(qp, method)
    for x in (1.0, 2.0**70):
        r = solver.solve(np.array([x]))
        assert r.status == QPStatus.SOFTENED
        assert r.u[0] == x and r.slack == pytest.approx(2.0 * x, rel=1e-12)


# -- the clip of a region's answer into a full box ----------------------------------------------------------
def test_a_regions_answer_is_clipped_into_a_full_box_exactly():
    """u in [-x2, x1] (a full box: each input has both bounds), min 1/2 u^2 - x3 u: the free optimum
    x3 = 0.5 - 1e-13 is below the lower bound 0.5 by less than the region test's tolerance, so the region
    with no active row holds; its u is then clipped into the bound: 0.5 exactly (the docstring: hard simple
    bounds hold exactly). The same for the upper bound."""
    qp = ParametricQP(H=np.eye(1), A=np.array([[1.0], [-1.0]]), F_q=np.array([[0.0, 0.0, -1.0]]),
                      B_q=np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), hard=(0, 1))
    solver = ExactSolver(qp)
    r = solver.solve(np.array([1.0, -0.5, 0.5 - 1e-13]))
    assert r.message == "region" and r.u.tolist() == [0.5]
    r = solver.solve(np.array([0.5, 1.0, 0.5 + 1e-13]))
    assert r.message == "region" and r.u.tolist() == [0.5]


# -- primal_active_set on rows of small norm ---------------------------------------------------------------
def test_primal_active_set_blocks_on_a_row_of_small_norm():
    """min 1/2 u^2 - 5 u subject to 1e-6 u <= 1e-6 (u <= 1, scaled down), from u = 0: the step towards
    u = 5 is blocked by the row at u = 1, which becomes active with multiplier 4 / 1e-6 (stationarity
    u - 5 + 1e-6 lambda = 0)."""
    u, lam, ok = primal_active_set(np.eye(1), np.array([-5.0]), np.array([[1e-6]]), np.array([1e-6]),
                                   np.zeros(1))
    assert ok
    assert u[0] == pytest.approx(1.0, abs=1e-12)
    assert lam[0] == pytest.approx(4e6, rel=1e-9)


# -- the cutting planes' failures and their second pass ----------------------------------------------------
@pytest.mark.parametrize("method", METHODS)
def test_past_max_cuts_the_soft_answer_is_failed(method, monkeypatch):
    """The problem of the partial-box test (least violation 8 at u = (1, 1, 0)): from the least-norm input
    inside the hard rows, u = 0 (violation 10), it takes a cut to reach the least violation. With
    MAX_CUTS = 1 no pass can settle, and the status is failed (the module docstring); with 2 it is the
    answer."""
    qp = _partial_box_qp((0, 1), (0, 1))
    monkeypatch.setattr(exact, "MAX_CUTS", 1)
    assert ExactSolver(qp, method).solve(np.array([1.0])).status == QPStatus.FAILED
    monkeypatch.setattr(exact, "MAX_CUTS", 2)
    r = ExactSolver(qp, method).solve(np.array([1.0]))
    assert r.status == QPStatus.SOFTENED
    np.testing.assert_allclose(r.u, [1.0, 1.0, 0.0], atol=1e-9)


@pytest.mark.parametrize("method", METHODS)
def test_an_unconverged_cutting_plane_qp_is_reported_failed(method, monkeypatch):
    """The primal active set made to report no convergence (as when it cycles on the degenerate cuts) in
    every cutting-plane QP: the soft phase reports a failure (never raises, solve's docstring)."""
    real = exact.primal_active_set

    def unconverged(*args, **kwargs):
        u, lam, _ = real(*args, **kwargs)
        return u, lam, False

    qp = _partial_box_qp((0, 1), (0, 1))
    solver = ExactSolver(qp, method)
    monkeypatch.setattr(exact, "primal_active_set", unconverged)
    assert solver.solve(np.array([1.0])).status == QPStatus.FAILED


@pytest.mark.parametrize("method", METHODS)
def test_the_second_pass_settles_within_the_tolerance(method, monkeypatch):
    """The cuts' first pass (no spread) made to fail, as when the active-set method cycles: the second,
    whose cuts get distinct slacks within the tolerance, answers. Its answer is exact to that tolerance
    (the module docstring): the least violation 8 (linprog's) to TOL (1 + V* + sum |b_S|), at the least-
    norm input u = (1, 1, 0) to as much."""
    real = ExactSolver._cuts
    spreads: list[float] = []

    def first_pass_fails(data, a_s, b_s, a_h, b_h, start, v_star, tol, spread):
        spreads.append(spread)
        if spread == 0.0:
            return start, np.zeros(a_h.shape[0]), False
        return real(data, a_s, b_s, a_h, b_h, start, v_star, tol, spread)

    monkeypatch.setattr(ExactSolver, "_cuts", staticmethod(first_pass_fails))
    qp = _partial_box_qp((0, 1), (0, 1))
    r = ExactSolver(qp, method).solve(np.array([1.0]))
    assert len(spreads) == 2 and spreads[1] > 0.0
    data = qp.instance(np.array([1.0]))
    soft, hard = [4], [0, 1, 2, 3]
    v_star = least_total_violation(data.A[soft], data.b[soft], data.A[hard], data.b[hard])
    tol = TOL * (1.0 + v_star + 10.0)
    assert r.status == QPStatus.SOFTENED
    assert total_violation(data.A[soft], data.b[soft], r.u) <= v_star + tol
    np.testing.assert_allclose(r.u, [1.0, 1.0, 0.0], atol=tol)


def test_an_unconverged_finish_is_failed_even_at_an_optimal_point(monkeypatch):
    """The QP of the far optimum (the nnls method's soft phase finishes the optimum from its LP's input by
    the primal active set), with the primal active set made to report no convergence while its point is
    the optimum: the record is failed ('ok only if it converged and meets the KKT conditions', _finish's
    docstring)."""
    real = exact.primal_active_set

    def unconverged(*args, **kwargs):
        u, lam, _ = real(*args, **kwargs)
        return u, lam, False

    solver = ExactSolver(_far_optimum_qp(), "nnls")
    monkeypatch.setattr(exact, "primal_active_set", unconverged)
    r = solver.solve(np.array([1.0]))
    assert r.status == QPStatus.FAILED and r.u.tolist() == [0.0]


# -- the robust path's answer through its region, beside a dropped row -------------------------------------
def test_the_regions_method_answers_as_the_nnls_method_beside_a_dropped_row():
    """Random strictly convex QPs (2 inputs, 4 rows and a row with no input, seeds 0-24), 6 parameters each:
    the regions method (cached regions, walks, and the robust path when a walk fails, whose set's region
    then answers) gives the nnls method's answer (the robust path alone): the same status, u to 1e-9, and
    the slack (the largest violation: at least the dropped row's, -b of that row; an optimal answer has a
    dropped row that holds and slack 0)."""
    robust = 0
    for seed in range(25):
        rng = np.random.default_rng(seed)
        m = rng.normal(size=(2, 2))
        A = np.vstack([rng.normal(size=(4, 2)), np.zeros((1, 2))])
        qp = ParametricQP(H=m @ m.T + 0.3 * np.eye(2), A=A, F_q=rng.normal(size=(2, 2)) * 3.0,
                          B_q=np.c_[rng.uniform(0.2, 1.0, 5), rng.normal(size=5) * 0.3])
        regions, nnls = ExactSolver(qp), ExactSolver(qp, "nnls")
        for x in rng.normal(size=(6, 2)):
            a, b = regions.solve(x), nnls.solve(x)
            assert a.status == b.status, (seed, x)
            np.testing.assert_allclose(a.u, b.u, rtol=1e-9, atol=1e-9)
            assert a.slack == pytest.approx(b.slack, rel=1e-9, abs=1e-12)
            assert a.dropped == (4,)
            broken = -(qp.B_q[4] @ x)  # the dropped row's violation
            assert a.slack >= broken and (a.status == QPStatus.OPTIMAL) <= (broken <= 0.0 and a.slack == 0.0)
        robust += regions.robust
    assert robust > 0


# -- a property of every softened answer: lexicographic, against linprog and a second QP solver ----------------
@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_every_softened_answer_is_the_lexicographic_optimum(scale):
    """Random QPs (2 or 3 inputs in a full box, 4 soft rows whose bounds the box cannot all meet, seeds 0-11)
    at parameters of size 1e-3, 1 and 1e3: each softened answer is inside the box exactly, its total soft
    violation is linprog's least V* (to 1e-9 of the rows' size), and its input is the least-cost one among
    those of violation V*: Clarabel's (an interior-point QP solver, through qpsolvers) on the QP in (u, s)
    min 1/2 u'Hu + f'u  s.t.  a_s u - s <= b_s, s >= 0, sum s <= V*, the box, to 1e-6 of the scale."""
    qpsolvers = pytest.importorskip("qpsolvers")
    if "clarabel" not in qpsolvers.available_solvers:
        pytest.skip("Clarabel is not installed")
    softened = 0
    for seed in range(12):
        rng = np.random.default_rng(seed)
        n, ns = int(rng.integers(2, 4)), 4
        m = rng.normal(size=(n, n))
        H = m @ m.T + 0.5 * np.eye(n)
        a_s = rng.normal(size=(ns, n))
        lo, hi = rng.uniform(0.2, 1.0, n), rng.uniform(0.2, 1.0, n)
        A = np.vstack([np.eye(n), -np.eye(n), a_s])
        B_q = np.r_[hi, lo, np.abs(a_s) @ np.maximum(lo, hi) * rng.uniform(-0.6, 0.3, ns) - 0.2][:, None]
        qp = ParametricQP(H=H, A=A, F_q=rng.normal(size=(n, 1)), B_q=B_q, hard=tuple(range(2 * n)))
        for method in METHODS:
            x = np.array([scale])
            r = ExactSolver(qp, method).solve(x)
            if r.status != QPStatus.SOFTENED:
                assert r.status == QPStatus.OPTIMAL
                continue
            softened += 1
            d = qp.instance(x)
            b_s, a_h, b_h = d.b[2 * n:], d.A[: 2 * n], d.b[: 2 * n]
            assert np.all(r.u <= hi * scale) and np.all(r.u >= -lo * scale)  # exactly
            v_star = least_total_violation(a_s, b_s, a_h, b_h)
            size = scale * (1.0 + np.abs(B_q).sum())
            assert total_violation(a_s, b_s, r.u) == pytest.approx(v_star, abs=1e-9 * size)
            P = np.zeros((n + ns, n + ns))
            P[:n, :n] = H
            G = np.block([[a_s, -np.eye(ns)], [np.zeros((ns, n)), -np.eye(ns)], [np.zeros((1, n)), np.ones((1, ns))],
                          [a_h, np.zeros((2 * n, ns))]])
            h = np.r_[b_s, np.zeros(ns), v_star, b_h]
            ref = qpsolvers.solve_qp(sparse.csc_matrix(P), np.r_[d.f, np.zeros(ns)], sparse.csc_matrix(G), h,
                                     solver="clarabel", tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
            assert ref is not None
            np.testing.assert_allclose(r.u, ref[:n], atol=1e-6 * scale)
    assert softened >= 6
