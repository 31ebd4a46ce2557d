"""Eq. (50) in full: output bounds (soft, both sides, scalar or per step) and input bounds (hard).

Every reference here is built independently of the code under test: the predictions by rolling the
discrete model ``(A, B)`` forward step by step (not the package's ``F``, ``G``), the feasible optimum by
quadprog (Goldfarb-Idnani, a dual active-set code), the least total violation by ``scipy.optimize.linprog``
and the lexicographic second stage by quadprog on the lifted ``(E, s)`` problem.
"""

from __future__ import annotations

import contextlib
import itertools
from dataclasses import dataclass, replace
from unittest import mock

import numpy as np
import pytest
import quadprog
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

import gmt_mpc as g
from gmt_mpc.errors import ParameterTypeError
from gmt_mpc.qp import ExactSolver, available, kernels, solve_qp
from gmt_mpc.qp import exact as exact_mod
from gmt_mpc.qp.policy import Fallback
from gmt_mpc.qp.problem import VALIDATION_TOL
from tests.conftest import mutation_scope

FAST = settings(max_examples=120, deadline=None)
SOME = settings(max_examples=60, deadline=None)


# -- instances ---------------------------------------------------------------------------------------------
@dataclass
class Instance:
    mpc: g.LinearMPC
    e: np.ndarray
    lower: object
    upper: object
    u_min: object
    u_max: object
    force_nnls: bool

    @property
    def kwargs(self) -> dict:
        return {"lower": self.lower, "upper": self.upper, "u_min": self.u_min, "u_max": self.u_max}


MODES = ("lower", "lower+upper", "vector", "box", "all")


@st.composite
def instances(draw, modes=MODES, max_p=10):
    """A random loop, a state, and bounds of one kind (``mode``); about half the instances are infeasible."""
    disc = draw(st.sampled_from(["euler", "exact"]))
    Ts = draw(st.floats(0.05, 0.3))
    P = draw(st.integers(1, max_p))
    N = draw(st.integers(1, min(P, 4)))
    q = draw(st.tuples(st.floats(0.0, 1e3), st.floats(0.0, 1e3), st.floats(0.0, 1e3)))
    R = draw(st.floats(0.01, 10.0))
    mpc = g.LinearMPC(g.ErrorModel(Ts, disc), P=P, N=N, Q=q, R=R)
    e = np.array([draw(st.floats(-3.0, 1.0)), draw(st.floats(-3.0, 3.0)), draw(st.floats(-1.0, 1.0))])
    mode = draw(st.sampled_from(modes))
    lower = upper = u_min = u_max = None
    if mode in ("lower", "lower+upper", "all"):
        lower = draw(st.floats(-2.5, 0.5))
    if mode in ("lower+upper", "all"):
        upper = lower + draw(st.floats(-0.5, 3.0))  # a negative width makes the outputs inconsistent
    if mode in ("box", "all"):
        which = draw(st.sampled_from(["both", "min", "max"])) if mode == "box" else "both"
        lo = draw(st.floats(-30.0, 5.0))
        hi = lo + draw(st.floats(0.0, 40.0))
        u_min = lo if which in ("both", "min") else None
        u_max = hi if which in ("both", "max") else None
    if mode == "vector":
        lower = np.array(draw(st.lists(st.floats(-2.5, 0.5), min_size=P, max_size=P)))
        if draw(st.booleans()):
            upper = lower + np.array(draw(st.lists(st.floats(-0.2, 3.0), min_size=P, max_size=P)))
        if draw(st.booleans()):
            lo = np.array(draw(st.lists(st.floats(-30.0, 5.0), min_size=N, max_size=N)))
            u_min = lo
            u_max = lo + np.array(draw(st.lists(st.floats(0.0, 40.0), min_size=N, max_size=N)))
    return Instance(mpc, e, lower, upper, u_min, u_max, draw(st.booleans()))


@contextlib.contextmanager
def solver_path(force_nnls: bool):
    """Force the exact solver's LDP/NNLS path (METHOD = "nnls") for solvers built inside."""
    if force_nnls:
        with mock.patch.object(exact_mod, "METHOD", "nnls"):
            yield
    else:
        yield


