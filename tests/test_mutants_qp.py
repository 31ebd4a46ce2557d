"""qp/'s behaviours that its mutation run (tools/mutation.py qp) found untested: solve_qp's checks of H at
their tolerances, integer data, the overflow record, the warm-up and the fallback policy's answer."""

import importlib
import math
import sys
import time
from dataclasses import replace

import numpy as np
import pytest

import gmt_mpc as g
from gmt_mpc.errors import ParameterError
from gmt_mpc.qp import ExactSolver
from gmt_mpc.qp.exact import solve_qp
from gmt_mpc.qp.policy import Fallback
from gmt_mpc.qp.problem import ParametricQP, QPData, QPStatus, validate
from gmt_mpc.qp.registry import make_backend


def test_integer_data_solve_as_floats_by_hand():
    # min u1^2 + u2^2 - 2 u1 - 5 u2  s.t.  u1 + u2 <= 1: on the line, 4 u1 + 1 = 0, so u = (-1/4, 5/4)
    res = solve_qp([[2, 0], [0, 2]], [-2, -5], [[1, 1]], [1])
    assert res.status == QPStatus.OPTIMAL and res.active == (0,)
    np.testing.assert_allclose(res.u, [-0.25, 1.25], rtol=1e-12)
    np.testing.assert_allclose(res.multipliers, [2.5], rtol=1e-12)  # H u + f = (-5/2, -5/2) = -A' lambda
    same = solve_qp(np.array([[2.0, 0.0], [0.0, 2.0]]), [-2.0, -5.0], [[1.0, 1.0]], [1.0])
    np.testing.assert_array_equal(res.u, same.u)


@pytest.mark.parametrize(("H", "ok"), [
    # H = H' to 1e-12 relative and to 1e-12 max(1, max|H|) absolute; then H > 0 (not only >= 0)
    ([[2.0, 1.0 + 1e-13], [1.0, 2.0]], True), ([[2.0, 1.0 + 1e-8], [1.0, 2.0]], False),
    ([[1.0, 0.5e-12], [0.0, 1.0]], True), ([[1.0, 1e-10], [0.0, 1.0]], False),
    ([[0.5, 0.9e-12], [0.0, 0.5]], True), ([[0.5, 1.5e-12], [0.0, 0.5]], False),
    ([[1e6, 0.5e-6], [0.0, 1e6]], True), ([[1e6, 1e-5], [0.0, 1e6]], False),
    ([[1.0, 0.0], [0.0, 0.0]], False), ([[1.0, 1.0], [1.0, 1.0]], False),  # singular: eigenvalue 0
    ([[1.0, 0.0], [0.0, 1e-9]], True),
])
def test_h_symmetry_and_definiteness_at_their_tolerances(H, ok):
    args = (H, [0.0, 0.0], [[1.0, 0.0]], [1.0])
    if ok:
        assert solve_qp(*args).status == QPStatus.OPTIMAL
    else:
        with pytest.raises(ParameterError, match=r"^H must be symmetric positive definite$"):
            solve_qp(*args)


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning")
def test_an_overflowing_parameter_gives_the_failed_record():
    mpc = g.LinearMPC(g.ErrorModel(0.1, "euler"), P=3, N=2, Q=[500, 500, 1000], R=1.0)
    qp = mpc.qp(mpc.bounds(lower=1.0)[0])
    assert qp.dropped  # Euler: row 1 has no input in it
    res = ExactSolver(qp).solve(np.array([1e308, 1e308, 0.0, 1.0]))
    assert res.status == QPStatus.FAILED and res.message == "overflow" and res.solver == "exact"
    assert res.u.shape == (2,) and np.all(np.isnan(res.u))
    assert res.slack == math.inf and res.active == () and res.multipliers is None and res.dropped == qp.dropped


def test_warm_up_imports_what_the_robust_path_uses(monkeypatch):
    for module in ("scipy.linalg", "scipy.optimize"):
        monkeypatch.delitem(sys.modules, module, raising=False)
    ExactSolver.warm_up()
    assert "scipy.linalg" in sys.modules and "scipy.optimize" in sys.modules
    importlib.import_module("scipy.optimize")  # the real modules, usable


def test_fallback_answer_is_the_validated_backends_result():
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=10, N=3, Q=[30, 10, 30], R=1.0)
    qp = mpc.qp(mpc.bounds(lower=-2.0)[0])
    exact = ExactSolver(qp)
    policy = Fallback(qp, make_backend("daqp", qp, None), exact)
    x = np.array([-1.95, -2.0, 0.0, -2.0])
    res = policy.answer(x)
    assert res.solver == "daqp" and res.status == QPStatus.OPTIMAL
    np.testing.assert_allclose(res.u, exact.solve(x).u, rtol=1e-6, atol=1e-8)
    assert policy.solve(x)[1] == QPStatus.OPTIMAL


