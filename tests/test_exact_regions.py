"""The exact solver's cached critical regions: exact at every benchmark size, degenerate sets, warm starts.

Every answer is compared with a second method on a QP rebuilt by hand (``tests.test_constraints.Reference``):
quadprog and DAQP on the same numbers, and the KKT conditions evaluated on the hand-built data.
"""

from __future__ import annotations

import dataclasses
import math

import daqp
import numpy as np
import pytest
from hypothesis import example, given, settings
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
@example(Instance(g.LinearMPC(g.ErrorModel(0.1, "exact"), P=30, N=20, Q=[500.0, 0.0, 1000.0], R=7.437442085900491),
                  np.zeros(3), -2.03125, -0.5745203658985054, -5.03125, 5.0, False))  # cutting planes cycled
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


def test_long_horizon_with_pinned_inputs_does_not_crash():
    """P = 300 (a 30 s horizon, its position rows nearly parallel) with u_min == u_max, as the altitude loop
    meets it when the lift floor passes the thrust ceiling: a nearly dependent row once blocked the primal
    active set and made its KKT matrix singular (LinAlgError from simulate). The pinned input is the answer."""
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=300, N=3, Q=[30, 10, 30], R=1.0)
    pinned = -2.468868207149522
    e = np.array([-0.6360883580328189, -0.2470012035587784, -0.07982305789174489])
    r = mpc.solve_constrained(e, lower=-1.7745491833881166, u_min=pinned, u_max=pinned)
    assert r.status in ("optimal", "softened")
    assert np.all(r.u == pinned)


def test_a_loop_with_a_deadline_imports_the_robust_path_when_built():
    """The closed loop times each QP against its deadline: the exact solver's first robust call must not pay
    for importing SciPy (0.3-0.5 s, a 'late' outcome in the first run of a process only)."""
    import subprocess
    import sys

    code = ("import sys, gmt_mpc as g\n"
            "mpc = g.LinearMPC(g.ErrorModel(0.1, 'exact'), 3, 2, [1, 1, 1], 1.0)\n"
            "mpc.constrained(g.mpc.Layout(lower=1))\n"
            "before = 'scipy.optimize' in sys.modules\n"
            "mpc.constrained(g.mpc.Layout(lower=1), deadline_s=0.1)\n"
            "print(before, 'scipy.optimize' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "True"]


# -- the review's findings (each failed before its fix) ------------------------------------------------------
def test_tiny_parameters_give_the_same_answer_whatever_the_call_before():
    """Checks scaled by their rows' 1-norms made the tolerance absolute: at |x| ~ 1e-8 a neighbouring region
    passed. Eq. (50) is homogeneous in x, so the answer is the scale-1 answer times the scale, on any path."""
    def mpc():
        return g.LinearMPC(g.ErrorModel(0.1, "exact"), P=10, N=3, Q=[500, 500, 1000], R=1.0)
    unit = np.array([1.3970583262775846, 0.5079874066883245, -2.947776914452279])
    other = np.array([-0.1984964374241352, 2.9470645620004605, -3.9223028182868176])
    bounds = {"lower": -2.0, "upper": 3.0, "u_min": -4.0, "u_max": 4.0}
    reference = mpc().solve_constrained(unit, **bounds).u
    for s in (1e-6, 1e-8, 1e-10):
        scaled = {k: v * s for k, v in bounds.items()}
        warm = mpc()
        warm.solve_constrained(other * s, **scaled)
        r = warm.solve_constrained(unit * s, **scaled)
        np.testing.assert_allclose(r.u / s, reference, rtol=1e-9, atol=1e-9)
    # A large parameter that no check depends on much (an inactive u_max) must not loosen the others' test.
    free = {k: v for k, v in bounds.items() if k != "u_max"}
    reference = mpc().solve_constrained(unit, **free).u
    for s in (1e-6, 1e-8):
        scaled = {k: v * s for k, v in free.items()} | {"u_max": 1e3}
        warm = mpc()
        warm.solve_constrained(other * s, **scaled)
        r = warm.solve_constrained(unit * s, **scaled)
        np.testing.assert_allclose(r.u / s, reference, rtol=1e-9, atol=1e-9)


def test_hard_bound_holds_when_the_answer_is_rounding_away_from_it():
    """u = w.x lies 4.8e-12 below the bound x[3] at |x| ~ 4e5: the check's row is tiny, its scaled value
    large, yet u's rounding crosses the bound. The clip always runs."""
    w = np.array([8.527726934581975e-17, 9.216018620669584e-17, -9.093853340784976e-17, 1.0, -2.67551556647487e-16,
                  -5.846105654231311e-16, 8.836433957755603e-17, 6.65161170480894e-16])
    x = np.array([395189.5482994411, 394870.67341912637, 395104.79350867507, 395094.6512024117, 394839.0501163724,
                  395461.40973254346, 395370.38559982495, 395255.3849842321])
    qp = g.qp.ParametricQP(H=np.eye(1), A=np.array([[1.0]]), F_q=-w[None, :], B_q=np.eye(8)[3][None, :], hard=(0,))
    solver = ExactSolver(qp)
    assert solver.solve(x).u[0] <= x[3] and solver.solve_u(x)[0] <= x[3]


def test_two_hard_bounds_on_one_input_the_tighter_holds_in_either_order():
    for b in ([0.3, 2.0], [2.0, 0.3]):
        r = g.qp.solve_qp(np.eye(1), np.array([-1.0]), np.array([[1.0], [1.0]]), np.array(b), hard=(0, 1))
        assert r.u[0] == 0.3


def test_a_bound_exactly_on_the_dropped_euler_row_gets_one_status_on_every_path():
    rng = np.random.default_rng(0)
    mpc = g.LinearMPC(g.ErrorModel(0.1, "euler"), P=3, N=2, Q=[500, 500, 1000], R=1.0)
    for _ in range(500):
        e = rng.uniform(-1, 1, 3)
        layout, values = mpc.bounds(lower=float(mpc.F[0] @ e), u_min=-4.0, u_max=4.0)
        x = np.r_[e, values]
        a = ExactSolver(mpc.qp(layout)).solve(x)
        b = ExactSolver(mpc.qp(layout), method="nnls").solve(x)
        assert a.status == b.status and a.slack == b.slack


@pytest.mark.parametrize(("x", "match"), [(np.array([np.nan, 1.0, 0.0, 0.0]), "finite"),
                                          (np.array([np.inf, 1.0, 0.0, 0.0]), "finite"),
                                          (np.zeros(3), r"shape \(3,\), must be \(4,\)"), ("abc", "real numbers")])
def test_bad_parameters_are_one_line_errors(x, match):
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=3, N=2, Q=[500, 500, 1000], R=1.0)
    solver = ExactSolver(mpc.constraint_qp)
    for call in (solver.solve, solver.solve_u):
        with pytest.raises(g.errors.GmtMpcError, match=match):
            call(x)


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning")
def test_an_overflowing_parameter_fails_and_says_so():
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=3, N=2, Q=[500, 500, 1000], R=1.0)
    r = mpc.solve_constrained(np.zeros(3), lower=1e308, upper=1e308)
    assert r.status == "failed"
    r = mpc.solve_constrained(np.array([1e308, 1e308, 0.0]), lower=-1.0)
    assert r.status == "failed"


