"""The exact solver's feasibility tolerance (1e-9, relative) on nearly infeasible and nearly active QPs, by both
of its methods (critical regions and LDP/NNLS), against hand solutions."""

import numpy as np
import pytest

from gmt_mpc.errors import ParameterError, ParameterTypeError
from gmt_mpc.qp import exact as exact_mod
from gmt_mpc.qp import solve_qp


@pytest.fixture(params=["regions", "nnls"])
def method(request, monkeypatch):
    monkeypatch.setattr(exact_mod, "METHOD", request.param)  # solve_qp's solver takes the default method
    return request.param


@pytest.mark.parametrize("gap", [1e-7, 1e-5, 1e-3])
def test_nearly_infeasible_rows_are_softened(method, gap):
    """u <= -gap and u >= 0 cannot both hold: every u in [-gap, 0] breaks them by gap in total; the least
    cost among those (min u^2 / 2) is u = 0, which breaks the first row by gap."""
    r = solve_qp([[1.0]], [0.0], [[1.0], [-1.0]], [-gap, 0.0])
    assert r.status == "softened"
    assert r.slack == pytest.approx(gap, rel=1e-6)
    assert r.u[0] == pytest.approx(0.0, abs=1e-9 * gap)


@pytest.mark.parametrize("gap", [1e-7, 1e-3])
def test_a_narrow_feasible_set_is_met_exactly(method, gap):
    """0 <= u <= gap with the unconstrained optimum at u = 1: u = gap, multiplier 1 - gap on the upper row."""
    r = solve_qp([[1.0]], [-1.0], [[1.0], [-1.0]], [gap, 0.0])
    assert r.status == "optimal" and r.slack == 0.0
    assert r.u[0] == pytest.approx(gap, rel=1e-12)
    np.testing.assert_allclose(r.multipliers, [1.0 - gap, 0.0], rtol=1e-12, atol=1e-15)


def test_two_dimensional_near_infeasibility(method):
    """u0 + u1 <= -gap, u0 >= 0, u1 >= 0: the total violation is at least gap (the rows add up to 0 <= -gap),
    and exactly gap on the triangle u <= 0, u0 + u1 >= -gap, where |u - (1, 1)|^2 / 2 is least at u = 0."""
    gap = 1e-6
    r = solve_qp(np.eye(2), [-1.0, -1.0], [[1.0, 1.0], [-1.0, 0.0], [0.0, -1.0]], [-gap, 0.0, 0.0])
    assert r.status == "softened"
    assert r.slack == pytest.approx(gap, rel=1e-6)
    assert abs(r.u).max() <= 1e-8


def test_solve_qp_takes_integer_lists_and_one_row_as_a_flat_list():
    """Integers are read as floats (a QP of integers would otherwise be solved in integer arrays)."""
    r = solve_qp([[2, 0], [0, 2]], [-2, -2], [1, 1], [1])  # min |u|^2 - 2 (u0 + u1) with u0 + u1 <= 1
    assert r.status == "optimal"
    np.testing.assert_allclose(r.u, [0.5, 0.5], rtol=1e-12)
    np.testing.assert_allclose(r.multipliers, [1.0], rtol=1e-12)
    r = solve_qp([[2, 0], [0, 2]], [-2, -2], [[1, 0], [0, 1]], [0.25, 2], hard=(0,))
    np.testing.assert_allclose(r.u, [0.25, 1.0], rtol=1e-12)


@pytest.mark.parametrize(("args", "message"), [
    (([[1.0]], [0.0], [[1.0, 1.0]], [0.0]), r"^A has 2 rows but b has 1 values$"),  # A's rows are f's size
    (([[1.0, 0.0]], [0.0], [[1.0]], [0.0]), r"^H has shape \(1, 2\), must be \(1, 1\) for f of length 1$"),
    (([[1.0]], [0.0], [[1.0], [2.0]], [0.0]), r"^A has 2 rows but b has 1 values$"),
    (([[1.0]], ["x"], [[1.0]], [0.0]), r"^H, f, A, b must be real arrays of matching sizes: "),
    (([[1.0]], [np.nan], [[1.0]], [0.0]), r"^H, f, A and b must be finite$"),
    (([[-1.0]], [0.0], [[1.0]], [0.0]), r"^H must be symmetric positive definite$"),
    (([[1.0, 0.5], [0.0, 1.0]], [0.0, 0.0], [[1.0, 0.0]], [0.0]), r"^H must be symmetric positive definite$"),
])
def test_solve_qp_errors_name_the_problem(args, message):
    with pytest.raises((ParameterError, ParameterTypeError), match=message):
        solve_qp(*args)


@pytest.mark.parametrize("hard", [(1,), (-1,), (True,), ("0",), 2])
def test_solve_qp_hard_rows_must_be_row_indices(hard):
    with pytest.raises(ParameterError, match=r"^hard \(.*\) must hold row indices in 0\.\.0$"):
        solve_qp([[1.0]], [0.0], [[1.0]], [0.0], hard=hard)