# -- the independent reference -------------------------------------------------------------------------------
class Reference:
    """The problem rebuilt by hand from the model's ``(A, B)``.

    ``y(u) = c + M u`` are the predicted positions (rows i = 1..P), ``J(u) = 1/2 u'Hu + f'u`` the cost
    (eq. 49 halved, without the constant), and the soft rows are ``a_i u <= b_i`` for the output bounds.
    """

    def __init__(self, inst: Instance) -> None:
        mpc, e = inst.mpc, inst.e
        A, B = mpc.model.A, mpc.model.B[:, 0]
        P, N = mpc.P, mpc.N
        phi = np.zeros((3 * P, 3))
        gam = np.zeros((3 * P, N))
        s_e, s_u = np.eye(3), np.zeros((3, N))
        for i in range(P):  # e(k+i+1) = A e(k+i) + B u(k+i), u = 0 after the control horizon
            s_e = A @ s_e
            s_u = A @ s_u
            if i < N:
                s_u[:, i] += B
            phi[3 * i:3 * i + 3] = s_e
            gam[3 * i:3 * i + 3] = s_u
        qbar = np.kron(np.eye(P), mpc.Q)
        self.H = gam.T @ qbar @ gam + np.diag(mpc.R)
        self.f = gam.T @ qbar @ phi @ e
        self.c = (phi @ e)[0::3]
        self.M = gam[0::3]
        self.N, self.P = N, P
        full = lambda v, n: None if v is None else np.broadcast_to(np.asarray(v, dtype=float), (n,))  # noqa: E731
        self.lower, self.upper = full(inst.lower, P), full(inst.upper, P)
        self.u_min, self.u_max = full(inst.u_min, N), full(inst.u_max, N)
        a, b = [], []
        if self.lower is not None:  # lower - y <= 0
            a.append(-self.M)
            b.append(self.c - self.lower)
        if self.upper is not None:  # y - upper <= 0
            a.append(self.M)
            b.append(self.upper - self.c)
        self.a = np.vstack(a) if a else np.zeros((0, N))
        self.b = np.concatenate(b) if b else np.zeros(0)
        # A row no input enters (C B = 0 under Euler: exactly 0.0 by construction of the rollout).
        self.zero = np.max(np.abs(self.a), axis=1, initial=0.0) <= 1e-12 * max(np.abs(self.M).max(), 1.0)
        self.ka, self.kb = self.a[~self.zero], self.b[~self.zero]
        self.u_scale = 1.0 + max(np.abs(np.linalg.solve(self.H, self.f)).max(), *(
            np.abs(v).max() for v in (self.u_min, self.u_max) if v is not None), 0.0)
        # Scale of a soft row's terms: |bound| + |c| + |M| |u| (position units).
        self.v_scale = 1.0 + np.abs(self.c).max() + np.abs(self.M).max() * self.u_scale * N + max(
            (np.abs(v).max() for v in (self.lower, self.upper) if v is not None), default=0.0)

    def cost(self, u: np.ndarray) -> float:
        return float(0.5 * u @ self.H @ u + self.f @ u)

    def positions(self, u: np.ndarray) -> np.ndarray:
        return self.c + self.M @ u

    def violations(self, u: np.ndarray) -> np.ndarray:
        """``max(0, a_i u - b_i)`` of every soft row (dropped ones included)."""
        return np.maximum(self.a @ u - self.b, 0.0)

    def box_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """The hard rows in quadprog's form ``C' u >= d``: ``u >= u_min``, ``-u >= -u_max``."""
        c, d = [], []
        if self.u_min is not None:
            c.append(np.eye(self.N))
            d.append(self.u_min)
        if self.u_max is not None:
            c.append(-np.eye(self.N))
            d.append(-self.u_max)
        return (np.vstack(c) if c else np.zeros((0, self.N))), (np.concatenate(d) if d else np.zeros(0))

    def quadprog_feasible(self) -> np.ndarray | None:
        """min J over the box and the kept soft rows by quadprog; None when quadprog finds them inconsistent."""
        c_box, d_box = self.box_rows()
        eq_c, eq_d = np.zeros((0, self.N)), np.zeros(0)
        ka, kb = self.ka, self.kb
        if self.lower is not None and self.upper is not None:
            # lower_i == upper_i: give quadprog the equality (it declares the pair of opposite rows inconsistent)
            keep = ~self.zero[:self.P]
            same = (self.lower == self.upper) & keep
            eq_c, eq_d = self.M[same], (self.lower - self.c)[same]
            rows = np.r_[~same & keep, ~same & keep]
            ka, kb = self.a[rows], self.b[rows]
        C = np.vstack([eq_c, c_box, -ka])
        d = np.concatenate([eq_d, d_box, -kb])
        if C.shape[0] == 0:
            return -np.linalg.solve(self.H, self.f)
        try:
            return quadprog.solve_qp(self.H, -self.f, C.T, d, eq_c.shape[0])[0]
        except ValueError as exc:  # "constraints are inconsistent, no solution"
            assert "inconsistent" in str(exc)
            return None

    def least_violation(self) -> float:
        """V*: least sum of the kept rows' violations over the box, an LP in ``[u, s]`` (HiGHS)."""
        n, ns = self.N, self.ka.shape[0]
        bounds = [(None if self.u_min is None else float(self.u_min[j]),
                   None if self.u_max is None else float(self.u_max[j])) for j in range(n)]
        res = linprog(np.r_[np.zeros(n), np.ones(ns)], A_ub=np.hstack([self.ka, -np.eye(ns)]), b_ub=self.kb,
                      bounds=[*bounds, *[(0.0, None)] * ns], method="highs",
                      options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10})
        assert res.status == 0, res.message
        return float(res.fun)

    def second_stage(self, v_cap: float, eps: float) -> tuple[np.ndarray, float, float]:
        """min J(u) + eps/2 |s|^2 over box, ``a u - s <= b``, ``s >= 0``, ``sum s <= v_cap + delta`` (quadprog).

        Returns ``u``, the multiplier of the cap (the slope of the least cost in the cap) and ``delta``.
        """
        n, ns = self.N, self.ka.shape[0]
        G = np.zeros((n + ns, n + ns))
        G[:n, :n] = self.H
        G[n:, n:] = eps * np.eye(ns)
        a = -np.r_[self.f, np.zeros(ns)]
        c_box, d_box = self.box_rows()
        # inputs with u_min == u_max are equalities (quadprog calls the pair of opposite rows inconsistent)
        fixed = (np.zeros(n, dtype=bool) if self.u_min is None or self.u_max is None
                 else np.asarray(self.u_min == self.u_max))
        eq_c = np.hstack([np.eye(n)[fixed], np.zeros((int(fixed.sum()), ns))])
        eq_d = self.u_min[fixed] if fixed.any() else np.zeros(0)
        free = np.r_[~fixed, ~fixed] if (self.u_min is not None and self.u_max is not None) else np.ones(
            c_box.shape[0], dtype=bool)
        rows = [eq_c, np.hstack([c_box[free], np.zeros((int(free.sum()), ns))]),
                np.hstack([np.zeros((ns, n)), np.eye(ns)]),  # s >= 0
                np.hstack([-self.ka, np.eye(ns)]),  # s >= a u - b
                np.r_[np.zeros(n), -np.ones(ns)][None, :]]  # -sum s >= -v_cap
        C = np.vstack(rows)
        d = np.concatenate([eq_d, d_box[free], np.zeros(ns), -self.kb, [-v_cap]])
        for delta in (1e-9, 1e-7):  # quadprog may call a cap met to rounding inconsistent
            try:
                relaxed = d - np.r_[np.zeros(d.size - 1), delta * self.v_scale]
                z, _, _, _, lam, _ = quadprog.solve_qp(G, a, C.T, relaxed, eq_c.shape[0])
                return z[:n], float(lam[-1]), delta * self.v_scale
            except ValueError:
                pass
        raise AssertionError("the second-stage reference found no point")


