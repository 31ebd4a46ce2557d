"""qp/exact.py's behaviours that its mutation run (tools/mutation.py qp, round six) found untested: the soft
phase and the clip into the hard bounds when only some inputs have bounds (a partial box)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gmt_mpc.qp import ExactSolver
from gmt_mpc.qp.problem import ParametricQP


def test_the_soft_phase_with_a_bound_on_one_input_only():
    """Hard u1 <= 1 (the only bound), soft u1 + u2 >= 5 and u2 <= 2: no input meets all three. By hand, the
    least total violation is 2, reached only at u1 = 1 with 2 <= u2 <= 4; the least-norm such input is
    (1, 2), whose largest violation is 2 (the row u1 + u2 >= 5). Both methods, the bound met exactly."""
    qp = ParametricQP(H=np.eye(2), A=np.array([[1.0, 0.0], [-1.0, -1.0], [0.0, 1.0]]), F_q=np.zeros((2, 1)),
                      B_q=np.array([[1.0], [-5.0], [2.0]]), hard=(0,))
    for method in ("regions", "nnls"):
        r = ExactSolver(qp, method).solve(np.array([1.0]))
        assert r.status == "softened"
        np.testing.assert_allclose(r.u, [1.0, 2.0], atol=1e-9)
        assert r.u[0] <= 1.0 and abs(r.slack - 2.0) <= 1e-9


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_answers_meet_a_partial_box_exactly(seed):
    """Hard bounds on some inputs only (u1 <= ub, u3 >= lb; u2 free) and a general soft row: every optimal
    answer is inside the bounds exactly (not to rounding), and is the optimum (the nnls method's, which
    clips the same way, to 1e-9; scipy-free: both are exact methods with their own active sets)."""
    rng = np.random.default_rng(seed)
    m = rng.normal(size=(3, 3))
    H = m @ m.T + 0.5 * np.eye(3)
    A = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], rng.normal(size=3)])
    qp = ParametricQP(H=H, A=A, F_q=rng.normal(size=(3, 2)) * 5.0, B_q=np.array([[0.3, 0.0], [0.2, 0.0],
                                                                                [1.0, 0.5]]), hard=(0, 1))
    regions, nnls = ExactSolver(qp, "regions"), ExactSolver(qp, "nnls")
    for x in rng.normal(size=(10, 2)):
        a, b = regions.solve(x), nnls.solve(x)
        if a.status != "optimal":
            continue
        ub, lb = 0.3 * x[0], -0.2 * x[0]
        assert a.u[0] <= ub and a.u[2] >= lb  # exactly
        np.testing.assert_allclose(a.u, b.u, atol=1e-9 * (1.0 + np.abs(b.u).max()))
