"""mpc.py's behaviours that its mutation run (tools/mutation.py mpc) found untested: the state check's exact
errors, a finite state whose sum overflows, and the hot path of ``solve_constrained`` (array state, float
bounds) against the general path (list state) for the exact solver and for external backends."""

import numpy as np
import pytest

import gmt_mpc as g
from gmt_mpc.errors import ParameterError, ParameterTypeError
from gmt_mpc.qp import ExactSolver
from gmt_mpc.qp.problem import QPStatus

MPC = dict(P=10, N=3, Q=[30, 10, 30], R=1.0)


def mpc():
    return g.LinearMPC(g.ErrorModel(0.1, "exact"), **MPC)


def test_state_errors_say_which_rule_with_the_given_value():
    m = mpc()
    with pytest.raises(ParameterError, match=r"^e has length 2, must have length 3$"):
        m.solve([1.0, 2.0])
    with pytest.raises(ParameterTypeError, match=r"^e \('abc'\) must be a vector of 3 real numbers$"):
        m.solve("abc")
    # complex numbers are not real numbers (a list of them; a complex *array* is cast with numpy's warning)
    with pytest.raises(ParameterTypeError, match=r"^e \(\[1j, 0\.0, 0\.0\]\) must be a vector of 3 real"):
        m.solve([1j, 0.0, 0.0])
    with pytest.raises(ParameterTypeError, match=r"^e "):
        m.solve_constrained([1j, 0.0, 0.0], lower=-2.0)


def test_a_finite_state_whose_sum_overflows_is_accepted():
    # the hot path tests the sum first (inf - inf is nan); every entry is finite, so it is a valid state
    m = mpc()
    e = [1.5e308, 1.5e308, 0.0]
    with np.errstate(over="ignore", invalid="ignore"):
        u = m.solve(e)
    assert u.shape == (3,)
    with pytest.raises(ParameterError, match=r"^e \(\[1\.5e\+308, inf, 0\.0\]\) must be finite$"):
        m.solve([1.5e308, np.inf, 0.0])


@pytest.mark.parametrize("solver", ["exact", "daqp", "qpsolvers:quadprog"])
@pytest.mark.parametrize(("e", "bounds"), [
    ([-1.95, -2.0, 0.0], dict(lower=-2.0)),  # the lower bound binds
    ([-0.3, 0.1, 0.05], dict(lower=-2.0, u_min=-50.0, u_max=50.0)),  # nothing binds: the closed form
    ([-1.95, -2.0, 0.0], dict(lower=-2.0, upper=1.0, u_min=-0.5, u_max=0.5)),  # softened
])
def test_hot_path_answers_as_the_general_path(solver, e, bounds):
    m = mpc()
    # a list state goes the general path (validated, then the policy), which also keys these bound types for
    # the hot path: a float64 array state with Python-float bounds of types met before
    general = m.solve_constrained(list(e), **bounds, solver=solver)
    hot = m.solve_constrained(np.array(e), **bounds, solver=solver)
    assert hot is not None and general is not None
    assert (hot.solver, hot.status) == (general.solver, general.status)
    np.testing.assert_allclose(hot.u, general.u, rtol=1e-9, atol=1e-12)
    # and both are the exact QP's optimum (the external backends' answers are validated against it)
    layout, x = m.bounds(**bounds)
    exact = ExactSolver(m.qp(layout)).solve(np.r_[e, x])
    np.testing.assert_allclose(hot.u, exact.u, rtol=1e-5, atol=1e-6)
    if solver != "exact" and exact.status == QPStatus.OPTIMAL:
        assert hot.solver == solver  # a valid answer of the chosen backend is kept, on either path


BOUND_SIZES = {"lower": 10, "upper": 10, "u_min": 3, "u_max": 3}
BOUND_VALUES = {"lower": -2.0, "upper": 5.0, "u_min": -50.0, "u_max": 50.0}


@pytest.mark.parametrize("name", list(BOUND_SIZES))
def test_hot_path_takes_vector_bounds_as_the_general_path(name):
    # e a float64 array (the hot path's state) with one bound a numpy vector (not a Python float)
    m = mpc()
    e = [-1.95, -2.0, 0.0]
    bounds = dict(BOUND_VALUES, **{name: np.full(BOUND_SIZES[name], BOUND_VALUES[name])})
    m.solve_constrained(np.array(e), **bounds)
    hot = m.solve_constrained(np.array(e), **bounds)
    general = m.solve_constrained(e, **BOUND_VALUES)
    assert hot.status == general.status
    np.testing.assert_allclose(hot.u, general.u, rtol=1e-9, atol=1e-12)