@pytest.mark.parametrize("name", ["H", "f", "A", "b"])
def test_non_numbers_in_any_argument_are_one_type_error(name):
    args = {"H": [[1.0, 0.0], [0.0, 1.0]], "f": [0.0, 0.0], "A": [[1.0, 0.0]], "b": [1.0]}
    args[name] = np.full(np.shape(args[name]), "x")
    with pytest.raises(g.ParameterTypeError, match=r"^H, f, A, b must be real arrays of matching sizes: "):
        solve_qp(**args)


def test_hard_row_indices_stop_at_the_last_row():
    args = ([[1.0, 0.0], [0.0, 1.0]], [0.0, 0.0], [[1.0, 0.0]], [1.0])
    assert solve_qp(*args, hard=(0,)).status == QPStatus.OPTIMAL
    with pytest.raises(ParameterError, match=r"^hard \(\(1,\)\) must hold row indices in 0\.\.0$"):
        solve_qp(*args, hard=(1,))


def test_explicit_law_names_its_hard_bounds_and_dropped_rows_by_hand():
    # Euler, P = 3, N = 2, one lower output bound, input bounds: x = [e, de, ie, lower, u_min, u_max]
    mpc = g.LinearMPC(g.ErrorModel(0.1, "euler"), P=3, N=2, Q=[500, 500, 1000], R=1.0)
    solver = ExactSolver(mpc.qp(mpc.bounds(lower=1.0, u_min=-1.0, u_max=1.0)[0]))
    law = solver.explicit(4096)
    assert law is not None
    x = np.array([0.3, -0.7, 0.1, 2.0, -0.4, 0.6])
    np.testing.assert_array_equal(np.sort(law.upper_vars), [0, 1])
    np.testing.assert_array_equal(np.sort(law.lower_vars), [0, 1])
    np.testing.assert_allclose(law.upper_map @ x, [0.6, 0.6], rtol=1e-15)
    np.testing.assert_allclose(law.lower_map @ x, [-0.4, -0.4], rtol=1e-15)
    # the first step's position e + Ts de has no input in it (Euler): its row is broken by lower - (e + Ts de)
    np.testing.assert_allclose(law.dropped_map @ x, [2.0 - (0.3 + 0.1 * -0.7)], rtol=1e-12)


class _Raising:
    """A backend that always raises (a crashed external solver)."""

    def solve(self, x):
        raise RuntimeError("backend crashed")


def test_fallback_replaces_a_raising_backend_and_times_the_call():
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=10, N=3, Q=[30, 10, 30], R=1.0)
    qp = mpc.qp(mpc.bounds(lower=-2.0)[0])
    exact = ExactSolver(qp)
    x = np.array([-1.95, -2.0, 0.0, -2.0])
    res, outcome, us = Fallback(qp, _Raising(), exact).solve(x)
    assert outcome == QPStatus.RAISED and res.solver == "exact"
    np.testing.assert_array_equal(res.u, exact.solve(x).u)
    policy = Fallback(qp, make_backend("daqp", qp, None), exact, deadline_us=10e6)  # 10 s: never late
    t0 = time.perf_counter_ns()
    res, outcome, us = policy.solve(x)
    wall_us = (time.perf_counter_ns() - t0) / 1e3
    assert outcome == QPStatus.OPTIMAL and res.solver == "daqp"
    assert 0.0 < us <= wall_us  # the backend's time, in microseconds


def test_a_late_answer_is_late_even_when_the_qp_is_infeasible():
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=10, N=3, Q=[30, 10, 30], R=1.0)
    layout = mpc.bounds(lower=-2.0, u_min=-0.1, u_max=0.1)[0]
    qp = mpc.qp(layout)
    exact = ExactSolver(qp)
    late = Fallback(qp, make_backend("daqp", qp, None), exact, deadline_us=0.0)  # every answer is late
    for x, status in ((np.array([-1.95, -2.0, 0.0, -2.0, -50.0, 50.0]), QPStatus.OPTIMAL),
                      (np.array([-1.95, -2.0, 0.0, -2.0, -0.1, 0.1]), QPStatus.SOFTENED)):
        res, outcome, _ = late.solve(x)
        assert outcome == QPStatus.LATE and res.solver == "exact" and res.status == status


