"""The compiled engine's QP (``sim.compiled._enumeration``) inside the solver's tolerance band, with a check
whose terms are all zero (sim-loop's survivors, round ten, part B).

With the input pinned (``u_min = u_max = 0``) the only feasible moves are 0. The region that takes (P3N2: the
two moves' upper bounds active, u = u_max = 0) has the lower bounds' slacks ``u_max - u_min`` as checks: 0,
with terms of size 0 (every coefficient meets a zero of the parameter), and the output's lower-bound slacks
a hair negative (well inside TOL). The online rule (:func:`gmt_mpc.qp._regions.evaluate`) holds a check
``c p >= -TOL sum_j |c_j p_j|``, so the zero checks hold (0 >= 0) and the solver answers "optimal", u = 0.
The graph must say the same (a strict ``>`` refuses the region and sends the QP to Python).
"""

from __future__ import annotations

import numpy as np
import pytest

from gmt_mpc.bench.trajectories import trajectory
from gmt_mpc.mpc import ConstrainedMPC
from gmt_mpc.qp.kernels import TOL
from gmt_mpc.sim.compiled import _enumeration

LOWER, UPPER = -2.0, 3.0


@pytest.fixture(scope="module")
def pinned():
    traj = trajectory(3, 2, steps=2, seed=5)
    layout, _ = traj.mpc.bounds(lower=LOWER, upper=UPPER, u_min=-4.0, u_max=4.0)
    loop = ConstrainedMPC(traj.mpc, layout)
    return loop, _enumeration(loop)


@pytest.mark.parametrize("past", [0.0, 1e-12, 1e-10, 5e-10])
def test_a_state_inside_the_tolerance_past_a_bound_with_the_input_pinned_is_settled_in_the_graph(pinned, past):
    """e = LOWER (1 + past), de = int e = 0, input pinned at 0: past <= TOL / 2, the solver accepts u = 0."""
    assert past <= TOL / 2
    loop, graph = pinned
    x = np.array([LOWER * (1.0 + past), 0.0, 0.0, LOWER, UPPER, 0.0, 0.0])  # [e, de, int e, bounds]
    online = loop.exact.solve(x)
    assert online.status == "optimal" and online.u[0] == 0.0  # the pinned input: the only feasible move
    e_a, ok = (float(v) for v in graph(x))
    assert ok == 1.0
    assert e_a == 0.0


def test_a_state_beyond_the_tolerance_past_a_bound_with_the_input_pinned_goes_to_python(pinned):
    """The same state 1e-8 past the bound (ten times TOL): the solver softens it, the graph does not settle it."""
    loop, graph = pinned
    x = np.array([LOWER * (1.0 + 10 * TOL), 0.0, 0.0, LOWER, UPPER, 0.0, 0.0])
    assert loop.exact.solve(x).status == "softened"
    assert float(graph(x)[1]) == 0.0
