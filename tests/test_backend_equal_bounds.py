"""Equal simple bounds (``lb == ub``: an input fixed by two bound rows) are not crossed: every backend that
checks for crossed bounds before solving still solves the QP (a reviewer's finding, round seven: the checks'
``lb > ub`` could be ``lb >= ub`` unseen, as no test had equal bounds)."""

import numpy as np
import pytest

from gmt_mpc.bench import TIGHT
from gmt_mpc.qp.problem import ParametricQP, QPStatus
from gmt_mpc.qp.registry import available, make_backend

#: rows u1 <= x1, -u1 <= -x1 (so u1 = x1) and u2 <= x1; f = (-5 x2, 0.5 x2). At x = (1, 1), by hand:
#: u1 = 1 (fixed), u2 = argmin 1/2 u2^2 + 0.5 u2 = -0.5 (inside u2 <= 1)
QP = ParametricQP(H=np.eye(2), A=np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]]),
                  F_q=np.array([[0.0, -5.0], [0.0, 0.5]]), B_q=np.array([[1.0, 0.0], [-1.0, 0.0], [1.0, 0.0]]))
#: ECOS refuses one-sided bounds, and CasADi's interior point ipqp does not converge on a zero-width box
#: (docs/paper-notes.md); superscs takes 30 ms a solve at a loose tolerance
CHECKED = [n for n in available() if n.startswith(("qpsolvers:", "osqp", "casadi:"))
           and n not in ("qpsolvers:ecos", "casadi:ipqp", "casadi:superscs")]


def test_ipqp_is_left_out_for_its_own_reason():
    """The exclusion above stays true: if CasADi's ipqp starts solving a zero-width box, take it back in."""
    if "casadi:ipqp" not in available():
        pytest.skip("casadi:ipqp is not installed")
    res = make_backend("casadi:ipqp", QP).solve(np.array([1.0, 1.0]))
    assert res.status == QPStatus.FAILED and res.message == "Maximum number of iterations reached"


def test_the_exact_solver_agrees_with_the_hand_solution():
    res = make_backend("exact", QP).solve(np.array([1.0, 1.0]))
    assert res.status == QPStatus.OPTIMAL
    np.testing.assert_allclose(res.u, [1.0, -0.5], atol=1e-12)


@pytest.mark.parametrize("name", CHECKED)
def test_equal_bounds_are_solved_not_refused(name):
    res = make_backend(name, QP, TIGHT.get(name)).solve(np.array([1.0, 1.0]))
    assert not (res.message or "").startswith("crossed bounds"), res.message
    assert res.status == QPStatus.OPTIMAL, res.message
    np.testing.assert_allclose(res.u, [1.0, -0.5], atol=1e-5)