def solved(inst: Instance) -> tuple[g.qp.QPResult, Reference]:
    with solver_path(inst.force_nnls):
        r = inst.mpc.solve_constrained(inst.e, **inst.kwargs)
    return r, Reference(inst)


# -- 1. random instances against the references -------------------------------------------------------------
def test_reference_rebuilds_the_packages_cost():
    """The hand rollout agrees with the package's H and f (so the cost J compared below is the same J)."""
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=6, N=3, Q=[500, 20, 1000], R=[1.0, 2.0, 3.0])
    e = np.array([-1.2, 0.4, 0.3])
    ref = Reference(Instance(mpc, e, -2.0, None, None, None, False))
    np.testing.assert_allclose(ref.H, mpc.H, rtol=1e-12)
    np.testing.assert_allclose(ref.f, mpc._fq @ e, rtol=1e-12, atol=1e-12)
    u = np.array([0.3, -1.0, 2.0])
    np.testing.assert_allclose(ref.positions(u), mpc.predict(e, u)[:, 0], rtol=1e-12, atol=1e-12)


@FAST
@given(instances())
def test_input_bounds_always_hold(inst):
    r, ref = solved(inst)
    assert r.u.shape == (inst.mpc.N,) and np.all(np.isfinite(r.u))
    assert r.status in ("optimal", "softened")
    # Hard rows hold exactly: the solver clips its answer into the box as its last step.
    if ref.u_min is not None:
        assert np.all(r.u >= ref.u_min)
    if ref.u_max is not None:
        assert np.all(r.u <= ref.u_max)


@pytest.mark.parametrize("path", ["default", "nnls"])
@FAST
@given(inst=instances())
@example(inst=Instance(g.LinearMPC(g.ErrorModel(0.25, "exact"), 1, 1, [0, 0, 0], 1.0), np.array([0.0, 2.0, 0.0]),
                       0.0, -2.0**-14, None, None, False))  # the NNLS bug's reproducer, found by this test