@pytest.mark.parametrize(("kwargs", "match"), [({"hard": (5,)}, "hard"), ({"shift": (0.5,)}, "shift"),
                                               ({"H": [[1.0, 2.0], [0.0, 1.0]]}, "symmetric")])
def test_bad_qp_data_are_one_line_errors(kwargs, match):
    data = {"H": np.eye(2), "A": np.array([[1.0, 0.0]]), "F_q": np.ones((2, 1)), "B_q": np.ones((1, 1))} | kwargs
    with pytest.raises(g.ParameterError, match=match):
        ExactSolver(g.qp.ParametricQP(**data))


def test_solver_must_be_a_name():
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=3, N=2, Q=[500, 500, 1000], R=1.0)
    with pytest.raises(g.ParameterTypeError, match="solver"):
        mpc.solve_constrained(np.zeros(3), -2.0, solver=["exact"])


def test_each_path_is_used_and_the_walk_never_needs_the_robust_path_on_feasible_steps():
    """Along a closed loop the warm start, the shift and the walk answer every feasible step: the robust path
    runs only for the softened ones. A region's record has every field of QPResult."""
    traj = trajectory(20, 10, steps=200, seed=2)
    layout, values = traj.mpc.bounds(**BOUNDS)
    solver = ExactSolver(traj.mpc.qp(layout))
    softened = 0
    for e in traj.states:
        r = solver.solve(np.concatenate([e, values]))
        softened += r.status == "softened"
        if r.message == "region":
            assert set(vars(r)) == {f.name for f in dataclasses.fields(g.qp.QPResult)}
    assert solver.hits > 0 and solver.shifts > 0 and solver.walks > 0
    assert solver.robust == softened


def test_the_robust_path_warm_starts_the_next_call(monkeypatch):
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=10, N=3, Q=[500, 500, 1000], R=1.0)
    layout, values = mpc.bounds(**BOUNDS)
    solver = ExactSolver(mpc.qp(layout))
    x = np.concatenate([[-1.0, -2.0, 0.0], values])  # u_max active at every step
    monkeypatch.setattr(solver, "_walk", lambda *a: None)
    monkeypatch.setattr(solver, "_shifted", lambda *a: None)
    first = solver.solve(x)
    assert solver.robust == 1 and first.active and solver._last.active == first.active
    second = solver.solve(x)
    assert solver.hits == 1 and np.array_equal(second.u, first.u)


