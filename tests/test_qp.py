"""The constrained altitude problem (eq. 50) and the exact solver: properties against quadprog."""

import numpy as np
import pytest
import quadprog
from hypothesis import assume, given
from hypothesis import strategies as st

import gmt_mpc as g
from gmt_mpc.qp import ExactSolver, ParametricQP, solve_qp
from gmt_mpc.qp import exact as exact_mod


@st.composite
def problems(draw):
    """A random MPC with the position bound, and a state near the bound (about half active)."""
    disc = draw(st.sampled_from(["euler", "exact"]))
    Ts = draw(st.floats(0.01, 0.3))
    P = draw(st.integers(1, 8))
    N = draw(st.integers(1, min(P, 4)))
    q = draw(st.tuples(st.floats(0.0, 1e3), st.floats(0.0, 1e3), st.floats(0.0, 1e3)))
    R = draw(st.floats(0.01, 10.0))
    mpc = g.LinearMPC(g.ErrorModel(Ts, disc), P=P, N=N, Q=q, R=R)
    e = np.array([draw(st.floats(-3.0, 1.0)), draw(st.floats(-3.0, 3.0)), draw(st.floats(-1.0, 1.0))])
    lower = draw(st.floats(-2.5, -0.1))
    return mpc, e, lower


def positions(mpc, e, u):
    return mpc.predict(e, u)[:, 0]


def quadprog_solution(mpc, e, lower):
    """The same QP (rows with an input only) by Goldfarb-Idnani, an independent dual active-set code."""
    qp = mpc.constraint_qp.instance(np.append(e, lower))
    keep = list(mpc.constraint_qp.kept)
    if not keep:
        return -np.linalg.solve(qp.H, qp.f)
    return quadprog.solve_qp(qp.H, -qp.f, -qp.A[keep].T, -qp.b[keep], 0)[0]


def scale(mpc, e):
    return 1.0 + np.abs(mpc.H).max() * (1 + np.abs(mpc.solve(e)).max()) + np.abs(e).max()


@given(problems())
def test_equals_closed_form_when_closed_form_is_feasible(p):
    mpc, e, lower = p
    u0 = mpc.solve(e)
    assume(np.all(positions(mpc, e, u0) >= lower))
    r = mpc.solve_constrained(e, lower)
    assert r.status == "optimal" and r.slack == 0.0
    np.testing.assert_allclose(r.u, u0, rtol=1e-9, atol=1e-9)


@given(problems())
def test_bound_holds_when_feasible(p):
    mpc, e, lower = p
    r = mpc.solve_constrained(e, lower)
    if r.status == "optimal":
        assert np.all(positions(mpc, e, r.u) >= lower - 1e-9 * (1 + abs(lower)))
    else:
        # only rows with no input in them can fail (C B = 0 under Euler)
        assert r.dropped and r.slack > 0.0
        kept = list(mpc.constraint_qp.kept)
        assert np.all(positions(mpc, e, r.u)[kept] >= lower - 1e-9 * (1 + abs(lower)))


@given(problems())
def test_kkt_conditions(p):
    mpc, e, lower = p
    r = mpc.solve_constrained(e, lower)
    res = r.residuals(mpc.constraint_qp.instance(np.append(e, lower)))
    tol = 1e-9 * scale(mpc, e)
    assert res["stationarity"] <= tol
    assert res["primal"] <= 1e-9 * (1 + abs(lower))
    assert res["dual"] <= tol
    assert res["complementarity"] <= tol


@given(problems())
def test_agrees_with_quadprog(p):
    mpc, e, lower = p
    r = mpc.solve_constrained(e, lower)
    np.testing.assert_allclose(r.u, quadprog_solution(mpc, e, lower), rtol=1e-7, atol=1e-7)


@given(problems())
def test_active_set_matches_bound(p):
    mpc, e, lower = p
    r = mpc.solve_constrained(e, lower)
    pos = positions(mpc, e, r.u)
    for row in r.active:
        assert abs(pos[row] - lower) <= 1e-8 * (1 + abs(lower))
    assert set(r.active).isdisjoint(r.dropped)


def test_euler_first_row_is_dropped_and_reported():
    mpc = g.LinearMPC(g.ErrorModel(0.1, "euler"), P=3, N=2, Q=[500, 500, 1000], R=1.0)
    assert mpc.constraint_qp.dropped == (0,)
    # e(k+1|k) = e + Ts de = -2.5 < -2: no input can fix row 0
    r = mpc.solve_constrained([-2.5, 0.0, 0.0], lower=-2.0)
    assert r.status == "softened"
    assert r.slack == pytest.approx(0.5, abs=1e-12)
    assert np.all(positions(mpc, np.array([-2.5, 0, 0]), r.u)[1:] >= -2.0 - 1e-12)
    exact = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=3, N=2, Q=[500, 500, 1000], R=1.0)
    assert exact.constraint_qp.dropped == ()