def test_against_quadprog_and_least_violation(path, inst):
    """``default``: the cached regions (NNLS when their walk fails); ``nnls``: always NNLS."""
    m = inst.mpc  # a fresh MPC: the @example instance is shared by both paths, and MPCs cache their solvers
    inst = replace(inst, mpc=g.LinearMPC(m.model, m.P, m.N, m.Q, m.R), force_nnls=path == "nnls")
    r, ref = solved(inst)
    if inst.force_nnls:
        assert r.message == "nnls"
    viol = ref.violations(r.u)
    dropped_viol = float(viol[ref.zero].sum())
    # Slack is the largest violation of any soft row, dropped ones included; 0.0 when optimal.
    if r.status == "optimal":
        assert r.slack == 0.0
    else:
        assert r.slack == pytest.approx(float(viol.max(initial=0.0)), rel=1e-9, abs=1e-9 * ref.v_scale)
    u_qp = ref.quadprog_feasible()
    v_star = ref.least_violation()
    tol_v = 1e-7 * ref.v_scale
    v_exact = float(viol[~ref.zero].sum())
    if u_qp is None and v_star <= tol_v:  # feasible to rounding, yet quadprog says not: no reference u
        assert v_exact <= tol_v
        return
    if u_qp is not None:
        # Feasible on the kept rows: both codes end in the KKT system of the same active set, so they agree
        # to rounding times the conditioning of H (<~1e6 here); 1e-7 relative leaves a wide margin.
        if dropped_viol > 0.0:
            assert r.status == "softened" and r.slack > 0.0
        else:
            assert r.status == "optimal"
        np.testing.assert_allclose(r.u, u_qp, rtol=1e-7, atol=1e-7 * ref.u_scale)
        return
    # Infeasible: lexicographic optimum. V* from HiGHS at 1e-10 feasibility tolerance (on each of <= 2P rows)
    # and the solver's own stopping rule (violation <= V* + 1e-9 (1 + V*)) are both far below 1e-7 v_scale.
    assert r.status == "softened"
    assert v_exact <= v_star + tol_v
    # Second stage, independently: min J over {box, total violation <= V* + delta}, with eps/2 |s|^2 added so
    # that quadprog's Hessian is positive definite. Bounds on the gap J(exact) - J(ref):
    #   * the regularisation makes J(ref) larger by at most eps/2 |s|^2 <= eps/2 (V* + delta)^2;
    #   * a violation cap off by dv (delta, tol_v, LP error) moves the least cost by about lambda dv, with
    #     lambda the cap's multiplier (x2 for the curvature of the least cost in the cap);
    #   * rounding: 1e-8 relative to the cost's terms |H| (1+|u|)^2 + |f| (1+|u|).
    eps = 1e-6 * float(np.max(np.diag(ref.H)))
    u_ref, lam, delta = ref.second_stage(v_star, eps)
    assert np.all(np.isfinite(u_ref))
    assert float(ref.violations(u_ref)[~ref.zero].sum()) <= v_star + delta + tol_v
    um = 1.0 + max(np.abs(r.u).max(), np.abs(u_ref).max())
    tol_round = 1e-8 * (1.0 + np.abs(ref.H).max() * um**2 + np.abs(ref.f).max() * um)
    tol_j = 0.5 * eps * (v_star + delta) ** 2 + 2.0 * abs(lam) * (delta + tol_v) + tol_round
    j_exact, j_ref = ref.cost(r.u), ref.cost(u_ref)
    assert j_exact <= j_ref + tol_j, (j_exact, j_ref, tol_j)
    assert j_exact >= j_ref - tol_j, (j_exact, j_ref, tol_j)


@FAST
@given(instances())
def test_closed_form_returned_exactly_when_it_meets_every_bound(inst):
    mpc, e = inst.mpc, inst.e
    ref = Reference(inst)
    u0 = -np.linalg.solve(ref.H, ref.f)  # eq. (51), from the hand-built H and f
    margins = [-(ref.a @ u0 - ref.b)]  # every output row, dropped ones included
    if ref.u_min is not None:
        margins.append(u0 - ref.u_min)
    if ref.u_max is not None:
        margins.append(ref.u_max - u0)
    worst = float(np.min(np.concatenate(margins), initial=np.inf))
    tol = 1e-9 * (ref.v_scale + ref.u_scale)  # rounding of the two ways of computing u0 and y(u0)
    assume(abs(worst) > tol)  # on a bound to rounding the decision is either way
    with solver_path(inst.force_nnls):
        r = mpc.solve_with_fallback(e, **inst.kwargs)
        qp = mpc.solve_constrained(e, **inst.kwargs)
    if worst > tol:
        assert r.status == "none" and r.solver == "closed-form" and r.slack == 0.0
        np.testing.assert_allclose(r.u, u0, rtol=1e-9, atol=1e-9 * ref.u_scale)
        np.testing.assert_allclose(r.u, mpc.solve(e), rtol=1e-12, atol=1e-12 * ref.u_scale)
        # the QP's optimum is then the closed form too
        assert qp.status == "optimal"
        np.testing.assert_allclose(qp.u, u0, rtol=1e-8, atol=1e-8 * ref.u_scale)
    else:
        assert r.status != "none" and r.solver == "exact"
        np.testing.assert_array_equal(r.u, qp.u)
        assert r.status == qp.status


