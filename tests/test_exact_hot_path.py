"""The MPC's hot path into the exact solver (LinearMPC.solve_constrained -> ExactSolver.solve_last).

When the bounds are the last ones checked, the previous call's set is tested at the error state as given
(its bounds' values kept as an array), with no parameter formed and no argument checked. These tests hold
it to the general path: every answer is a fresh solver's answer at the same parameter, whatever the kind
of array the state is and whatever came before; what the hot path cannot answer gets the general path's
one-line error; a miss tests the previous set once.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import gmt_mpc as g
from gmt_mpc.errors import ParameterError
from gmt_mpc.qp import ExactSolver

BOUND_SETS = [dict(lower=-2.0, upper=3.0, u_min=-4.0, u_max=4.0), dict(lower=-2.0, upper=3.0, u_min=-1.0, u_max=1.0),
              dict(lower=-0.5, upper=3.0, u_min=-4.0, u_max=4.0), dict(lower=-2.0, upper=0.0, u_min=-4.0, u_max=-0.0)]


def mpc(P: int = 3, N: int = 2, model: str = "exact") -> g.LinearMPC:
    return g.LinearMPC(g.ErrorModel(0.1, model), P=P, N=N, Q=[500.0, 500.0, 1000.0], R=1.0)


def as_kind(e: np.ndarray, kind: str) -> object:
    """The state as a caller may pass it: an owned array, a read-only one, a strided view, float32, a list."""
    if kind == "read-only":
        e = e.copy()
        e.flags.writeable = False
    elif kind == "strided":
        e = np.repeat(e, 2)[::2]
    elif kind == "float32":
        return e.astype(np.float32)
    elif kind == "list":
        return e.tolist()
    return e


def reference(m: g.LinearMPC, e: object, bounds: dict[str, float]):
    """A fresh exact solver's answer at the same parameter (built by the general path's own checks)."""
    layout, values = m.bounds(**bounds)
    return ExactSolver(m.qp(layout)).solve(np.r_[np.asarray(e, dtype=float), values])


@settings(max_examples=40, deadline=None)
@given(st.sampled_from([(3, 2), (10, 3), (20, 10)]), st.sampled_from(["exact", "euler"]),
       st.lists(st.tuples(st.floats(-1.0, 1.0), st.integers(0, len(BOUND_SETS) - 1),
                          st.sampled_from(["owned", "read-only", "strided", "float32", "list"]),
                          st.booleans()), min_size=2, max_size=25))
def test_every_answer_is_a_fresh_solvers_whatever_came_before(size, model, steps):
    """A closed-loop-like sequence (small steps, sometimes a jump; the bounds mostly kept, sometimes
    changed; every kind of state array): each answer is that of a fresh solver at its own parameter. Under
    Euler the first output row has no input in it (dropped), and its violation is the record's slack."""
    m = mpc(*size, model=model)
    rng = np.random.default_rng(len(steps))
    a, b = m.model.A, m.model.B[:, 0]
    e = np.array([-1.5, -3.0, 0.0])
    for kick, which, kind, jump in steps:
        bounds = BOUND_SETS[which if jump else 0]
        state = as_kind(e, kind)
        got = m.solve_constrained(state, **bounds)
        ref = reference(m, state, bounds)
        assert (got.status, got.active, got.dropped) == (ref.status, ref.active, ref.dropped)
        assert got.slack == pytest.approx(ref.slack, rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(got.u, ref.u, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(got.multipliers, ref.multipliers, rtol=1e-9, atol=1e-9)
        e = a @ np.asarray(state, dtype=float) + b * got.u[0]
        e[1] += 3.0 * kick if jump else 0.2 * kick * rng.uniform()


def test_the_hot_path_is_taken_and_tests_the_previous_set_once_on_a_miss(monkeypatch):
    m = mpc()
    bounds = BOUND_SETS[0]
    e = np.array([-0.3, 0.1, 0.05])  # nothing binds
    m.solve_constrained(e, **bounds)  # keys the bound types, and the solver's previous set
    m.solve_constrained(e, **bounds)  # the bounds are now the last checked
    solver = m.constrained(m.bounds(**bounds)[0]).backend
    tested: list[np.ndarray] = []  # the maps of each region tested
    kernel = solver._test
    monkeypatch.setattr(solver, "_test", lambda maps, *rest: tested.append(maps) or kernel(maps, *rest))
    hits = solver.hits
    m.solve_constrained(e, **bounds)
    assert solver.hits - hits == 1 and len(tested) == 1
    previous = solver._last
    far = np.array([1.9, 2.5, 0.3])  # another active set: a miss, then the shift, the walk or the robust path
    tested.clear()
    got = m.solve_constrained(far, **bounds)
    assert solver._last is not previous and sum(maps is previous.maps for maps in tested) == 1
    np.testing.assert_allclose(got.u, reference(m, far, bounds).u, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(("bad", "match"), [
    (np.array([np.nan, 0.0, 0.0]), r"^e \(\[nan, 0\.0, 0\.0\]\) must be finite$"),
    (np.array([0.0, np.inf, 0.0]), r"^e \(\[0\.0, inf, 0\.0\]\) must be finite$"),
    (np.zeros(4), r"^e has length 4, must have length 3$"),
    (np.zeros(2), r"^e has length 2, must have length 3$"),
    (np.zeros((2, 2)), r"^e has length 4, must have length 3$"),
])
def test_after_a_hit_what_the_hot_path_cannot_answer_is_the_general_paths_error(bad, match):
    m = mpc()
    e = np.array([-0.3, 0.1, 0.05])
    for _ in range(3):
        m.solve_constrained(e, **BOUND_SETS[0])  # the previous set holds at e: a hit on the hot path
    with pytest.raises(ParameterError, match=match):
        m.solve_constrained(bad, **BOUND_SETS[0])
    np.testing.assert_allclose(m.solve_constrained(e, **BOUND_SETS[0]).u, reference(m, e, BOUND_SETS[0]).u,
                               rtol=1e-9, atol=1e-12)  # and nothing was spoiled
    column = m.solve_constrained(e[:, None], **BOUND_SETS[0])  # a column: the general path flattens it
    np.testing.assert_array_equal(column.u, m.solve_constrained(e, **BOUND_SETS[0]).u)


def test_a_changed_bound_of_the_same_type_is_never_answered_with_the_old_one():
    """Hand check: at e = 0 nothing binds with u_max = 4; with u_max = 0.01 the first input is capped."""
    m = mpc()
    e = np.array([-1.0, 0.0, 0.0])
    loose = dict(BOUND_SETS[0])
    tight = dict(loose, u_max=0.01)
    for _ in range(2):
        free = m.solve_constrained(e, **loose)
    capped = m.solve_constrained(e, **tight)
    assert free.u[0] > 0.01 and capped.u[0] == 0.01
    assert m.solve_constrained(e, **loose).u[0] == free.u[0]


def test_solve_last_answers_only_at_the_previous_set():
    m = mpc()
    layout, values = m.bounds(**BOUND_SETS[0])
    solver = ExactSolver(m.qp(layout))
    e = np.array([-1.0, -2.0, 0.0])  # both inputs at u_max
    assert solver.solve_last(e, values) is None  # its first previous set, the unconstrained one, misses here
    full = solver.solve(np.r_[e, values])
    hit = solver.solve_last(e * (1 + 1e-6), values)
    assert hit is not None and hit.active == full.active
    np.testing.assert_allclose(hit.u, ExactSolver(m.qp(layout)).solve(np.r_[e * (1 + 1e-6), values]).u,
                               rtol=1e-9, atol=1e-12)
    assert solver.solve_last(-e, values) is None  # another active set
    assert solver.solve_last(e, values[:-1]) is None  # a short tail is never read past


def test_under_euler_a_broken_dropped_row_is_softened_on_the_hot_path_too():
    """Hand values: under Euler e(k+1|k) = e + Ts de/dt has no input in it (the row is dropped). At
    e = -2.15, de/dt = 1 it is -2.05, below lower = -2 by 0.05 whatever the input, and the later steps
    rise above -2 for any input in [-4, 4] (e(k+2|k) = -1.95 + 0.01 u_0): every answer is softened with
    slack 0.05, the hot path's (the previous set holding at a nearby state) as well."""
    m = mpc(model="euler")
    bounds = dict(lower=-2.0, upper=3.0, u_min=-4.0, u_max=4.0)
    for k in range(4):
        e = np.array([-2.15, 1.0 - 1e-4 * k, 0.0])
        got = m.solve_constrained(e, **bounds)
        assert got.status == "softened" and got.dropped == (0, 3)  # the first step's lower and upper rows
        assert got.slack == pytest.approx(0.05 + 1e-5 * k, rel=1e-9)
    solver = m.constrained(m.bounds(**bounds)[0]).backend
    assert solver.hits >= 2  # the last calls were answered by the previous set


def test_numba_is_loaded_by_the_first_solve_or_by_a_loop_with_a_deadline():
    """Numba (about 100 MiB) is loaded at a solver's first test, not when it is built: a process that
    builds solvers and never solves online (the compiled engine's) does not pay for it. A loop with a
    deadline loads it when it is built, so that its first timed call does not."""
    import subprocess
    import sys

    code = ("import sys, gmt_mpc as g; "
            "m = g.LinearMPC(g.ErrorModel(0.1, 'exact'), P=3, N=2, Q=[500.0, 500.0, 1000.0], R=1.0); "
            "layout = m.bounds(lower=-2.0)[0]; m.constrained(layout); built = 'numba' in sys.modules; "
            "m.constrained(layout, deadline_s=0.1); timed = 'numba' in sys.modules; "
            "m2 = g.LinearMPC(g.ErrorModel(0.1, 'exact'), P=3, N=2, Q=[500.0, 500.0, 1000.0], R=1.0); "
            "print(built, timed, m2.solve_constrained([0.1, 0.0, 0.0], lower=-2.0).status)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True", "optimal"]