@given(problems())
def test_nnls_path_agrees_with_regions(p):
    mpc, e, lower = p
    qp = mpc.constraint_qp
    enum = ExactSolver(qp)
    ldp = ExactSolver(qp, method="nnls")
    assert enum.method == "regions" and ldp.method == "nnls"
    x = np.append(e, lower)
    a, b = enum.solve(x), ldp.solve(x)
    assert a.status == b.status
    np.testing.assert_allclose(a.u, b.u, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(enum.solve_u(x), a.u, rtol=1e-9, atol=1e-9)


def test_large_horizon_is_exact():
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=30, N=20, Q=[500, 500, 1000], R=1.0)
    e = np.array([-1.99, -5.0, 0.0])  # the closed form dips to -2.09
    r = mpc.solve_constrained(e, lower=-2.0)
    assert r.status == "optimal" and r.active
    np.testing.assert_allclose(r.u, quadprog_solution(mpc, e, -2.0), rtol=1e-7, atol=1e-7)


@pytest.mark.parametrize("method", ["regions", "nnls"])
def test_generic_infeasible_qp_reports_and_does_not_raise(method, monkeypatch):
    monkeypatch.setattr(exact_mod, "METHOD", method)
    # u <= -1 and u >= 1 cannot both hold
    r = solve_qp(np.eye(1), np.zeros(1), np.array([[1.0], [-1.0]]), np.array([-1.0, -1.0]))
    assert r.status == "softened"
    assert r.slack > 0.0
    assert np.isfinite(r.u).all()


def test_solve_qp_single_instance_against_hand_solution():
    # min 1/2 (u1^2 + u2^2) - u1 - u2  s.t. u1 + u2 <= 1  ->  u = (0.5, 0.5), lambda = 0.5
    r = solve_qp(np.eye(2), [-1.0, -1.0], [[1.0, 1.0]], [1.0])
    np.testing.assert_allclose(r.u, [0.5, 0.5], atol=1e-15)
    np.testing.assert_allclose(r.multipliers, [0.5], atol=1e-15)
    assert r.active == (0,) and r.status == "optimal"


def test_decision_rule():
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=3, N=2, Q=[500, 500, 1000], R=1.0)
    safe = mpc.solve_with_fallback([-1.0, 0.0, 0.0], lower=-2.0)
    assert safe.solver == "closed-form"
    np.testing.assert_array_equal(safe.u, mpc.solve([-1.0, 0.0, 0.0]))
    e = np.array([-1.95, -2.0, 0.0])  # falling fast: the closed form would cross the bound
    assert np.min(positions(mpc, e, mpc.solve(e))) < -2.0
    r = mpc.solve_with_fallback(e, lower=-2.0)
    assert r.solver == "exact" and r.active
    np.testing.assert_array_equal(r.u, mpc.solve_constrained(e, -2.0).u)


def test_paper_rule_only_looks_at_the_next_step():
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=6, N=2, Q=[10, 0, 1], R=1.0)
    e = np.array([-1.7, -1.9, 0.0])
    pos = positions(mpc, e, mpc.solve(e))
    assert pos[0] > -2.0 > pos.min()
    assert mpc.solve_with_fallback(e, lower=-2.0, rule="paper").solver == "closed-form"
    assert mpc.solve_with_fallback(e, lower=-2.0, rule="horizon").solver == "exact"


def test_parametric_qp_drops_only_zero_rows():
    qp = ParametricQP(H=np.eye(2), A=np.array([[0.0, 0.0], [1.0, 0.0], [1e-14, 0.0]]),
                      F_q=np.zeros((2, 1)), B_q=np.zeros((3, 1)))
    assert qp.dropped == (0, 2) and qp.kept == (1,)


def test_nnls_path_on_badly_scaled_random_instances(monkeypatch):
    """Lawson-Hanson's LDP loses digits when |h| >> |G|; the refinement must still end exact."""
    monkeypatch.setattr(exact_mod, "METHOD", "nnls")
    rng = np.random.default_rng(11)
    for _ in range(200):
        Ts = float(rng.choice([0.005, 0.01, 0.1]))
        P = int(rng.integers(2, 8))
        N = int(rng.integers(1, min(P, 4) + 1))
        mpc = g.LinearMPC(g.ErrorModel(Ts, str(rng.choice(["euler", "exact"]))), P=P, N=N,
                          Q=rng.uniform(0, 100, 3), R=float(rng.uniform(0.1, 10)))
        e = np.array([rng.uniform(-3, 0.5), rng.uniform(-3, 3), rng.uniform(-1, 1)])
        lower = -float(rng.uniform(0.5, 2.5))
        r = mpc.solve_constrained(e, lower)
        np.testing.assert_allclose(r.u, quadprog_solution(mpc, e, lower), rtol=1e-7, atol=1e-7)
