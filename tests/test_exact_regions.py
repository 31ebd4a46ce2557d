"""The exact solver's cached critical regions: exact at every benchmark size, degenerate sets, warm starts.

Every answer is compared with a second method on a QP rebuilt by hand (``tests.test_constraints.Reference``):
quadprog and DAQP on the same numbers, and the KKT conditions evaluated on the hand-built data.
"""

from __future__ import annotations

import daqp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import gmt_mpc as g
from gmt_mpc.bench.trajectories import BOUNDS, SIZES, trajectory
from gmt_mpc.qp import ExactSolver
from gmt_mpc.qp import exact as exact_mod
from tests.test_constraints import Instance, Reference


def kkt_residual(ref: Reference, u: np.ndarray) -> float:
    """Relative KKT residual of ``u`` on the hand-built QP, with multipliers fitted by least squares on the
    rows active at ``u`` (an independent check: nothing from the solver but ``u``)."""
    c_box, d_box = ref.box_rows()
    a = np.vstack([ref.ka, -c_box])  # every row as a u <= b
    b = np.concatenate([ref.kb, -d_box])
    g_ = a @ u - b
    scale_b = 1.0 + np.abs(b)
    grad = ref.H @ u + ref.f
    act = np.flatnonzero(g_ >= -1e-9 * scale_b)
    lam = np.zeros(0)
    if act.size:
        from scipy.optimize import nnls

        lam = nnls(a[act].T, -grad)[0]
    stat = grad + (a[act].T @ lam if act.size else 0.0)
    scale = 1.0 + np.abs(ref.f).max() + np.abs(ref.H @ u).max()
    return max(float(np.max(np.maximum(g_, 0.0) / scale_b, initial=0.0)), float(np.abs(stat).max()) / scale)


def daqp_solution(ref: Reference) -> np.ndarray | None:
    """DAQP on the hand-built QP (input bounds as its simple bounds); None unless it reports optimal."""
    n = ref.N
    lo = ref.u_min if ref.u_min is not None else np.full(n, -1e30)
    hi = ref.u_max if ref.u_max is not None else np.full(n, 1e30)
    m = ref.ka.shape[0]
    upper = np.concatenate([hi, ref.kb])
    lower = np.concatenate([lo, np.full(m, -1e30)])
    u, _, flag, _ = daqp.solve(ref.H, ref.f, np.ascontiguousarray(ref.ka), upper, lower,
                               np.zeros(n + m, dtype=np.int32))
    return np.asarray(u) if flag == 1 else None


@st.composite
def sized_instances(draw):
    """An instance at one of the benchmark's sizes, with every kind of bound of eq. (50), scalar or per row."""
    P, N = draw(st.sampled_from(SIZES))
    mpc = g.LinearMPC(g.ErrorModel(draw(st.sampled_from([0.05, 0.1, 0.2])), "exact"), P=P, N=N,
                      Q=[500.0, draw(st.floats(0.0, 500.0)), 1000.0], R=draw(st.floats(0.1, 10.0)))
    e = np.array([draw(st.floats(-2.5, 1.0)), draw(st.floats(-6.0, 6.0)), draw(st.floats(-2.0, 2.0))])
    lower = draw(st.floats(-2.5, -0.5))
    upper = lower + draw(st.floats(0.5, 5.0))
    u_min = -draw(st.floats(0.5, 10.0))
    u_max = draw(st.floats(0.5, 10.0))
    if draw(st.booleans()):  # per-row bounds
        lower = np.full(P, lower) + np.array(draw(st.lists(st.floats(-0.3, 0.3), min_size=P, max_size=P)))
        u_max = np.full(N, u_max)
    return Instance(mpc, e, lower, upper, u_min, u_max, False)


@settings(max_examples=80, deadline=None)
@given(sized_instances())
def test_exact_at_every_size_against_quadprog_and_daqp(inst):
    r = inst.mpc.solve_constrained(inst.e, **inst.kwargs)
    ref = Reference(inst)
    u_qp = ref.quadprog_feasible()
    if r.status == "softened":  # no input in the box meets the output rows: quadprog must agree
        assert u_qp is None or ref.violations(u_qp).max() > 1e-9 * ref.v_scale
        return
    assert r.status == "optimal"
    assert kkt_residual(ref, r.u) <= 1e-9
    assert u_qp is not None
    np.testing.assert_allclose(r.u, u_qp, rtol=1e-6, atol=1e-6 * ref.u_scale)
    u_daqp = daqp_solution(ref)
    if u_daqp is not None:
        np.testing.assert_allclose(r.u, u_daqp, rtol=1e-6, atol=1e-6 * ref.u_scale)