def test_validation_estimates_the_multipliers_a_backend_does_not_give():
    # the hand QP above without its multipliers: NNLS on the active row gives lambda = 5/2, so it validates
    res = solve_qp([[2.0, 0.0], [0.0, 2.0]], [-2.0, -5.0], [[1.0, 1.0]], [1.0])
    data = QPData(np.diag([2.0, 2.0]), np.array([-2.0, -5.0]), np.array([[1.0, 1.0]]), np.array([1.0]), ())
    bare = replace(res, multipliers=None)
    assert bare.residuals(data)["stationarity"] == pytest.approx(0.0, abs=1e-12)
    assert validate(bare, data).validated
    # a u off the optimum along the active row: no multiplier cancels its gradient
    assert not validate(replace(bare, u=np.array([0.0, 1.0])), data).validated


@pytest.mark.parametrize(("gap", "active"), [(1.5e-7, True), (2.5e-7, False), (1e-3, False)])
def test_estimated_multipliers_count_a_row_active_within_1e_7_of_its_bound(gap, active):
    # min u^2/2 - 2u  s.t.  u <= 1 (b = 1: a row is active when u - 1 >= -1e-7 (1 + 1)); u = 1 - gap
    data = QPData(np.eye(1), np.array([-2.0]), np.eye(1), np.array([1.0]), ())
    res = replace(solve_qp(np.eye(1), [-2.0], np.eye(1), [1.0]), multipliers=None, u=np.array([1.0 - gap]))
    stationarity = res.residuals(data)["stationarity"]  # |u - 2 + lambda|: 0 with lambda = 1 + gap, else 1 + gap
    assert stationarity == (pytest.approx(0.0, abs=1e-12) if active else pytest.approx(1.0 + gap, rel=1e-9))


def test_rows_hold_within_1e_9_relative_to_each_bound():
    from gmt_mpc.qp.kernels import TOL, rows_hold

    for b, gap, holds in ((1.0, 0.5, True), (1.0, 0.75, True), (1.0, 1.25, False), (1e6, 0.5, True), (1e6, 1.5, False)):
        data = QPData(np.eye(1), np.zeros(1), np.eye(1), np.array([b]), ())
        u = np.array([b + gap * TOL * (1.0 + b)])  # A u - b = gap TOL (1 + |b|)
        assert rows_hold(data, np.array([0]), u) is holds, (b, gap)


def test_solve_u_clips_inputs_bounded_one_by_one_by_hand():
    # min |u|^2 / 2 + f'u  s.t.  u0 <= b (hard; u1 free): u = (min(-f0, b), -f1); parameter x = [f0, f1, b]
    qp = g.qp.ParametricQP(H=np.eye(2), A=np.array([[1.0, 0.0]]), F_q=np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
                           B_q=np.array([[0.0, 0.0, 1.0]]), hard=(0,))
    solver = ExactSolver(qp)
    for x in ([-2.0, -1.0, 1.0], [-3.0, 0.5, 0.5], [-0.2, 0.3, 1.0], [-2.5, 2.0, 2.0]):
        x = np.array(x)
        expected = [min(-x[0], x[2]), -x[1]]
        np.testing.assert_allclose(solver.solve(x).u, expected, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(solver.solve_u(x), expected, rtol=1e-12, atol=1e-15)  # the last set's map


@pytest.mark.parametrize(("b", "over", "ok"),
                         [(0.0, 0.5, True), (0.0, 1.5, False), (0.5, 0.9, True), (0.5, 1.2, False)])
def test_a_softened_answer_validates_on_its_hard_rows_to_tol_times_1_plus_max_b(b, over, ok):
    # hard row u <= b, broken by over * 1e-6 * (1 + |b|): within the tolerance (ok) or not
    data = QPData(np.eye(1), np.zeros(1), np.array([[1.0], [-1.0]]), np.array([b, -10.0]), (0,))
    res = g.qp.QPResult(u=np.array([b + over * 1e-6 * (1.0 + b)]), status=QPStatus.SOFTENED, slack=10.0, active=(),
                        multipliers=None, solver="test")
    assert validate(res, data).validated is ok


def test_validation_checks_complementarity():
    # min u^2/2 - u  s.t.  u <= 2: u = 1/2 with lambda = 1/2 is stationary and dual feasible, but the row is
    # slack by 3/2 with a positive multiplier (lambda g = -3/4): not a KKT point; u = 1, lambda = 0 is
    data = QPData(np.eye(1), np.array([-1.0]), np.eye(1), np.array([2.0]), ())
    res = g.qp.QPResult(u=np.array([0.5]), status=QPStatus.OPTIMAL, slack=0.0, active=(), multipliers=np.array([0.5]),
                        solver="test")
    assert res.residuals(data) == {"stationarity": 0.0, "primal": 0.0, "dual": 0.0, "complementarity": 0.75}
    assert not validate(res, data).validated
    assert validate(replace(res, u=np.array([1.0]), multipliers=np.array([0.0])), data).validated
    # u = 3/2 with lambda = -1/2 is stationary but its multiplier is negative: dual infeasible by 1/2
    negative = replace(res, u=np.array([1.5]), multipliers=np.array([-0.5]))
    assert negative.residuals(data) == {"stationarity": 0.0, "primal": 0.0, "dual": 0.5, "complementarity": 0.25}
    assert not validate(negative, data).validated


class _Garbage:
    """A backend that answers a wrong u and calls it optimal."""

    def __init__(self, qp):
        self.n = qp.H.shape[0]

    def solve(self, x):
        return g.qp.QPResult(u=np.full(self.n, 1e3), status=QPStatus.OPTIMAL, slack=0.0, active=(), multipliers=None,
                             solver="garbage")


def test_fallback_trusts_only_the_exact_solver_itself():
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=10, N=3, Q=[30, 10, 30], R=1.0)
    qp = mpc.qp(mpc.bounds(lower=-2.0)[0])
    exact = ExactSolver(qp)
    x = np.array([-1.95, -2.0, 0.0, -2.0])
    own = Fallback(qp, exact, exact)
    assert own.trusted is True and own.answer == exact.solve  # its own answer, unvalidated
    garbage = Fallback(qp, _Garbage(qp), exact)  # no deadline: still validated
    assert garbage.trusted is False
    res = garbage.answer(x)
    assert res.solver == "exact" and garbage.solve(x)[1] == QPStatus.INVALID
    np.testing.assert_array_equal(res.u, exact.solve(x).u)


