"""sim-loop's survivors, round ten, part E: the compiled engine's QP (``sim.compiled._enumeration``) on the
edges the exact solver defines (a row with no input in it that holds with equality; a hard input bound of a
one-move horizon), and the uniform target-acceleration estimate error (``sim.exogenous.generate``)."""

from __future__ import annotations

import numpy as np
import pytest

from gmt_mpc import config
from gmt_mpc.build import translational_mpc
from gmt_mpc.sim.compiled import _enumeration
from gmt_mpc.sim.exogenous import generate
from gmt_mpc.sim.vehicle import VehicleGuidance


@pytest.fixture(scope="module")
def literal_z():
    """paper-literal's altitude loop: N = 2 < P, so its first predicted output row has no input in it."""
    sc = config.load("paper-literal", [])
    loop = VehicleGuidance(sc, True, translational_mpc(sc)).loop("z")
    assert loop.exact.dropped.size == 1
    return loop, _enumeration(loop)


@pytest.mark.parametrize("x", [[-1.5, 0.0, 0.0, -1.5, -5.0, 5.0], [-1.5, 0.0, 0.3, -1.5, -5.0, 5.0],
                               [-1.5, 0.0, -0.3, -1.5, -2.0, 3.0]])
def test_a_row_with_no_input_that_holds_with_equality_is_settled_in_the_graph(literal_z, x):
    """``e = lower``, ``de = 0``: the first prediction ``e + Ts de`` sits on the lower bound exactly (a row
    with no input: its violation ``lower - e - Ts de`` is 0, not > 0). Eq. (50)'s ``>=`` holds, the exact
    solver answers "optimal" with its own ``u``; the graph must settle the QP too (ok = 1) with that move,
    not send it to Python."""
    loop, graph = literal_z
    x = np.array(x)
    assert x[3] - x[0] - 0.1 * x[1] == 0.0  # Ts = 0.1 s: the row with no input holds with equality
    online = loop.exact.solve(x)
    assert online.status == "optimal" and online.slack == 0.0
    e_a, ok = (float(v) for v in graph(x))
    assert ok == 1.0
    assert e_a == pytest.approx(online.u[0], rel=1e-12, abs=1e-12)


def test_a_row_with_no_input_broken_by_a_hair_goes_to_python(literal_z):
    """The same state 1e-12 m below the bound at the first prediction: no input can help, the solver softens
    the QP (slack 1e-12), the graph does not settle it."""
    loop, graph = literal_z
    x = np.array([-1.5 - 1e-12, 0.0, 0.0, -1.5, -5.0, 5.0])
    online = loop.exact.solve(x)
    assert online.status == "softened" and online.slack > 0.0
    assert float(graph(x)[1]) == 0.0


def test_uniform_acceleration_estimate_errors_are_drawn_within_their_bounds():
    """sensors.accel_error_mode = "uniform" (schema.Sensors): each guidance step draws each axis uniformly in
    ``+-|accel_error_mps2|``, from the run's seeded generator. 2000 steps: every draw inside its bound, the
    sample mean within 5 standard errors of 0 and the standard deviation within 10% of ``|d| / sqrt(3)``
    (a uniform law's), the steps not all equal; the same seed gives the same draws, another seed others."""
    over = ["duration_s=200", "sensors.accel_error_mode='uniform'", "sensors.accel_error_mps2=[-0.5, 0.4, 0.1]"]
    exo = generate(config.load("paper-nominal", [*over, "seed=3"]))
    d = np.array([0.5, 0.4, 0.1])
    a = exo.accel_error
    assert a.shape == (2000, 3)
    assert np.all(np.abs(a) <= d)
    sd = d / np.sqrt(3.0)
    assert np.all(np.abs(a.mean(axis=0)) <= 5.0 * sd / np.sqrt(a.shape[0]))
    np.testing.assert_allclose(a.std(axis=0), sd, rtol=0.1)
    assert np.unique(a[:, 0]).size == a.shape[0]
    assert np.array_equal(generate(config.load("paper-nominal", [*over, "seed=3"])).accel_error, a)
    assert not np.array_equal(generate(config.load("paper-nominal", [*over, "seed=4"])).accel_error, a)


@pytest.fixture(scope="module")
def one_move_z():
    """paper-nominal's altitude loop with a one-move horizon (translational.N = 1): a single input, bounded."""
    sc = config.load("paper-nominal", ["translational.N=1"])
    loop = VehicleGuidance(sc, True, translational_mpc(sc)).loop("z")
    return loop, _enumeration(loop)


@pytest.mark.parametrize("state", [(0.13, -0.13, 0.19, 0.14), (0.43, 0.70, -0.36, 0.48)])
def test_at_the_edge_of_the_input_bound_the_graph_meets_the_bound_exactly_as_the_solver(one_move_z, state):
    """``[e, de, int e, lower]`` below its bound, ``u_min = -10``, and ``u_max`` bisected down to the smallest
    value the exact solver still calls "optimal": there the move the output bound needs lies on or just
    past ``u_max`` (inside the tolerance), and the solver clips it into the hard bound. The graph settles the
    QP with the solver's move, never above ``u_max`` (a hard bound holds exactly)."""
    loop, graph = one_move_z

    def x_at(u_max: float) -> np.ndarray:
        return np.array([*state, -10.0, u_max])

    lo, hi = -9.99, 10.0  # softened at lo, optimal at hi
    assert loop.exact.solve(x_at(lo)).status == "softened" and loop.exact.solve(x_at(hi)).status == "optimal"
    while hi - lo > 1e-15 * abs(hi):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if loop.exact.solve(x_at(mid)).status == "optimal" else (mid, hi)
    for u_max in (hi, hi + 1e-12 * abs(hi), hi + 1e-10 * abs(hi)):
        online = loop.exact.solve(x_at(u_max))
        assert online.status == "optimal" and online.u[0] <= u_max
        e_a, ok = (float(v) for v in graph(x_at(u_max)))
        assert ok == 1.0
        assert e_a <= u_max
        assert e_a == pytest.approx(online.u[0], rel=1e-12, abs=0.0)
