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


@pytest.mark.parametrize(("P", "N", "seed"), [(3, 2, 5), (10, 3, 2)])
def test_at_the_edge_of_feasibility_the_graph_and_the_solver_agree(P, N, seed):
    """Between a feasible and an infeasible state of the closed loop: the solver's edge ``t1`` (bisected to
    1e-15), then points 1e-10 on either side of it, far above rounding and far below the tolerance (1e-9
    relative): the graph's verdict is the solver's on both sides, so its tolerance is the solver's own (ten
    times looser, or ten times tighter, moves the edge past one of the points). At unit scale: scaled down
    to 1e-6, the solver itself calls points 1e-12 past this edge "failed" (P3N2) or "optimal" (P10N3),
    its soft phase's tolerances being absolute (docs/paper-notes.md, "Range of validity")."""
    traj = trajectory(P, N, steps=120, seed=seed)
    layout, values = traj.mpc.bounds(**BOUNDS)
    loop = ConstrainedMPC(traj.mpc, layout)
    graph = _enumeration(loop)
    xs = [np.concatenate([s, values]) for s in traj.states]
    status = [loop.exact.solve(x).status for x in xs]
    edges = 0
    for k in range(len(xs) - 1):
        if {status[k], status[k + 1]} != {"optimal", "softened"}:
            continue
        a, b = (xs[k], xs[k + 1]) if status[k] == "optimal" else (xs[k + 1], xs[k])
        lo, hi = 0.0, 1.0  # x(t) = a + t (b - a): optimal at lo, softened at hi
        while hi - lo > 1e-15:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if loop.exact.solve(a + mid * (b - a)).status == "optimal" else (lo, mid)
        for t in (lo - 1e-10, hi + 1e-10):
            x = a + t * (b - a)
            online = loop.exact.solve(x)
            assert online.status == ("optimal" if t < lo else "softened")
            assert bool(float(graph(x)[1])) == (online.status == "optimal"), (k, t)
        edges += 1
    assert edges >= 1


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_parameter_that_is_not_finite_is_never_settled_in_the_graph(bad):
    traj = trajectory(3, 2, steps=5, seed=5)
    layout, values = traj.mpc.bounds(**BOUNDS)
    graph = _enumeration(ConstrainedMPC(traj.mpc, layout))
    for i in range(3 + len(values)):
        x = np.concatenate([traj.states[0], values])
        x[i] = bad
        assert float(graph(x)[1]) == 0.0, i