@pytest.mark.parametrize(("f", "u", "lam", "holds"), [
    (-3.0, 2.0, 1.0, True),  # min u^2/2 - 3u, u <= 2: active, u - 3 + lambda = 0
    (-1.0, 1.0, 0.0, True),  # min u^2/2 - u: inactive, lambda = 0
    (-1.0, 0.5, 0.5, False),  # stationary, but a positive multiplier on a slack row
    (-1.0, 1.5, -0.5, False),  # stationary, but a negative multiplier
    (-3.0, 2.5, 0.5, False),  # stationary, but the row is broken
    (-3.0, 2.0, 0.5, False),  # feasible, complementary, not stationary
    # the stationarity tolerance is 1e-9 (1 + max|f| + max|H u|) = 6e-9 here
    (-3.0, 2.0, 1.0 + 4e-9, True), (-3.0, 2.0, 1.0 + 6.5e-9, False), (-3.0, 2.0, 1.0 + 8e-9, False),
    (-1.0, 1.0, -1e-9 * 3.0, True),  # a multiplier of exactly -1e-9 (1 + 1 + 1) on a slack row counts as >= 0
    # |f| and |H u| below 1 count as they are: 1e-9 (1 + 0.5 + 0.25) = 1.75e-9 for u <= 1/4 active
    (-0.5, 0.25, 0.25 + 1.5e-9, True), (-0.5, 0.25, 0.25 + 2e-9, False),
])
def test_kkt_holds_by_hand(f, u, lam, holds):
    from gmt_mpc.qp.kernels import kkt_holds

    b = 0.25 if f == -0.5 else 2.0
    data = QPData(np.eye(1), np.array([f]), np.eye(1), np.array([b]), ())
    assert kkt_holds(data, np.array([0]), np.array([u]), np.array([lam])) is holds


# -- the robust path's recovery, solve_last, the deadline's boundary (qp's fourth mutation run) ----------------
def _hand_qp(f, A, b, hard=()):
    """``min 1/2 |u|^2 + f'u  s.t.  A u <= b`` as a ParametricQP of the one parameter x = 1."""
    f, b = np.asarray(f, dtype=float), np.asarray(b, dtype=float)
    return ParametricQP(H=np.eye(f.size), A=np.asarray(A, dtype=float), F_q=f[:, None], B_q=b[:, None], hard=hard)


@pytest.fixture
def no_soft_phase(monkeypatch):
    """The soft phase's LP refused: a QP whose kept rows can all hold must be answered without it."""
    import gmt_mpc.qp.exact as exact_module

    def refuse(*args, **kwargs):
        raise AssertionError("the soft phase ran, but the kept rows can hold")

    monkeypatch.setattr(exact_module, "least_violation", refuse)