def test_explicit_law_gives_the_online_answer_and_refuses_too_many_regions():
    """Every region of ExactSolver.explicit, evaluated offline as the compiled engine does (the region whose
    worst check is largest, then the clip), gives the online solver's answer along a closed loop; past the
    cap it is None."""
    traj = trajectory(3, 2, steps=80, seed=5)
    layout, values = traj.mpc.bounds(**BOUNDS)
    solver = ExactSolver(traj.mpc.qp(layout))
    law = solver.explicit(4096)
    assert law is not None and len(law.u) >= 3
    n, kept = solver.qp.H.shape[0], len(solver.qp.kept)
    candidates = sum(math.comb(kept, k) for k in range(min(n, kept) + 1))  # every set of at most n rows
    assert solver.explicit(candidates) is not None and solver.explicit(candidates - 1) is None
    statuses = set()
    for state in traj.states:
        x = np.concatenate([state, values])
        worst = [float((c @ x).min(initial=np.inf)) for c in law.checks]
        best = int(np.argmax(worst))
        u = law.u[best] @ x
        np.minimum.at(u, law.upper_vars, law.upper_map @ x)
        np.maximum.at(u, law.lower_vars, law.lower_map @ x)
        online = solver.solve(x)
        statuses.add(online.status)
        if online.status == "softened":  # no region holds, or a row no input enters is broken
            assert worst[best] < 0.0 or float((law.dropped_map @ x).max(initial=0.0)) > 0.0
            continue
        assert online.status == "optimal" and worst[best] >= -1e-9 * (1 + np.abs(x).max())
        np.testing.assert_allclose(u, online.u, rtol=1e-12, atol=1e-12 * (1 + np.abs(online.u).max()))
    assert "optimal" in statuses


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(SIZES), st.integers(0, 2**32 - 1),
       st.sampled_from([-300, -200, -100, -15, -12, -9, -6, 6, 9, 15, 100, 200, 300]))
def test_the_answer_is_homogeneous_in_the_parameter(size, seed, k):
    """The QP is linear in x, so u(c x) = c u(x) with the same status, on every path (found by a review:
    the robust path's tolerances were absolute, and at |x| ~ 1e-9 it called softened instances optimal).
    Past |x| ~ 1e12 the soft phase's LP (HiGHS, absolute tolerances) may fail: then the status says
    "failed", never a wrong answer with a success status."""
    P, N = size
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=P, N=N, Q=[500.0, 500.0, 1000.0], R=1.0)
    layout, _ = mpc.bounds(lower=-1.0, upper=1.0, u_min=-1.0, u_max=1.0)
    qp = mpc.qp(layout)
    rng = np.random.default_rng(seed)
    x = np.concatenate([rng.normal(size=3) * [1.0, 3.0, 1.0],
                        [-abs(rng.normal()) * 2, abs(rng.normal()) * 3, -abs(rng.normal()) * 4, abs(rng.normal()) * 4]])
    ref = ExactSolver(qp, method="nnls").solve(x)
    c = 10.0 ** k
    for method in ("regions", "nnls"):
        r = ExactSolver(qp, method=method).solve(x * c)
        if k >= 12 and r.status == "failed":
            continue
        assert r.status == ref.status, (method, k)
        np.testing.assert_allclose(r.u / c, ref.u, rtol=1e-9, atol=1e-9 * (1.0 + np.abs(ref.u).max()))


@pytest.mark.parametrize("loose", [1e9, 1e12, 1e100, 1e308])
def test_a_loose_bound_does_not_hide_the_other_rows(loose):
    """An upper bound of 1e9-1e308 used as "no bound" beside O(1) rows: the same answer and status as with
    no upper bound, on every path (a review found a unit-scale robust path that shrank the O(1) rows below
    its tolerances, a softened check scaled by the largest |b|, and softened answers with more violation
    than needed: the cutting planes' tolerance grew with the loose rows). At 1e308 the robust path's data
    can overflow: "failed" then, never a wrong answer."""
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=20, N=10, Q=[500.0, 500.0, 1000.0], R=1.0)
    rng = np.random.default_rng(0)
    for _ in range(80):  # about 40 % softened
        e = rng.normal(size=3) * [2.0, 6.0, 2.0]
        ref = mpc.solve_constrained(e, lower=-2.0, u_min=-4.0, u_max=4.0, solver="exact")
        for method in ("regions", "nnls"):
            layout, values = mpc.bounds(lower=-2.0, upper=loose, u_min=-4.0, u_max=4.0)
            r = ExactSolver(mpc.qp(layout), method=method).solve(np.concatenate([e, values]))
            if loose == 1e308 and r.status == "failed":
                continue
            assert r.status == ref.status, (method, e)
            np.testing.assert_allclose(r.u, ref.u, rtol=1e-9, atol=1e-9 * (1.0 + np.abs(ref.u).max()))