# -- 2. hand-derived cases --------------------------------------------------------------------------------
def test_hand_single_step_needs_more_than_the_box():
    # exact ZOH, P = N = 1: y = e + Ts de + Ts^2/2 u = -2.3 + 0.005 u; y >= -2 needs u = 60 > u_max = 9.
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=1, N=1, Q=[1, 1, 1], R=1.0)
    e = [-2.3, 0.0, 0.0]
    free = mpc.solve_constrained(e, lower=-2.0)
    assert free.status == "optimal" and free.slack == 0.0
    np.testing.assert_allclose(free.u, [60.0], rtol=1e-12)
    r = mpc.solve_constrained(e, lower=-2.0, u_min=-9.0, u_max=9.0)
    assert r.status == "softened"
    np.testing.assert_allclose(r.u, [9.0], rtol=0, atol=1e-12)
    assert r.slack == pytest.approx(-2.0 - (-2.3 + 0.005 * 9.0), abs=1e-12)  # 0.255


def test_hand_inconsistent_outputs_least_violation_then_cost():
    # lower = 1 > upper = -1 on the one step: total violation (1 - y)+ + (y + 1)+ >= 2, = 2 on y in [-1, 1];
    # among those the least cost. P = N = 1 exact: y = e + 0.005 u.
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=1, N=1, Q=[1, 1, 1], R=1.0)
    # e = 0: the closed form u = 0 gives y = 0 inside [-1, 1], so it is the answer; each row is 1 off.
    r = mpc.solve_constrained([0.0, 0.0, 0.0], lower=1.0, upper=-1.0)
    assert r.status == "softened"
    np.testing.assert_allclose(r.u, [0.0], atol=1e-12)
    assert r.slack == pytest.approx(1.0, abs=1e-12)
    # e = 3: the closed form stays above y = 1, so the least-cost point of the set is y = 1: u = -400.
    e = np.array([3.0, 0.0, 0.0])
    assert mpc.predict(e, mpc.solve(e))[0, 0] > 1.0
    r = mpc.solve_constrained(e, lower=1.0, upper=-1.0)
    assert r.status == "softened"
    np.testing.assert_allclose(r.u, [-400.0], rtol=1e-9)
    assert r.slack == pytest.approx(2.0, abs=1e-9)  # y = 1: upper off by 2, lower met


def test_hand_l1_weighs_rows_by_their_position_violation():
    # exact ZOH, P = 2, N = 1, e = 0: y1 = 0.005 u, y2 = 0.015 u. y1 >= 0.5 needs u >= 100, y2 <= 0.3 needs
    # u <= 20. Total violation: 0.5 - 0.005 u for u <= 20, 0.2 + 0.01 u on [20, 100]: least at u = 20 (0.4).
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=2, N=1, Q=[1, 1, 1], R=1.0)
    r = mpc.solve_constrained([0.0, 0.0, 0.0], lower=[0.5, -100.0], upper=[100.0, 0.3])
    assert r.status == "softened"
    np.testing.assert_allclose(r.u, [20.0], rtol=1e-9)
    assert r.slack == pytest.approx(0.4, abs=1e-9)


def test_hand_euler_dropped_row_and_clipped_input():
    # Euler, P = N = 1: y = e + Ts de = -2.8 + 0.3 = -2.5 < -2 whatever u (C B = 0): row dropped, slack 0.5.
    # The cost sees u only through de(k+1) = 3 + 0.1 u: u0 = -100*0.1*3 / (100*0.01 + 0.01) = -29.7 -> -9.
    mpc = g.LinearMPC(g.ErrorModel(0.1, "euler"), P=1, N=1, Q=[1, 100, 1], R=0.01)
    e = [-2.8, 3.0, 0.0]
    np.testing.assert_allclose(mpc.solve(e), [-30.0 / 1.01], rtol=1e-12)
    r = mpc.solve_constrained(e, lower=-2.0, u_min=-9.0, u_max=9.0)
    assert r.dropped == (0,)
    assert r.status == "softened"
    np.testing.assert_allclose(r.u, [-9.0], atol=1e-12)
    assert r.slack == pytest.approx(0.5, abs=1e-12)
    assert mpc.solve_with_fallback(e, lower=-2.0, u_min=-9.0, u_max=9.0).status == "softened"