def test_hot_path_rejects_what_the_general_path_rejects():
    m = mpc()
    e = np.array([-1.95, -2.0, 0.0])
    for bounds in (dict(lower=-2.0), dict(u_max=1.0), dict(u_min=-1.0, u_max=1.0), dict(upper=1.0)):
        m.solve_constrained(e, **bounds)  # these bound types are known: the next calls take the hot path
    with pytest.raises(ParameterError, match=r"^lower \(nan\) must be finite$"):
        m.solve_constrained(e, lower=float("nan"))
    with pytest.raises(ParameterError, match=r"^u_max \(inf\) must be finite$"):
        m.solve_constrained(e, u_max=float("inf"))
    with pytest.raises(ParameterError, match=r"^u_min \(\[1\.0\]\) must be <= u_max \(\[-1\.0\]\)$"):
        m.solve_constrained(e, u_min=1.0, u_max=-1.0)
    with pytest.raises(ParameterError, match=r"^e has length 2, must have length 3$"):
        m.solve_constrained(np.zeros(2), lower=-2.0)
    # a numpy scalar bound is checked by name as well
    with pytest.raises((ParameterError, ParameterTypeError), match=r"^upper \("):
        m.solve_constrained(e, upper=np.float64("nan"))


def test_a_nan_numpy_scalar_bound_is_reported_as_not_finite():
    """Found by the mutation round: _bound caught v.real's ParameterError and called NaN 'not a number'."""
    with pytest.raises(ParameterError, match=r"^upper \(nan\) must be finite$"):
        mpc().solve_constrained([0.0, 0.0, 0.0], upper=np.float64("nan"))


def test_constrained_passes_settings_deadline_and_checks_the_solver():
    m = mpc()
    assert m.backend("osqp", {"warm_starting": False}).warm is False
    assert m.backend("osqp").warm is True
    layout = m.bounds(lower=-2.0)[0]
    x = np.array([-1.95, -2.0, 0.0, -2.0])
    late = m.constrained(layout, "daqp", deadline_s=0.0)  # every answer is later than 0 s: replaced
    u, outcome, _, _ = late.first_move(x)
    assert late.needs_qp(x) and outcome == QPStatus.LATE
    assert u == ExactSolver(m.qp(layout)).solve(x).u[0]
    assert m.constrained(layout, "daqp").first_move(x)[1] == QPStatus.OPTIMAL  # no deadline: daqp's own
    with pytest.raises(ParameterTypeError, match=r"^solver \(3\) must be a backend name \(a string\)$"):
        m.constrained(layout, 3)


def test_weights_are_floats_whatever_numbers_they_are_given_as():
    m = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=3, N=2, Q=[30, 10, 30], R=2)  # Python ints
    assert m.Q.dtype == np.float64 and m.R.dtype == np.float64
    assert repr(m).endswith("P=3, N=2, Q=[30.0, 10.0, 30.0], R=[2.0, 2.0])")


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"Q": [[1.0, "a", 0.0]] * 3}, r"^Q \(\[\[1\.0, 'a', 0\.0\]"),
    ({"Q": [[1.0, 2.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]}, r"^Q must be finite and symmetric$"),
    ({"Q": [1.0, 1.0, -1.0]}, r"^Q \(\[1\.0, 1\.0, -1\.0\]\) must be positive semidefinite \(Q >= 0, eq\. 49\)$"),
    ({"Q": [[2.0, 1.9, 0.0], [1.9, 1.0, 0.0], [0.0, 0.0, 1.0]]},  # not diagonal: the whole matrix is named
     r"^Q \(\[\[2\.0, 1\.9, 0\.0\], \[1\.9, 1\.0, 0\.0\], \[0\.0, 0\.0, 1\.0\]\]\) must be positive semidefinite"),
])
def test_weight_errors_name_the_value_and_the_rule(kwargs, message):
    with pytest.raises((ParameterError, ParameterTypeError), match=message):
        g.LinearMPC(g.ErrorModel(0.1, "exact"), P=3, N=2, **{"Q": [1.0, 1.0, 1.0], "R": 1.0, **kwargs})


@pytest.mark.parametrize(("q", "ok"), [
    # the semidefinite test allows rounding: an eigenvalue down to -1e-12 max(1, max|Q|)
    ([1.0, 1.0, -0.5e-12], True), ([1.0, 1.0, -1.5e-12], False),
    ([1e6, 1e6, -0.5e-6], True), ([1e6, 1e6, -1.5e-6], False),
])
def test_semidefinite_tolerance_is_relative_to_the_weights(q, ok):
    if ok:
        assert g.LinearMPC(g.ErrorModel(0.1, "exact"), P=3, N=2, Q=q, R=1.0).Q[2, 2] == q[2]
    else:
        with pytest.raises(ParameterError, match="positive semidefinite"):
            g.LinearMPC(g.ErrorModel(0.1, "exact"), P=3, N=2, Q=q, R=1.0)