@pytest.mark.parametrize(("P", "N"), SIZES)
def test_weakly_active_rows_are_optimal(P, N):
    """Bounds placed exactly at the closed form's own values: every such row is active with a zero multiplier
    (weakly active), so several sets meet the checks to rounding; the answer is still the closed form."""
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=P, N=N, Q=[500, 500, 1000], R=1.0)
    e = np.array([-1.0, -2.0, 0.3])
    u0 = mpc.solve(e)
    y0 = mpc.predict(e, u0)[:, 0]
    r = mpc.solve_constrained(e, lower=float(y0.min()), upper=float(y0.max()), u_min=float(u0.min()),
                              u_max=float(u0.max()))
    assert r.status == "optimal"
    np.testing.assert_allclose(r.u, u0, rtol=1e-9, atol=1e-9 * (1 + np.abs(u0).max()))
    assert np.all(r.u >= u0.min()) and np.all(r.u <= u0.max())


@pytest.mark.parametrize(("P", "N"), SIZES)
def test_more_active_rows_than_inputs(P, N):
    """u_min == u_max pins every input: 2N rows active with N inputs (dependent pairs); with lower == upper
    on top the output rows are equalities that cannot all hold. The pinned input is the answer."""
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=P, N=N, Q=[500, 500, 1000], R=1.0)
    e = np.array([-1.0, -2.0, 0.3])
    r = mpc.solve_constrained(e, u_min=0.7, u_max=0.7)
    assert r.status == "optimal"
    np.testing.assert_allclose(r.u, np.full(N, 0.7), rtol=1e-15)
    r = mpc.solve_constrained(e, lower=-1.5, upper=-1.5, u_min=0.7, u_max=0.7)
    assert r.status == "softened" and np.all(r.u == 0.7)


@pytest.mark.parametrize(("P", "N"), SIZES)
def test_warm_starts_agree_with_a_cold_solver_when_the_active_set_changes(P, N):
    """Along a closed loop (the set changes at the kicks) and in a random order, each answer of the one
    warm solver equals that of a solver without regions (LDP/NNLS on every call) to 1e-9 relative."""
    traj = trajectory(P, N, steps=120, seed=3)
    layout, values = traj.mpc.bounds(**BOUNDS)
    qp = traj.mpc.qp(layout)
    warm, cold = ExactSolver(qp), ExactSolver(qp, method="nnls")
    order = np.r_[np.arange(120), np.random.default_rng(0).permutation(120)]
    sets = set()
    for i in order:
        x = np.concatenate([traj.states[i], values])
        a, b = warm.solve(x), cold.solve(x)
        assert a.status == b.status
        scale = 1.0 + float(np.abs(b.u).max())
        np.testing.assert_allclose(a.u, b.u, rtol=1e-9, atol=1e-9 * scale)
        if a.status == "optimal":
            assert a.active == b.active
            sets.add(a.active)
    assert len(sets) >= 3  # the sequence does change the active set
    assert warm.hits > 0 and warm.walks > 0  # both the warm start and the walk were used


def test_the_cache_refills_when_full(monkeypatch):
    monkeypatch.setattr(exact_mod, "CACHE_BYTES", 1)  # every new region empties the cache
    traj = trajectory(10, 3, steps=60, seed=5)
    layout, values = traj.mpc.bounds(**BOUNDS)
    qp = traj.mpc.qp(layout)
    small, ref = ExactSolver(qp), ExactSolver(qp, method="nnls")
    for e in traj.states:
        x = np.concatenate([e, values])
        np.testing.assert_allclose(small.solve(x).u, ref.solve(x).u, rtol=1e-9, atol=1e-9)
        assert len(small._regions) <= 2