@pytest.mark.parametrize("method", ["regions", "nnls"])
def test_nnls_path_detects_near_inconsistent_rows(method, monkeypatch):
    # u >= 100 and u <= 99.99 (both soft): total violation (100 - u)+ + (u - 99.99)+ = 0.01 on [99.99, 100],
    # least cost 1/2 u^2 there at u = 99.99; slack 0.01.
    monkeypatch.setattr(exact_mod, "METHOD", method)
    r = solve_qp(np.eye(1), [0.0], [[-1.0], [1.0]], [-100.0, 99.99])
    assert r.status == "softened"
    np.testing.assert_allclose(r.u, [99.99], rtol=1e-12)
    assert r.slack == pytest.approx(0.01, rel=1e-9)
    # The same in eq. (50): exact ZOH, P = N = 1, Q = 0, y = 0.5 + Ts^2/2 u, 0 <= y <= -2^-14.
    mpc = g.LinearMPC(g.ErrorModel(0.25, "exact"), P=1, N=1, Q=[0, 0, 0], R=1.0)
    r = mpc.solve_constrained([0.0, 2.0, 0.0], lower=0.0, upper=-2.0**-14)
    assert r.status == "softened"
    np.testing.assert_allclose(r.u, [-16.0], rtol=1e-12)  # y = 0: least |u| among the least violation
    assert r.slack == pytest.approx(2.0**-14, rel=1e-9)


def test_least_violation_when_every_step_is_inconsistent():
    # exact ZOH, P = N = 4: y = M u with M invertible, so every y_i can sit in [upper, lower] = [-2.5, -2], where
    # each step's violation (-2 - y)+ + (y + 2.5)+ is its least, 0.5: V* = 4 * 0.5 = 2 (e.g. y = -2.25 all).
    mpc = g.LinearMPC(g.ErrorModel(0.25, "exact"), P=4, N=4, Q=[0, 0, 0], R=1.0)
    r = mpc.solve_constrained([0.0, 0.0, 0.0], lower=-2.0, upper=-2.5)
    y = mpc.predict([0.0, 0.0, 0.0], r.u)[:, 0]
    assert r.status == "softened"
    total = float(np.sum(np.maximum(-2.0 - y, 0.0) + np.maximum(y + 2.5, 0.0)))
    assert total == pytest.approx(2.0, abs=1e-9)  # exact gives 2.5 (y = [-2, -2.5, -1.5, -2])
    assert np.all((y >= -2.5 - 1e-9) & (y <= -2.0 + 1e-9))  # the least cost (|u|^2 / 2) among those


def test_degenerate_feasible_optimum_is_optimal():
    # Euler, P = 6, N = 3, lower = 0: at the optimum y = [1, 0.36, 0, 0, 0, 0]: four rows active, three inputs.
    mpc = g.LinearMPC(g.ErrorModel(0.25, "euler"), P=6, N=3, Q=[1, 0, 724], R=2.0)
    inst = Instance(mpc, np.array([1.0, 0.0, 0.0]), 0.0, None, None, None, False)
    u_qp = Reference(inst).quadprog_feasible()
    assert u_qp is not None
    r = mpc.solve_constrained(inst.e, lower=0.0)
    np.testing.assert_allclose(r.u, u_qp, rtol=1e-7, atol=1e-7)  # the input is right ...
    assert r.status == "optimal" and r.slack == 0.0  # ... the status is not