@pytest.mark.parametrize(("f", "A", "b", "u", "lam"), [
    ([-1.5, -0.5], np.eye(2), [1.0, 1.0], [1.0, 0.5], [0.5, 0.0]),  # u1 <= 1 active with lambda 1/2
    ([-2.0, -3.0], [[1.0, 1.0]], [1.0], [0.0, 1.0], [2.0]),  # on u1 + u2 = 1: u - (2, 3) + lambda (1, 1) = 0
    ([0.5, -0.5], [[1.0, 0.0], [-1.0, 0.0]], [1.0, 1.0], [-0.5, 0.5], [0.0, 0.0]),  # inside: the free optimum
])
def test_feasible_qps_take_no_soft_phase_by_hand(no_soft_phase, f, A, b, u, lam):
    for method in ("nnls", "regions"):
        res = ExactSolver(_hand_qp(f, A, b), method).solve(np.ones(1))
        assert res.status == QPStatus.OPTIMAL and res.slack == 0.0
        np.testing.assert_allclose(res.u, u, atol=1e-12)
        np.testing.assert_allclose(res.multipliers, lam, atol=1e-12)


@pytest.mark.parametrize("method", ["nnls", "regions"])
@pytest.mark.parametrize("broken", [0.0, 0.25])
def test_a_wrong_active_set_guess_is_finished_to_the_optimum(no_soft_phase, monkeypatch, method, broken):
    # min 1/2 |u|^2 - 1.5 u1 - 0.5 u2  s.t.  u1 <= 1, u2 <= 1 (and a row with no input, 0 <= -broken): the
    # optimum is (1, 1/2) with multipliers (1/2, 0). The guess "both rows active" puts u at (1, 1), where the
    # rows hold but u2's multiplier is -1/2: the robust path must finish from there (a primal active set)
    # rather than soften the QP, and report the active row of the optimum.
    qp = _hand_qp([-1.5, -0.5], [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]], [1.0, 1.0, -broken])
    solver = ExactSolver(qp, method)
    monkeypatch.setattr(solver, "_active_set_nnls", lambda data: (0, 1))
    monkeypatch.setattr(solver, "_last", None)  # the robust path first, also for the regions
    res = solver.solve(np.ones(1))
    np.testing.assert_allclose(res.u, [1.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(res.multipliers, [0.5, 0.0, 0.0], atol=1e-12)
    assert res.active == (0,) and res.message == "nnls"  # the robust path's record names it
    assert (res.status, res.slack) == ((QPStatus.SOFTENED, broken) if broken else (QPStatus.OPTIMAL, 0.0))


def test_solve_last_answers_only_where_the_previous_set_holds():
    # min 1/2 u^2 - c u  s.t.  u <= 1 for the parameter x = (c, 1): u = min(c, 1)
    qp = ParametricQP(H=np.eye(1), A=np.eye(1), F_q=np.array([[-1.0, 0.0]]), B_q=np.array([[0.0, 1.0]]))
    solver = ExactSolver(qp)
    assert solver.solve(np.array([0.5, 1.0])).u.tolist() == [0.5] and solver.hits == 1  # the free set, as built
    assert solver.solve(np.array([0.25, 1.0])).u.tolist() == [0.25] and solver.hits == 2
    assert solver.solve_last(np.array([3.0, 1.0])) is None and solver.hits == 2  # the bound is active there
    res = solver.solve(np.array([3.0, 1.0]))  # found (not a hit); its set is then the previous one
    assert res.u.tolist() == [1.0] and res.active == (0,) and solver.hits == 2
    last = solver.solve_last(np.array([2.0]), np.array([1.0]))  # x = [head, tail]
    assert last is not None and last.u.tolist() == [1.0] and last.multipliers.tolist() == [1.0]
    assert solver.hits == 3
    assert solver.solve_last(np.array([0.5]), np.array([1.0])) is None  # inside: the bound's set fails


def test_a_walk_of_two_steps_is_a_walk_not_the_robust_path():
    # min 1/2 |u|^2 - c'u  s.t.  u1 <= 1, u2 <= 1 for x = (c1, c2, 1): from the free set to both bounds active
    qp = ParametricQP(H=np.eye(2), A=np.eye(2), F_q=-np.eye(2, 3), B_q=np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]))
    solver = ExactSolver(qp)
    assert solver.solve(np.array([0.5, 0.25, 1.0])).u.tolist() == [0.5, 0.25] and solver.hits == 1
    res = solver.solve(np.array([2.0, 3.0, 1.0]))  # add u2's bound (the most violated), then u1's
    assert res.u.tolist() == [1.0, 1.0] and res.active == (0, 1)
    np.testing.assert_allclose(res.multipliers, [1.0, 2.0], rtol=1e-12)
    assert (solver.walks, solver.shifts, solver.recalls, solver.robust) == (1, 0, 0, 0)


