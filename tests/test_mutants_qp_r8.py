"""qp/'s gaps from its first run over every mutant (round eight): the edges of the problem's checks (no rows,
no inputs, a row exactly at the zero-row tolerance), the data of a parameter whose products overflow to
inf - inf, and ``solve_u``'s use of the previous call's set. Each value is derived by hand."""

import warnings

import numpy as np
import pytest

from gmt_mpc.qp.exact import ExactSolver
from gmt_mpc.qp.problem import ZERO_ROW_TOL, ParametricQP, QPStatus, validate


def test_a_qp_without_rows_is_solved_and_validated():
    """min 1/2 |u|^2 + f.u with f = (1, 2) x: u = -(1, 2) at x = 1, no row to check."""
    qp = ParametricQP(H=np.eye(2), A=np.zeros((0, 2)), F_q=np.array([[1.0], [2.0]]), B_q=np.zeros((0, 1)))
    x = np.array([1.0])
    res = ExactSolver(qp).solve(x)
    np.testing.assert_array_equal(res.u, [-1.0, -2.0])
    checked = validate(res, qp.instance(x))
    assert checked.validated and checked.max_violation == 0.0 and checked.status == QPStatus.OPTIMAL


def test_a_qp_without_inputs_drops_every_row():
    """No input: each row is 0 <= b, a row with no input in it (dropped), whatever b."""
    qp = ParametricQP(H=np.zeros((0, 0)), A=np.zeros((2, 0)), F_q=np.zeros((0, 1)), B_q=np.ones((2, 1)))
    assert qp.dropped == (0, 1) and qp.kept == ()


def test_a_row_exactly_at_the_zero_row_tolerance_is_dropped():
    """A row whose largest entry is ZERO_ROW_TOL times the scale (max |A|, at least 1) holds no input; the
    next float above it does."""
    edge = ZERO_ROW_TOL * 2.0  # the scale is 2: the other row's entry
    for entry, dropped in ((edge, (0,)), (np.nextafter(edge, 1.0), ())):
        qp = ParametricQP(H=np.eye(2), A=np.array([[entry, 0.0], [2.0, 0.0]]), F_q=np.zeros((2, 1)),
                          B_q=np.ones((2, 1)))
        assert qp.dropped == dropped, entry


def test_an_overflowing_parameter_gives_nan_data_silently():
    """b = B_q x with B_q's rows (1e308, -1e308, ...) (64 columns) and x = 10: the products overflow to
    +inf and -inf and their sum is NaN, with no warning (the solvers answer it with their overflow record).
    How a BLAS sums is its own: one that never forms inf - inf here cannot show the case (skipped)."""
    B_q = np.full((3, 64), 1e308)
    B_q[:, 1::2] *= -1.0
    x = np.full(64, 10.0)
    with np.errstate(all="ignore"):
        if not np.isnan(B_q @ x).any():
            pytest.skip("this BLAS forms no inf - inf in B_q x")
    qp = ParametricQP(H=np.eye(1), A=np.ones((3, 1)), F_q=np.zeros((1, 64)), B_q=B_q)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        data = qp.instance(x)
    assert np.isnan(data.b).any()


def test_solve_u_answers_from_the_previous_calls_set():
    """min 1/2 u^2 - 5 x u subject to u <= x: the free optimum 5 x breaks the row for x > 0, so u = x. The
    call at x = 2 is answered by the set of the call at x = 1 (the row active): a hit, the same u."""
    qp = ParametricQP(H=np.eye(1), A=np.array([[1.0]]), F_q=np.array([[-5.0]]), B_q=np.array([[1.0]]))
    solver = ExactSolver(qp)
    np.testing.assert_array_equal(solver.solve(np.array([1.0])).u, [1.0])
    hits = solver.hits
    np.testing.assert_array_equal(solver.solve_u(np.array([2.0])), [2.0])
    assert solver.hits == hits + 1


def test_solve_u_of_the_nnls_method_has_no_previous_set():
    """The nnls method keeps no regions: solve_u takes the robust path at once (u = x, as above)."""
    qp = ParametricQP(H=np.eye(1), A=np.array([[1.0]]), F_q=np.array([[-5.0]]), B_q=np.array([[1.0]]))
    solver = ExactSolver(qp, method="nnls")
    np.testing.assert_allclose(solver.solve_u(np.array([2.0])), [2.0], rtol=1e-12)
    assert solver.hits == 0


def test_every_call_is_counted_once_recalls_included():
    """Each call is answered by one path, so hits + shifts + walks + recalls + robust is the number of calls
    (the counters' meaning, ExactSolver's docstring). A random QP (seed 39: 2 inputs, 6 rows) solved on a
    cycle of 4 parameters comes back to sets it found lately (recalls, at least 2); every answer is the nnls
    method's, which keeps no sets."""
    rng = np.random.default_rng(39)
    m_ = rng.standard_normal((2, 2))
    h = m_ @ m_.T + np.eye(2)
    a = rng.standard_normal((6, 2))
    f_q = rng.standard_normal((2, 2)) * 3
    b_q = np.abs(rng.standard_normal((6, 2)))
    b_q[:, 1] = 1.0
    qp = ParametricQP(H=h, A=a, F_q=f_q, B_q=b_q)
    points = [np.array([rng.uniform(-3, 3), 1.0]) for _ in range(4)]
    solver, plain = ExactSolver(qp), ExactSolver(qp, method="nnls")
    for k in range(12):
        x = points[k % 4]
        np.testing.assert_allclose(solver.solve(x).u, plain.solve(x).u, rtol=1e-9, atol=1e-9)
    assert solver.recalls >= 2
    assert solver.hits + solver.shifts + solver.walks + solver.recalls + solver.robust == 12