def test_nearly_inconsistent_rows_that_can_hold_give_the_optimum_and_a_consistent_record():
    """A closed-loop state (P = 30, N = 20) whose rows LDP takes for inconsistent, though they can hold (DAQP
    meets them to 1e-12): the answer is the optimum, as DAQP's and quadprog's, and the record's active rows
    are those with a multiplier, which satisfy stationarity (a review found "failed" after 3 s, then an
    "optimal" record whose multipliers missed the cuts)."""
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=30, N=20, Q=[500.0, 500.0, 1000.0], R=1.0)
    e = np.array([-1.798521764904896, -1.2715941169837652, 9.833186219687235])
    ref = Reference(Instance(mpc, e, force_nnls=False, **BOUNDS))
    u_d = daqp_solution(ref)
    assert u_d is not None
    layout, values = mpc.bounds(**BOUNDS)
    qp = mpc.qp(layout)
    x = np.concatenate([e, values])
    data = qp.instance(x)
    for method in ("regions", "nnls"):
        r = ExactSolver(qp, method=method).solve(x)
        assert r.status == "optimal"
        np.testing.assert_allclose(r.u, u_d, rtol=1e-7, atol=1e-7 * (1.0 + np.abs(u_d).max()))
        assert kkt_residual(ref, r.u) <= 1e-9
        assert set(r.active) == set(np.flatnonzero(r.multipliers).tolist())
        scale = 1.0 + np.abs(data.f).max()
        assert np.abs(data.H @ r.u + data.f + data.A.T @ r.multipliers).max() <= 1e-9 * scale


def test_solve_array_checks_what_it_cannot_answer():
    """The hot path's array: a wrong length or a NaN is the one-line error of solve() (found by a review: a
    short parameter was read past its end), and the answer is solve()'s."""
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=3, N=2, Q=[500.0, 500.0, 1000.0], R=1.0)
    layout, values = mpc.bounds(**BOUNDS)
    solver = ExactSolver(mpc.qp(layout))
    x = np.array([0.1, 0.0, 0.0, *values.tolist()])
    expected = solver.solve(x).u.copy()
    for bad, match in ((x[:-1], "shape"), (np.r_[x, 1e9], "shape"), (np.r_[np.nan, x[1:]], "finite")):
        with pytest.raises(g.ParameterError, match=match):
            solver.solve_array(bad)
    np.testing.assert_array_equal(solver.solve_array(x.copy()).u, expected)


def test_explicit_refuses_a_large_qp_before_building_any_region(monkeypatch):
    """P = 20, N = 10 with a lower output bound and input bounds has millions of candidate sets: None, at
    once (a review found it building every set first, gigabytes)."""
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=20, N=10, Q=[500.0, 500.0, 1000.0], R=1.0)
    layout, _ = mpc.bounds(lower=-2.0, u_min=-4.0, u_max=4.0)
    solver = ExactSolver(mpc.qp(layout))
    monkeypatch.setattr(solver, "_build", lambda s: pytest.fail("a region was built"))
    assert solver.explicit(4096) is None


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning")
def test_a_finite_parameter_near_the_float_limit_never_raises():
    """Found by a review: a softened slack scaled past the float range raised OverflowError."""
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=3, N=2, Q=[500.0, 500.0, 1000.0], R=1.0)
    for e in ([1.5e308] * 3, [0.0, 1.7e308, 0.0], [1e307, -1e307, 1e307]):
        r = mpc.solve_constrained(np.array(e), -1.0, 1.0, -1.0, 1.0)
        assert r.status in ("softened", "failed")
        assert r.status == "failed" or np.all(np.abs(r.u) <= 1.0)


def test_a_late_exact_answer_is_kept_not_solved_again():
    """The exact solver as its own policy's backend with a deadline it misses: the outcome is "late" and
    the answer its own, from one call (found by a review: it was solved a second time)."""
    from gmt_mpc.qp.policy import Fallback

    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=10, N=3, Q=[500.0, 500.0, 1000.0], R=1.0)
    layout, values = mpc.bounds(**BOUNDS)
    qp = mpc.qp(layout)
    exact = ExactSolver(qp)
    policy = Fallback(qp, exact, exact, deadline_us=0.0)
    x = np.concatenate([[-1.5, -3.0, 0.0], values])
    result, outcome, _ = policy.solve(x)
    calls = exact.hits + exact.shifts + exact.walks + exact.recalls + exact.robust
    assert outcome == "late" and calls == 1
    np.testing.assert_array_equal(result.u, ExactSolver(qp).solve(x).u)
