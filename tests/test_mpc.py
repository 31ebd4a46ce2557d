"""Closed form (eq. 51) against an independent least-squares solution, horizons and bad input."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import gmt_mpc as g
from tests.test_error_dynamics import textbook_prediction


def lstsq_optimum(A, B, P, N, q, r, e):
    """argmin ||sqrt(Q)(F e + G E)||^2 + ||sqrt(R) E||^2 as an ordinary least-squares problem."""
    F, G = textbook_prediction(A, B, P, N)
    sq = np.kron(np.eye(P), np.diag(np.sqrt(q)))
    M = np.vstack([sq @ G, np.diag(np.sqrt(r))])
    y = np.concatenate([-sq @ F @ e, np.zeros(N)])
    return np.linalg.lstsq(M, y, rcond=None)[0]


weights = st.floats(0.0, 1e3)


@given(Ts=st.floats(1e-3, 0.5), P=st.integers(1, 10), data=st.data(), disc=st.sampled_from(["euler", "exact"]),
       q=st.tuples(weights, weights, weights), e=st.tuples(*[st.floats(-5, 5)] * 3))
def test_gain_matches_least_squares(Ts, P, data, disc, q, e):
    N = data.draw(st.integers(1, P))
    r = data.draw(st.lists(st.floats(0.01, 100.0), min_size=N, max_size=N))
    model = g.ErrorModel(Ts, disc)
    mpc = g.LinearMPC(model, P=P, N=N, Q=q, R=r)
    e = np.array(e)
    ref = lstsq_optimum(model.A, model.B, P, N, np.array(q), np.array(r), e)
    np.testing.assert_allclose(mpc.solve(e), ref, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(mpc.gain @ e, ref, rtol=1e-7, atol=1e-9)


def test_readme_api_shapes():
    """The README's calls, with their values: eq. (46)'s Euler model by hand, the textbook prediction, the
    least-squares gain, and the constrained answer against quadprog."""
    m = g.ErrorModel(Ts=0.1, discretization="euler")
    np.testing.assert_array_equal(m.A, [[1, 0.1, 0], [0, 1, 0], [0.1, 0, 1]])
    np.testing.assert_array_equal(m.B, [[0], [0.1], [0]])
    F, G = m.prediction(P=3, N=2)
    F_ref, G_ref = textbook_prediction(m.A, m.B, 3, 2)
    np.testing.assert_allclose(F, F_ref, atol=1e-15)
    np.testing.assert_allclose(G, G_ref, atol=1e-15)
    mpc = g.LinearMPC(m, P=3, N=2, Q=[500, 500, 1000], R=1.0)
    e = np.array([0.1, 0, 0])
    ref = lstsq_optimum(m.A, m.B, 3, 2, np.array([500, 500, 1000]), np.ones(2), e)
    np.testing.assert_allclose(mpc.solve(e), ref, rtol=1e-9)
    assert mpc.gain.shape == (2, 3)
    r = mpc.solve_constrained([-1.8, 0, 0], lower=-2.0, solver="exact")
    from tests.test_qp import quadprog_solution

    np.testing.assert_allclose(r.u, quadprog_solution(mpc, np.array([-1.8, 0, 0]), -2.0), rtol=1e-7, atol=1e-9)
    assert r.status == "optimal" and r.slack == 0.0 and r.active == ()  # here the closed form meets the bound
    np.testing.assert_allclose(r.u, mpc.solve([-1.8, 0, 0]), rtol=1e-12)


def test_horizons_in_seconds():
    m = g.ErrorModel(Ts=0.1)
    a = g.LinearMPC(m, P="0.3s", N="0.2s", Q=[1, 1, 1], R=1.0)
    b = g.LinearMPC(m, P=3, N=2, Q=[1, 1, 1], R=1.0)
    assert (a.P, a.N) == (3, 2)
    np.testing.assert_array_equal(a.gain, b.gain)
    with pytest.raises(g.ParameterError, match="whole number"):
        g.LinearMPC(m, P="0.25s", N=1, Q=[1, 1, 1], R=1.0)
    with pytest.raises(g.ParameterError, match=r"N \(3\) must be <= P \(2\)"):
        g.LinearMPC(m, P="0.2s", N="0.3s", Q=[1, 1, 1], R=1.0)


def test_closed_loop_matrix_is_receding_horizon():
    m = g.ErrorModel(Ts=0.1, discretization="exact")
    mpc = g.LinearMPC(m, P=3, N=2, Q=[500, 500, 1000], R=1.0)
    e = np.array([0.3, -0.2, 0.1])
    np.testing.assert_allclose(mpc.closed_loop_matrix @ e, m.A @ e + m.B[:, 0] * mpc.solve(e)[0])
    assert np.all(np.abs(mpc.poles) < 1.0)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"Q": [1, -1, 1]}, "Q"), ({"Q": [1, 1]}, "Q"), ({"Q": [[1, 2, 0], [0, 1, 0], [0, 0, 1]]}, "symmetric"),
    ({"R": 0.0}, "R"), ({"R": [1, 1, 1]}, "length N"), ({"R": -1}, "R"), ({"P": 2, "N": 3}, "N"),
    ({"N": 0}, "N"), ({"Q": [1, np.inf, 1]}, "Q"),
])
def test_bad_mpc_arguments(kwargs, match):
    args = {"P": 3, "N": 2, "Q": [1, 1, 1], "R": 1.0, **kwargs}
    with pytest.raises(g.ParameterError, match=match):
        g.LinearMPC(g.ErrorModel(0.1), **args)


def test_bad_state_and_solver():
    mpc = g.LinearMPC(g.ErrorModel(0.1), 3, 2, [1, 1, 1], 1.0)
    for bad in ([np.nan, 0, 0], [0, np.inf, 0]):
        with pytest.raises(g.ParameterError, match="e "):
            mpc.solve(bad)
        with pytest.raises(g.ParameterError, match="e "):
            mpc.solve_constrained(bad, lower=-2.0)
    with pytest.raises(g.ParameterError, match="length 3"):
        mpc.solve([0, 0])
    with pytest.raises(g.UnknownNameError, match=r"solver \('gurobi'\) is unknown; available: exact"):
        mpc.solve_constrained([0, 0, 0], lower=-2.0, solver="gurobi")
    with pytest.raises(g.ParameterError, match="lower"):
        mpc.solve_constrained([0, 0, 0], lower=float("nan"))
    with pytest.raises(g.UnknownNameError, match="rule"):
        mpc.solve_with_fallback([0, 0, 0], lower=-2.0, rule="sometimes")
    with pytest.raises(g.ParameterTypeError):
        g.LinearMPC("model", 3, 2, [1, 1, 1], 1.0)