# -- 3. the two exact methods ---------------------------------------------------------------------------------
@SOME
@given(instances(modes=("all", "vector"), max_p=6))
def test_nnls_path_equals_regions(inst):
    layout, values = inst.mpc.bounds(**inst.kwargs)
    qp = inst.mpc.qp(layout)
    enum = ExactSolver(qp)
    with solver_path(True):
        ldp = ExactSolver(qp)
    assert enum.method == "regions" and ldp.method == "nnls"
    x = np.concatenate([inst.e, values])
    a, b = enum.solve(x), ldp.solve(x)
    scale = 1.0 + float(np.abs(a.u).max())
    assert a.status == b.status
    # Same active set -> the same KKT system, solved from differently rounded data: 1e-9 relative.
    np.testing.assert_allclose(a.u, b.u, rtol=1e-9, atol=1e-9 * scale)
    assert a.slack == pytest.approx(b.slack, rel=1e-9, abs=1e-9 * scale)
    np.testing.assert_allclose(enum.solve_u(x), a.u, rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(ldp.solve_u(x), b.u, rtol=1e-9, atol=1e-9 * scale)


# -- 4. other backends through the fallback policy ------------------------------------------------------------
BACKENDS = [name for name in ("qpsolvers:quadprog", "daqp", "qpsolvers:daqp") if name in available()]


@pytest.mark.skipif(not BACKENDS, reason="no active-set backend installed")
@pytest.mark.parametrize("name", BACKENDS)
@SOME
@given(inst=instances())
def test_backends_through_fallback(name, inst):
    mpc = inst.mpc
    layout, values = mpc.bounds(**inst.kwargs)
    x = np.concatenate([inst.e, values])
    exact = mpc.constrained(layout, "exact").backend.solve(x)
    loop = mpc.constrained(layout, name)
    assert isinstance(loop.policy, Fallback) and not loop.policy.trusted
    res, outcome, _ = loop.policy.solve(x)
    if exact.status == "softened" and exact.slack > VALIDATION_TOL * (1.0 + np.abs(mpc.qp(layout).instance(x).b).max()):
        # the hard QP has no point (its failure, or exception, is right: exact answers) or only rows with no
        # input are broken (the backend's own softened answer): recorded as softened either way
        assert outcome == "softened"
        if res.solver == "exact":
            np.testing.assert_array_equal(res.u, exact.u)
        return
    scale = 1.0 + float(np.abs(exact.u).max())
    # quadprog and DAQP are active-set codes that end in the KKT system of the active set: 1e-7 as above.
    data = mpc.qp(layout).instance(x)
    if outcome in ("failed", "invalid"):  # the backend's answer was not used: exact's replaces it
        assert res.solver == "exact"
        np.testing.assert_array_equal(res.u, exact.u)
        return
    if exact.status == "optimal" or exact.slack <= VALIDATION_TOL * (1.0 + np.abs(data.b).max()):
        # (validation accepts a violation below its tolerance, so a near-feasible instance may pass as optimal)
        assert outcome in ("optimal", "softened"), (outcome, res)
        atol = 1e-7 * scale
        if res.solver == loop.backend.name:  # the backend's answer was accepted (optimal, or softened by a
            # dropped row alone): it may break a row by the validation tolerance, i.e. move u by it over the row norm
            assert g.qp.validate(res, data).validated
            kept = list(mpc.qp(layout).kept)
            norms = np.linalg.norm(data.A[kept], axis=1) if kept else np.ones(1)
            atol += VALIDATION_TOL * (1.0 + float(np.abs(data.b).max(initial=0.0))) / float(norms.min())
        np.testing.assert_allclose(res.u, exact.u, rtol=1e-7, atol=atol)
    else:
        assert exact.status == "softened"
        assert outcome == "softened", (outcome, res)
        np.testing.assert_allclose(res.u, exact.u, rtol=1e-7, atol=1e-7 * scale)
        assert res.slack == pytest.approx(exact.slack, rel=1e-7, abs=1e-7 * scale)


# -- 5. bad inputs ---------------------------------------------------------------------------------------------
@pytest.fixture(scope=mutation_scope)
def mpc3():
    return g.LinearMPC(g.ErrorModel(0.1, "exact"), P=3, N=2, Q=[500, 500, 1000], R=1.0)


E0 = [-1.0, 0.0, 0.0]


@pytest.mark.parametrize("kwargs", [{"u_min": 1.0, "u_max": -1.0}, {"u_min": [0.0, 2.0], "u_max": [1.0, 1.0]},
                                    {"u_min": [0.0, 2.0], "u_max": 1.5}, {"u_min": 3.0, "u_max": [5.0, 2.0]}])
def test_u_min_above_u_max_is_rejected(mpc3, kwargs):
    for call in (mpc3.solve_constrained, mpc3.solve_with_fallback):
        with pytest.raises(g.ParameterError, match=r"u_min.*u_max"):
            call(E0, lower=-2.0, **kwargs)


def test_equal_input_bounds_are_allowed(mpc3):
    r = mpc3.solve_constrained(E0, u_min=0.5, u_max=0.5)
    assert r.status == "optimal"
    # The KKT solve of the two active bounds lands within an ulp of 0.5 (not exactly on it).
    np.testing.assert_allclose(r.u, [0.5, 0.5], rtol=1e-15)


@pytest.mark.parametrize("name", ["lower", "upper", "u_min", "u_max"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), "vector-nan"])
def test_non_finite_bounds_are_rejected(mpc3, name, bad):
    size = 3 if name in ("lower", "upper") else 2
    value = np.r_[np.zeros(size - 1), np.nan] if bad == "vector-nan" else bad
    with pytest.raises(g.ParameterError, match=name):
        mpc3.solve_constrained(E0, **{name: value})
    with pytest.raises(g.ParameterError, match=name):
        mpc3.bounds(**{name: value})