@settings(max_examples=60, deadline=None)
@given(st.floats(1e6, 1e12), st.floats(-3.0, 3.0), st.sampled_from(SIZES))
def test_hard_bounds_hold_exactly_at_any_magnitude(big, shift, size):
    """Huge parameters defeat the rounding margin that lets a region skip the clip: the clip then runs."""
    P, N = size
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=P, N=N, Q=[500, 500, 1000], R=1.0)
    e = np.array([-big, shift * big, 0.0])
    u_min, u_max = -big / 7.0, big / 3.0
    r = mpc.solve_constrained(e, lower=-2.0 * big, u_min=u_min, u_max=u_max)
    assert np.all(r.u >= u_min) and np.all(r.u <= u_max)


def test_region_records_compute_residuals_on_demand():
    """The cheap record has every field of the full one, and its residuals are those of its answer."""
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=3, N=2, Q=[500, 500, 1000], R=1.0)
    e = np.array([-1.5, -1.0, 0.2])
    r = mpc.solve_constrained(e, -2.0, 3.0, -4.0, 4.0)
    assert r.message == "region" and r.validated is None
    layout, values = mpc.bounds(-2.0, 3.0, -4.0, 4.0)
    checked = g.qp.validate(r, mpc.qp(layout).instance(np.concatenate([e, values])))
    assert checked.validated and checked.kkt_residual <= 1e-12
    full = g.qp.QPResult(u=r.u, status=r.status, slack=r.slack, active=r.active, multipliers=r.multipliers,
                         solver=r.solver, dropped=r.dropped, message=r.message)
    assert repr(full) == repr(r)


def test_hard_bound_a_few_ulps_above_the_answer_holds_at_huge_magnitude():
    """u_max a few ulps above the closed form's largest input, with |x| ~ 1e8..1e14: the answer's rounding is
    then as large as its slack, so only the clip keeps it inside (a region must not skip it there)."""
    rng = np.random.default_rng(1)
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=10, N=3, Q=[500, 500, 1000], R=1.0)
    for _ in range(2000):
        big = 10 ** rng.uniform(8, 14)
        e = np.array([rng.uniform(-1, 1), rng.uniform(-5, 5), rng.uniform(-1, 1)]) * big
        u_max = float(mpc.solve(e).max())
        for _ in range(int(rng.integers(1, 64))):
            u_max = float(np.nextafter(u_max, np.inf))
        r = mpc.solve_constrained(e, u_max=u_max)
        assert np.all(r.u <= u_max), (big, r.u - u_max)


@pytest.mark.parametrize(("field", "value", "match"), [
    ("H", np.array([[np.nan, 0.0], [0.0, 1.0]]), "H must be finite"),
    ("A", np.array([[np.inf, 0.0]]), "A must be finite"),
    ("B_q", np.ones((2, 1)), r"B_q has shape \(2, 1\), must be \(1, 1\)"),
    ("F_q", np.ones((3, 1)), r"F_q has shape \(3, 1\), must be \(2, 1\)"),
])
def test_parametric_qp_rejects_bad_data_in_one_line(field, value, match):
    data = {"H": np.eye(2), "A": np.array([[1.0, 0.0]]), "F_q": np.ones((2, 1)), "B_q": np.ones((1, 1))}
    data[field] = value
    with pytest.raises(g.ParameterError, match=match):
        g.qp.ParametricQP(**data)


def test_exact_solver_rejects_an_indefinite_hessian():
    qp = g.qp.ParametricQP(H=np.array([[1.0, 2.0], [2.0, 1.0]]), A=np.ones((1, 2)), F_q=np.ones((2, 1)),
                           B_q=np.ones((1, 1)))
    with pytest.raises(g.ParameterError, match="positive definite"):
        ExactSolver(qp)


def test_shift_moves_each_row_one_step_earlier():
    """Eq. (50)'s rows for P = 3, N = 2 with a lower and an upper input bound: step i's row becomes step
    i - 1's at the next call, a first step's none (-1)."""
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=3, N=2, Q=[500, 500, 1000], R=1.0)
    qp = mpc.qp(g.mpc.Layout(lower=1, u_max=1))
    assert qp.shift == (-1, 0, 1, -1, 3)
    with pytest.raises(g.ParameterError, match="shift"):
        g.qp.ParametricQP(H=qp.H, A=qp.A, F_q=qp.F_q, B_q=qp.B_q, shift=(0, 1))