def test_solve_last_reports_a_broken_row_of_its_tail():
    # min 1/2 u^2 - c u  s.t.  u <= d, and 0 <= d - 1 (a row with no input) for x = [head, tail] = [c, d, 1]
    qp = ParametricQP(H=np.eye(1), A=np.array([[1.0], [0.0]]), F_q=np.array([[-1.0, 0.0, 0.0]]),
                      B_q=np.array([[0.0, 1.0, 0.0], [0.0, 1.0, -1.0]]))  # x = (c, d, 1): 0 <= d - 1
    assert qp.dropped == (1,)
    solver = ExactSolver(qp)
    assert solver.solve(np.array([0.5, 0.75, 1.0])).status == QPStatus.SOFTENED  # the free set, d - 1 < 0
    res = solver.solve_last(np.array([0.25]), np.array([0.5, 1.0]))
    assert res is not None and res.u.tolist() == [0.25]
    assert res.status == QPStatus.SOFTENED and res.slack == 0.5  # the row with no input, broken by 1 - d
    fine = solver.solve_last(np.array([0.25]), np.array([1.5, 1.0]))
    assert fine is not None and fine.status == QPStatus.OPTIMAL and fine.slack == 0.0


def test_an_answer_exactly_at_the_deadline_is_not_late(monkeypatch):
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=10, N=3, Q=[30, 10, 30], R=1.0)
    qp = mpc.qp(mpc.bounds(lower=-2.0)[0])
    exact = ExactSolver(qp)
    x = np.array([-1.95, -2.0, 0.0, -2.0])
    import gmt_mpc.qp.policy as policy_module

    for took_ns, outcome in ((5000, QPStatus.OPTIMAL), (5001, QPStatus.LATE)):
        clock = iter((0, took_ns))  # the backend's call takes took_ns on this clock
        monkeypatch.setattr(policy_module.time, "perf_counter_ns", clock.__next__)
        policy = Fallback(qp, make_backend("daqp", qp, None), exact, deadline_us=5.0)  # "longer than" 5 us
        res, got, us = policy.solve(x)
        monkeypatch.undo()
        assert got == outcome and us == took_ns / 1e3
        assert res.solver == ("daqp" if outcome == QPStatus.OPTIMAL else "exact")


# -- the soft phase's LP (qp's fifth mutation run) ------------------------------------------------------------
def test_the_least_violation_lp_by_hand():
    # soft u1 + u2 <= -1, hard u1 >= 0 (an input bound), u2 >= 0 and u1 - u2 <= 2 (a general row): the least
    # violation max(0, u1 + u2 + 1) over the hard set is 1, at u = (0, 0) only
    from gmt_mpc.qp.kernels import highs, least_violation

    a_h, b_h = np.array([[-1.0, 0.0], [0.0, -1.0], [1.0, -1.0]]), np.array([0.0, 0.0, 2.0])
    u = least_violation(np.array([[1.0, 1.0]]), np.array([-1.0]), a_h, b_h, 2, highs())
    np.testing.assert_allclose(u, [0.0, 0.0], atol=1e-12)
    # an input bound of any coefficient: 0.5 u1 <= 1 is u1 <= 2, -2 u2 <= 1 is u2 >= -1/2; the least violation
    # of u1 + u2 <= -3 is then 1/2, at (0, -1/2) with u1 >= 0
    a_h, b_h = np.array([[-1.0, 0.0], [0.5, 0.0], [0.0, -2.0]]), np.array([0.0, 1.0, 1.0])
    u = least_violation(np.array([[1.0, 1.0]]), np.array([-3.0]), a_h, b_h, 2, highs())
    np.testing.assert_allclose(u, [0.0, -0.5], atol=1e-12)
    # hard rows no input meets (u1 >= 0 and u1 <= -1): HiGHS reports the LP infeasible, the answer is None
    a_h, b_h = np.array([[-1.0, 0.0], [1.0, 0.0]]), np.array([0.0, -1.0])
    assert least_violation(np.array([[1.0, 1.0]]), np.array([-1.0]), a_h, b_h, 2, highs()) is None


@pytest.mark.parametrize("method", ["nnls", "regions"])
def test_a_failed_least_violation_lp_gives_a_failed_record_with_the_free_optimum(monkeypatch, method):
    # min 1/2 u^2 - 2 u  s.t. (soft) u <= -1 and u >= 1: no u meets both, so the soft phase runs; when its LP
    # fails, the answer is the unconstrained optimum u = 2, reported failed, its slack the worst row's 3
    import gmt_mpc.qp.exact as exact_module

    monkeypatch.setattr(exact_module, "least_violation", lambda *args: None)
    res = ExactSolver(_hand_qp([-2.0], [[1.0], [-1.0]], [-1.0, -1.0]), method).solve(np.ones(1))
    assert res.status == QPStatus.FAILED and res.message == "nnls"
    np.testing.assert_allclose(res.u, [2.0], rtol=1e-12)
    assert res.slack == pytest.approx(3.0, rel=1e-12)


