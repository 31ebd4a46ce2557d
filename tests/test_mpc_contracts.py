"""mpc.py's loop interface (ConstrainedMPC.first_move, solve, the decision rule) and its input checks, by hand
and against the exact solver."""

import math

import numpy as np
import pytest

import gmt_mpc as g
from gmt_mpc.errors import ParameterError, ParameterTypeError
from gmt_mpc.mpc import Layout
from gmt_mpc.qp import ExactSolver
from gmt_mpc.qp.problem import QPStatus
from tests.test_mpc import lstsq_optimum

MPC = dict(P=10, N=3, Q=[30, 10, 30], R=1.0)


def mpc():
    return g.LinearMPC(g.ErrorModel(0.1, "exact"), **MPC)


def test_first_move_is_the_closed_form_when_no_bound_binds():
    m = mpc()
    loop = m.constrained(Layout(lower=1, u_min=1, u_max=1))
    e = np.array([-0.3, 0.1, 0.05])
    ref = lstsq_optimum(m.model.A, m.model.B, 10, 3, np.array([30.0, 10, 30]), np.ones(3), e)
    u, outcome, slack, us = loop.first_move(np.r_[e, -5.0, -50.0, 50.0])
    assert outcome == QPStatus.NONE and (slack, us) == (0.0, 0.0)
    assert u == pytest.approx(ref[0], rel=1e-9)


def test_first_move_is_the_exact_qps_first_input_when_a_bound_binds():
    m = mpc()
    loop = m.constrained(Layout(lower=1, u_min=1, u_max=1))
    x = np.array([-1.95, -2.0, 0.0, -2.0, -50.0, 50.0])
    assert loop.needs_qp(x)
    ref = ExactSolver(loop.qp).solve(x)
    u, outcome, slack, us = loop.first_move(x)
    assert outcome == ref.status == QPStatus.OPTIMAL and slack == ref.slack == 0.0 and us > 0.0
    assert u == ref.u[0] and u != pytest.approx(float(m.gain[0] @ x[:3]), abs=1e-3)
    # an input bound that binds: the first move is at the bound
    x = np.array([-1.95, -2.0, 0.0, -2.0, -0.5, 0.5])
    u, outcome, _, _ = loop.first_move(x)
    assert outcome == QPStatus.SOFTENED or u == pytest.approx(0.5, abs=1e-12)
    assert abs(u) <= 0.5 + 1e-12


def test_solve_reports_the_closed_form_or_the_qp():
    m = mpc()
    loop = m.constrained(Layout(lower=1))
    free = loop.solve(np.array([-0.3, 0.1, 0.05, -5.0]))
    assert free.solver == "closed-form" and free.status == QPStatus.NONE and free.dropped == loop.qp.dropped
    assert free.active == () and free.slack == 0.0
    np.testing.assert_array_equal(free.multipliers, np.zeros(loop.qp.A.shape[0]))  # one per row, none active
    np.testing.assert_allclose(free.u, m.solve([-0.3, 0.1, 0.05]), rtol=1e-12)
    bound = loop.solve(np.array([-1.95, -2.0, 0.0, -2.0]))
    assert bound.solver == "exact" and bound.status == QPStatus.OPTIMAL


def test_a_loop_without_bounds_is_the_closed_form():
    m = mpc()
    loop = m.constrained(Layout())
    e = np.array([0.4, -0.2, 0.1])
    assert loop.qp.A.shape[0] == 0 and not loop.needs_qp(e)
    u, outcome, slack, _ = loop.first_move(e)
    assert outcome == QPStatus.NONE and slack == 0.0 and u == pytest.approx(float(m.gain[0] @ e), rel=1e-12)


def test_euler_rows_without_input_are_reported_by_the_closed_form_too():
    m = g.LinearMPC(g.ErrorModel(0.1, "euler"), P=3, N=2, Q=[500, 500, 1000], R=1.0)
    r = m.solve_with_fallback([-0.5, 0.0, 0.0], lower=-2.0)
    assert r.solver == "closed-form" and r.dropped == (0,)  # e(k+1|k) does not depend on the input (C B = 0)


def test_solve_with_fallback_uses_the_named_solver_and_rule():
    m = mpc()
    x = [-1.95, -2.0, 0.0]
    assert m.solve_with_fallback(x, lower=-2.0, solver="qpsolvers:quadprog").solver == "qpsolvers:quadprog"
    # rule "paper" checks only e(k+1|k): this state breaks the bound later in the horizon only
    e = np.array([-1.75, -3.5, 0.0])
    assert m.needs_qp(e, -2.0) and not m.needs_qp(e, -2.0, rule="paper")
    assert m.solve_with_fallback(e, lower=-2.0, rule="paper").solver == "closed-form"
    with pytest.raises(ParameterError, match=r"^rule"):
        m.solve_with_fallback(e, lower=-2.0, rule="papr")


def test_backend_settings_reach_the_backend():
    m = mpc()
    plain, tight = m.backend("osqp"), m.backend("osqp", {"eps_abs": 1e-9})
    assert plain is not tight and m.backend("osqp", {"eps_abs": 1e-9}) is tight  # cached per settings
    assert m.backend() is m.constrained(Layout(lower=1)).backend


@pytest.mark.parametrize("name", ["lower", "upper", "u_min", "u_max"])
def test_bound_errors_name_the_bound(name):
    m = mpc()
    for bad, kind in ((math.nan, ParameterError), (np.array([1.0, 2.0]), ParameterError), (True, ParameterTypeError),
                      (np.array([True, False, True]), ParameterTypeError), ("x", ParameterTypeError)):
        with pytest.raises(kind) as err:
            m.solve_constrained([0.0, 0.0, 0.0], **{name: bad})
        assert str(err.value).startswith(f"{name} "), (name, bad, err.value)


def test_bounds_as_numpy_scalars_and_vectors():
    m = mpc()
    a = m.solve_constrained([-1.95, -2.0, 0.0], lower=np.float64(-2.0))
    b = m.solve_constrained([-1.95, -2.0, 0.0], lower=np.full(10, -2.0))
    c = m.solve_constrained([-1.95, -2.0, 0.0], lower=-2.0)
    np.testing.assert_allclose(a.u, c.u, rtol=1e-12)
    np.testing.assert_allclose(b.u, c.u, rtol=1e-12)


def test_state_and_input_errors_name_them():
    m = mpc()
    for bad in ([0.0, math.inf, 0.0], [0.0, 0.0], "abc", [0.0, 0.0, 1e308 * 10]):
        with pytest.raises((ParameterError, ParameterTypeError)) as err:
            m.solve(bad)
        assert str(err.value).startswith("e "), err.value
    with pytest.raises((ParameterError, ParameterTypeError)) as err:
        m.predict([0.0, 0.0, 0.0], [1.0, 2.0])
    assert str(err.value).startswith("E "), err.value
    np.testing.assert_array_equal(m.solve((1, 2, 3)), m.solve(np.array([1.0, 2.0, 3.0])))  # any sequence