@pytest.mark.parametrize(("name", "value"), [("lower", [-2.0, -2.0]), ("upper", np.ones(4)), ("u_min", [0.0] * 3),
                                             ("u_max", [1.0])])
def test_wrong_length_bounds_are_rejected(mpc3, name, value):
    with pytest.raises(g.ParameterError, match=name):
        mpc3.solve_constrained(E0, **{name: value})


@pytest.mark.parametrize("name", ["lower", "upper", "u_min", "u_max"])
def test_bool_bounds_are_rejected(mpc3, name):
    with pytest.raises(ParameterTypeError, match=name):
        mpc3.solve_constrained(E0, **{name: True})


def test_a_backend_failing_on_an_infeasible_qp_is_recorded_as_softened():
    # e = 0, lower = 5 at every step: no input in [-0.1, 0.1] lifts the position 5 m in 0.3 s
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), 3, 2, [500, 500, 1000], 1.0)
    layout, values = mpc.bounds(lower=5.0, u_min=-0.1, u_max=0.1)
    x = np.concatenate([np.zeros(3), values])
    for name in [n for n in BACKENDS if n in available()]:
        res, outcome, _ = mpc.constrained(layout, name).policy.solve(x)
        assert outcome == "softened" and res.solver == "exact", name
        np.testing.assert_allclose(res.u, [0.1, 0.1], rtol=1e-12, err_msg=name)  # both inputs at the top


def test_rows_hold_reads_the_sign_of_b():
    data = g.qp.QPData(H=np.eye(1), f=np.zeros(1), A=np.array([[1.0]]), b=np.array([-1.0]))  # u <= -1
    kept = np.array([0])
    assert not kernels.rows_hold(data, kept, np.array([0.0]))
    assert kernels.rows_hold(data, kept, np.array([-1.0]))


def test_refine_mostly_ends_at_the_optimal_active_set():
    """The primal-dual refinement is a heuristic (the solver checks its answer and finishes a wrong one by a
    primal active set), but a good one: from random independent guesses on 300 seeded strictly convex QPs
    (2-3 inputs, 3-5 rows, feasible by construction) it ends at the enumeration's optimal set 95 % of the
    time. Dropping the most positive multiplier instead of the most negative gives 87 %."""
    hits = 0
    for seed in range(300):
        rng = np.random.default_rng(seed)
        n, m = int(rng.integers(2, 4)), int(rng.integers(3, 6))
        L = rng.normal(size=(n, n))
        H = L @ L.T + n * np.eye(n)
        A = rng.normal(size=(m, n))
        b = A @ rng.normal(size=n) + rng.uniform(0.0, 1.0, m)
        f = rng.normal(size=n) * 5
        qp = g.qp.ParametricQP(H=H, A=A, F_q=f[:, None], B_q=b[:, None])
        solver = ExactSolver(qp)
        guess = solver._independent(tuple(int(i) for i in rng.permutation(m)[: int(rng.integers(0, n + 1))]))
        rows = solver._refine(guess, qp.instance(np.ones(1)))
        hits += sorted(rows) == brute_force_active_set(H, f, A, b)
    assert hits / 300 >= 0.93


def brute_force_active_set(H: np.ndarray, f: np.ndarray, A: np.ndarray, b: np.ndarray) -> list[int]:
    """The optimal active set of a small feasible strictly convex QP, by trying every independent subset:
    the one whose KKT point has multipliers >= 0 and meets every other row (unique for such a QP)."""
    n, m = H.shape[0], A.shape[0]
    for size in range(min(n, m) + 1):
        for s in itertools.combinations(range(m), size):
            a_s = A[list(s)]
            if size and np.linalg.matrix_rank(a_s) < size:
                continue
            kkt = np.block([[H, a_s.T], [a_s, np.zeros((size, size))]])
            sol = np.linalg.solve(kkt, np.r_[-f, b[list(s)]])
            u, lam = sol[:n], sol[n:]
            if np.all(lam >= -1e-9) and np.all(A @ u - b <= 1e-9 * (1 + np.abs(b))):
                return list(s)
    raise AssertionError("no KKT point: the QP is infeasible")


def test_needs_qp_on_the_bound_itself():
    """A row is met only when the closed form is strictly inside it (§4.2: e(k+1|k) + epsilon > 0)."""
    mpc = g.LinearMPC(g.ErrorModel(0.25, "exact"), 3, 2, [1, 1, 0.1], 1.0)
    assert mpc.needs_qp(np.zeros(3), 0.0)  # the closed form of e = 0 is E = 0: every position exactly 0
    assert not mpc.needs_qp(np.zeros(3), -1e-12)
