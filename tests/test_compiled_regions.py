"""The compiled engine's QP (explicit MPC over the exact solver's regions, ``sim.compiled._enumeration``)
takes a region exactly when the online exact solver would: the same relative rule at every scale of the
parameter, so the graph never answers a QP the solver softens, and its answers are the solver's."""

from __future__ import annotations

import numpy as np
import pytest

from gmt_mpc.bench.trajectories import BOUNDS, trajectory
from gmt_mpc.mpc import ConstrainedMPC
from gmt_mpc.sim.compiled import _enumeration


@pytest.mark.parametrize(("P", "N", "seed"), [(3, 2, 5), (10, 3, 2)])
def test_the_graph_settles_a_qp_exactly_when_the_solver_finds_it_feasible(P, N, seed):
    traj = trajectory(P, N, steps=120, seed=seed)
    layout, values = traj.mpc.bounds(**BOUNDS)
    loop = ConstrainedMPC(traj.mpc, layout)
    graph = _enumeration(loop)
    statuses = set()
    # the QP is homogeneous in its parameter (the bounds are in it): every scale is the same QP, and only a
    # rule relative to the size of each check's terms gives the same verdict at all of them
    for scale in (1e-15, 1e-6, 1.0, 1e6):
        for state in traj.states:
            x = scale * np.concatenate([state, values])
            online = loop.exact.solve(x)
            e_a, ok = (float(v) for v in graph(x))
            statuses.add(online.status)
            assert bool(ok) == (online.status == "optimal"), (scale, state, online.status)
            if ok:
                assert abs(e_a - online.u[0]) <= 1e-9 * scale * max(1.0, abs(online.u[0] / scale))
    assert statuses == {"optimal", "softened"}  # both kinds met at every scale