def test_constraint_qp_shift_moves_each_row_one_step_back():
    # the exact solver's warm start: step i's row becomes step i - 1's at the next call, a first row none
    m = mpc()
    qp = m.qp(m.bounds(lower=-2.0, u_min=-1.0, u_max=1.0)[0])
    assert qp.shift == (-1, *range(9), -1, 10, 11, -1, 13, 14)
    assert qp.hard == (10, 11, 12, 13, 14, 15)


def test_constrained_loop_knows_its_mpc_and_layout_and_trusts_only_the_exact_solver():
    m = mpc()
    layout = m.bounds(lower=-2.0)[0]
    loop = m.constrained(layout)
    assert loop.mpc is m and loop.layout == layout
    assert loop.backend is loop.exact and loop.policy.trusted  # the exact solver's own answers, unvalidated
    other = m.constrained(layout, "daqp")
    assert other.backend is not other.exact and not other.policy.trusted
    x = np.array([-1.95, -2.0, 0.0, -2.0])
    # a deadline of 10 s is never missed (10 s, not 10 us: the deadline is given in seconds)
    assert m.constrained(layout, "daqp", deadline_s=10.0).first_move(x)[1] == QPStatus.OPTIMAL


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"model": "model"}, r"^model \('model'\) must be an ErrorModel$"),
    ({"P": "3x"}, r"^P \('3x'\) must be an integer number of steps or seconds like '3s'$"),
    ({"N": "2x"}, r"^N \('2x'\) must be an integer number of steps or seconds like '3s'$"),
    ({"P": "0.35s"}, r"^P \('0\.35s'\) must be a whole number of sampling periods Ts \(0\.1 s\)$"),
    ({"N": "0.15s"}, r"^N \('0\.15s'\) must be a whole number of sampling periods Ts \(0\.1 s\)$"),
])
def test_constructor_errors_name_the_argument(kwargs, message):
    args = {"model": g.ErrorModel(0.1, "exact"), "P": 3, "N": 2, "Q": [1.0, 1.0, 1.0], "R": 1.0, **kwargs}
    with pytest.raises((ParameterError, ParameterTypeError), match=message):
        g.LinearMPC(**args)


def test_integer_and_float32_states_answer_as_float64():
    m = mpc()
    ref = m.solve_constrained(np.array([-2.0, -2.0, 0.0]), lower=-2.0)
    for e in (np.array([-2, -2, 0]), np.array([-2.0, -2.0, 0.0], dtype=np.float32), [-2, -2, 0]):
        res = m.solve_constrained(e, lower=-2.0)
        assert res.status == ref.status
        np.testing.assert_array_equal(res.u, ref.u)


def test_hot_path_keeps_each_set_of_bounds_apart():
    # one MPC answering a sequence of different bound sets on the hot path: each answer is that of its own
    # bounds (a fresh MPC's general path), whatever was asked before
    m = mpc()
    sets = [dict(lower=-2.0), dict(lower=-2.0, u_min=-0.5), dict(lower=-2.0, u_max=0.5),
            dict(lower=-2.0, u_min=-0.5, u_max=0.5), dict(upper=3.0), dict(u_max=0.5), dict(u_min=-0.5, u_max=0.5),
            dict(lower=-2.0, upper=1.0)]
    for e in ([-1.95, -2.0, 0.0], [1.95, 2.0, 0.0], [-1.95, -2.0, 0.0]):  # each input bound binds for one sign
        for bounds in sets:
            got = m.solve_constrained(np.array(e), **bounds)
            ref = mpc().solve_constrained(list(e), **bounds)
            assert got.status == ref.status, bounds
            np.testing.assert_allclose(got.u, ref.u, rtol=1e-9, atol=1e-12, err_msg=str(bounds))
    # the input bounds bind (u_min for e > 0, u_max for e < 0): an answer given for the wrong set would show
    up, down = ([mpc().solve_constrained(e, **b).u for b in sets[:3]] for e in ([1.95, 2.0, 0.0], [-1.95, -2.0, 0.0]))
    assert not np.allclose(up[0], up[1]) and not np.allclose(down[0], down[2])
    assert not np.allclose(up[0], mpc().solve_constrained([1.95, 2.0, 0.0], **sets[-1]).u)  # upper = 1 binds