def test_a_solver_that_ran_its_soft_phase_pickles_and_answers_the_same():
    # the soft phase keeps a HiGHS instance (not picklable); a pickled solver (a sweep's worker) leaves it out
    # and makes its own: min 1/2 u^2 - 2 u  s.t. (soft) u <= -1 and u >= 1: the least violation 2 at any u in
    # [-1, 1], the least cost there u = 1
    import pickle

    solver = ExactSolver(_hand_qp([-2.0], [[1.0], [-1.0]], [-1.0, -1.0]))
    first = solver.solve(np.ones(1))
    assert first.status == QPStatus.SOFTENED
    np.testing.assert_allclose(first.u, [1.0], rtol=1e-9)
    copy = pickle.loads(pickle.dumps(solver))
    again = copy.solve(np.ones(1))
    assert again.status == first.status
    np.testing.assert_array_equal(again.u, first.u)


@pytest.mark.parametrize(("f", "b", "u", "lam", "holds"), [
    # a row's feasibility tolerance is 1e-9 (1 + |b|): 3e-9 for b = 2 (u - 3 + lambda = 0 throughout)
    (-3.0, 2.0, 2.0 + 2e-9, 1.0 - 2e-9, True), (-3.0, 2.0, 2.0 + 3.6e-9, 1.0 - 3.6e-9, False),
    # ... and 1e-9 (1 + 0) exactly for b = 0 (a row at exactly its tolerance holds)
    (-1e-9, 0.0, 1e-9, 0.0, True),
    # complementarity |lambda g| <= 1e-9 scale (1 + max|b|), scale = 1 + max|f| + max|H u|: for b = 2,
    # 1e-9 (1 + 3 + 2) 3 = 1.8e-8, so a slack of 2e-8 under a multiplier of about 1 breaks it
    (-3.0, 2.0, 2.0 - 1e-8, 1.0 + 1e-8, True), (-3.0, 2.0, 2.0 - 2e-8, 1.0 + 2e-8, False),
    # ... and max|b| below 1 counts as it is: 1e-9 (1 + 0.5 + 0.25) 1.25 = 2.19e-9 for b = 1/4
    (-0.5, 0.25, 0.25 - 8e-9, 0.25 + 8e-9, True), (-0.5, 0.25, 0.25 - 1.1e-8, 0.25 + 1.1e-8, False),
])
def test_kkt_holds_feasibility_and_complementarity_at_their_tolerances(f, b, u, lam, holds):
    from gmt_mpc.qp.kernels import kkt_holds

    data = QPData(np.eye(1), np.array([f]), np.eye(1), np.array([b]), ())
    assert kkt_holds(data, np.array([0]), np.array([u]), np.array([lam])) is holds


def test_the_error_messages_of_a_bad_hessian_a_bad_shift_and_an_empty_hard_row():
    with pytest.raises(ParameterError, match=r"^H must be symmetric positive definite \(eq\. 49: R > 0\)$"):
        ExactSolver(ParametricQP(
            H=np.diag([1.0, -1.0]), A=np.eye(2), F_q=np.zeros((2, 1)), B_q=np.ones((2, 1))))
    with pytest.raises(ParameterError, match=r"^shift \(\(0, 2\)\) must hold row indices in -1\.\.1$"):
        ParametricQP(H=np.eye(2), A=np.eye(2), F_q=np.zeros((2, 1)), B_q=np.ones((2, 1)), shift=(0, 2))
    with pytest.raises(ParameterError, match=r"^hard rows \[1\] hold no input: a hard row must hold at least one "
                                             r"\(a bound on the parameter alone is not a constraint on u\)$"):
        ParametricQP(H=np.eye(1), A=np.array([[1.0], [0.0]]), F_q=np.zeros((1, 1)), B_q=np.ones((2, 1)), hard=(1,))


def test_build_s_is_the_constructors_own_time():
    qp = _hand_qp([-1.5, -0.5], np.eye(2), [1.0, 1.0])
    before = time.perf_counter()
    solver = ExactSolver(qp)
    after = time.perf_counter()
    assert 0.0 <= solver.build_s <= after - before


def test_each_call_answered_by_the_shifted_set_is_counted_once():
    # min 1/2 |u|^2 - c'u  s.t.  u1 <= 1 (row 0), u2 <= 1 (row 1), row 1 becoming row 0 at the next step; x = (c, 1)
    qp = ParametricQP(H=np.eye(2), A=np.eye(2), F_q=np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]),
                      B_q=np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]), shift=(-1, 0))
    solver = ExactSolver(qp)
    for c, u, active in (((0.0, 2.0), (0.0, 1.0), (1,)), ((2.0, 0.0), (1.0, 0.0), (0,)), ((0.5, 0.5), (0.5, 0.5), ())):
        res = solver.solve(np.array([*c, 1.0]))
        np.testing.assert_allclose(res.u, u, atol=1e-12)
        assert res.active == active
    assert solver.shifts == 2  # {1} -> {0} -> {}: the second and third calls


