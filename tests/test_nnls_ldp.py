"""The exact solver's LDP/NNLS path (Lawson & Hanson ch. 23) on its own, against quadprog (Goldfarb-Idnani).

Its refinement and the primal active-set method can hide a wrong LDP step (they correct any guess), so
the LDP step is also checked with the refinement switched off: on well-scaled QPs it alone must find the
optimal active set.
"""

import numpy as np
import pytest
import quadprog
from hypothesis import given
from hypothesis import strategies as st

from gmt_mpc.qp import ExactSolver, ParametricQP


@st.composite
def qps(draw):
    """A strictly convex QP in n inputs with m rows around the unconstrained optimum (several active)."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n, m = draw(st.integers(1, 5)), draw(st.integers(1, 10))
    L = rng.normal(size=(n, n))
    H = L @ L.T + n * np.eye(n)
    A = rng.normal(size=(m, n))
    f = rng.normal(size=n) * 3
    b = rng.uniform(-1.0, 1.0, size=m)
    return ParametricQP(H=H, A=A, F_q=f[:, None], B_q=b[:, None])


def quadprog_answer(qp):
    d = qp.instance(np.ones(1))
    try:
        u, _, _, _, lam, _ = quadprog.solve_qp(d.H, -d.f, -d.A.T, -d.b, 0)
    except ValueError:  # "constraints are inconsistent"
        return None
    return u, lam


@given(qps())
def test_nnls_path_against_quadprog(qp):
    ref = quadprog_answer(qp)
    r = ExactSolver(qp, method="nnls").solve(np.ones(1))
    if ref is None:
        assert r.status == "softened"
        return
    u, lam = ref
    assert r.status == "optimal"
    scale = 1 + np.abs(u).max()
    np.testing.assert_allclose(r.u, u, rtol=1e-8, atol=1e-8 * scale)
    np.testing.assert_allclose(r.multipliers, lam, rtol=1e-6, atol=1e-7 * (1 + np.abs(lam).max()))


@given(qps())
def test_ldp_alone_finds_the_optimal_active_set(qp):
    ref = quadprog_answer(qp)
    solver = ExactSolver(qp, method="nnls")
    d = qp.instance(np.ones(1))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(solver, "_refine", lambda active, data: active)
        found = solver._active_set_nnls(d)
    if ref is None:
        # LDP proves infeasibility when the residual vanishes; a nearly inconsistent set may slip through
        # (then the answer's check catches it: tests/test_constraints.py)
        return
    u, lam = ref
    strongly_active = {i for i in range(lam.size) if lam[i] > 1e-6 * (1 + np.abs(lam).max())}
    slack = d.b - d.A @ u
    clearly_inactive = {i for i in range(slack.size) if slack[i] > 1e-6 * (1 + abs(d.b[i]))}
    assert found is not None
    assert strongly_active <= set(found) and not (set(found) & clearly_inactive)


def test_ldp_reports_inconsistent_rows():
    """u <= -1 and -u <= 0 (u >= 0): the LDP residual vanishes; None."""
    qp = ParametricQP(H=np.eye(1), A=np.array([[1.0], [-1.0]]), F_q=np.zeros((1, 1)), B_q=np.array([[-1.0], [0.0]]))
    assert ExactSolver(qp, method="nnls")._active_set_nnls(qp.instance(np.ones(1))) is None
