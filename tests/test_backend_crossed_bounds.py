"""Every backend answers a QP whose simple bounds cross (no input meets them) with a failed record, never an
exception (round seven: qpsolvers' OSQP and SCS raised out of ``solve``)."""

import numpy as np
import pytest

from gmt_mpc.bench import TIGHT
from gmt_mpc.qp.problem import ParametricQP, QPStatus
from gmt_mpc.qp.registry import available, make_backend

#: u1 <= x, -u1 <= 3x, u2 <= x: at x = -1, u1 <= -1 and u1 >= 3 (crossed); at x = 1 the optimum (1, -0.5) by
#: hand (min 1/2 |u|^2 - 5 u1 + 0.5 u2: u1 = 5 clipped to 1, u2 = -0.5 inside its bound)
QP = ParametricQP(H=np.eye(2), A=np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]]), F_q=np.array([[-5.0], [0.5]]),
                  B_q=np.array([[1.0], [3.0], [1.0]]))
EXTERNAL = [n for n in available() if n != "exact" and n != "casadi:superscs"]  # superscs: 30 ms a solve


@pytest.mark.parametrize("name", EXTERNAL)
def test_crossed_bounds_give_a_failed_record(name):
    res = make_backend(name, QP).solve(np.array([-1.0]))
    assert res.status == QPStatus.FAILED
    if name.startswith(("qpsolvers:", "osqp", "casadi:")):
        assert res.message in ("crossed bounds (lb > ub)", "crossed bounds (lbx > ubx)")
        assert np.all(np.isnan(res.u))


@pytest.mark.parametrize("name", [n for n in EXTERNAL if n.startswith("qpsolvers:") and n != "qpsolvers:ecos"])
def test_the_check_leaves_bounds_that_hold_alone(name):
    res = make_backend(name, QP, TIGHT.get(name)).solve(np.array([1.0]))  # tight: OSQP, proxqp, qpalm
    assert res.status == QPStatus.OPTIMAL
    np.testing.assert_allclose(res.u, [1.0, -0.5], atol=1e-5)