@pytest.mark.parametrize("method", ["nnls", "regions"])
def test_a_small_parameter_scales_the_robust_paths_multipliers_too(method):
    # the robust path solves at x multiplied up to unit size; u, the slack and the multipliers scale back by
    # the same power of two: at x = 2^-10 the optimum (1, 1/2) 2^-10, multipliers (1/2, 0) 2^-10
    qp = _hand_qp([-1.5, -0.5], np.eye(2), [1.0, 1.0])
    solver = ExactSolver(qp, method)
    solver._last = None  # the robust path, also for the regions
    res = solver.solve(np.array([2.0**-10]))
    np.testing.assert_allclose(res.u, [2.0**-10, 2.0**-11], rtol=1e-12)
    np.testing.assert_allclose(res.multipliers, [2.0**-11, 0.0], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("method", ["nnls", "regions"])
def test_contradictory_hard_bounds_give_a_failed_record(method):
    # hard u <= -1 and u >= 1, no soft row: no input meets them, the LP of the soft phase has no solution, and
    # the record is failed, its input clipped into the bounds as given (the lower one last: u = 1)
    res = ExactSolver(_hand_qp([0.0], [[1.0], [-1.0]], [-1.0, -1.0], hard=(0, 1)), method).solve(np.ones(1))
    assert res.status == QPStatus.FAILED
    np.testing.assert_array_equal(res.u, [1.0])


def test_validation_refuses_a_negative_multiplier_that_cancels_the_gradient():
    # min 1/2 u^2 + u  s.t.  u <= 0: the optimum is u = -1 inside; "u = 0 with lambda = -1" is stationary
    # (0 + 1 - 1 = 0), feasible and complementary, and wrong: the dual residual 1 / (1 + 1) rejects it
    data = QPData(np.eye(1), np.ones(1), np.eye(1), np.zeros(1), ())
    res = g.qp.QPResult(u=np.zeros(1), status=QPStatus.OPTIMAL, slack=0.0, active=(0,),
                        multipliers=np.array([-1.0]), solver="test")
    out = validate(res, data)
    assert out.validated is False and out.kkt_residual == pytest.approx(0.5, rel=1e-12)


def test_validation_of_an_unusable_u_fills_in_nothing():
    data = QPData(np.eye(2), np.ones(2), np.eye(2), np.zeros(2), ())
    for u in (np.array([0.0, np.nan]), np.zeros(3)):  # a NaN; the wrong length (finite)
        res = g.qp.QPResult(u=u, status=QPStatus.OPTIMAL, slack=0.0, active=(), multipliers=None, solver="test")
        out = validate(res, data)
        assert out.validated is False and out.max_violation is None and out.kkt_residual is None


@pytest.mark.parametrize(("over", "ok"), [(0.9, True), (1.2, False)])
def test_validation_of_rows_below_unit_size_is_relative_to_1_plus_max_b(over, ok):
    # min 1/2 u^2 - 2 u  s.t.  u <= 1/2: u = 1/2, lambda = 3/2; u moved up by over * 1e-6 (1 + 1/2), lambda
    # with it (stationary): within the tolerance 1e-6 (1 + max|b|) = 1.5e-6 when over < 1
    data = QPData(np.eye(1), np.array([-2.0]), np.eye(1), np.array([0.5]), ())
    u = 0.5 + over * 1.5e-6
    res = g.qp.QPResult(u=np.array([u]), status=QPStatus.OPTIMAL, slack=0.0, active=(0,),
                        multipliers=np.array([2.0 - u]), solver="test")
    assert validate(res, data).validated is ok


def test_solve_u_counts_each_answer_of_the_previous_set_once():
    # min 1/2 u^2 - c u  s.t.  u <= 1, x = (c, 1): after a solve at c = 2 (u <= 1 active), c = 3 and 4 are
    # answered by the same set
    qp = ParametricQP(H=np.eye(1), A=np.eye(1), F_q=np.array([[-1.0, 0.0]]), B_q=np.array([[0.0, 1.0]]))
    solver = ExactSolver(qp)
    solver.solve(np.array([2.0, 1.0]))
    hits = solver.hits
    for c in (3.0, 4.0):
        np.testing.assert_allclose(solver.solve_u(np.array([c, 1.0])), [1.0], rtol=1e-12)
    assert solver.hits == hits + 2
