"""The adapters of the external QP backends: what their mutation run (tools/mutation.py qp-backends, round
five's sample) found untested."""

import numpy as np
import pytest

import gmt_mpc as g
from gmt_mpc.qp.problem import QPStatus
from gmt_mpc.qp.registry import available, known, make_backend


def test_known_names_are_family_colon_solver_and_include_every_available_one():
    names = known()
    assert "exact" in names and set(available()) <= set(names)
    for name in names:
        family, _, solver = name.partition(":")
        assert family and (solver or name == family) and name.count(":") <= 1


@pytest.mark.parametrize("name", [n for n in available() if n.startswith("qpsolvers:")])
def test_a_qpsolvers_backend_is_named_by_its_solver(name):
    mpc = g.LinearMPC(g.ErrorModel(0.1), P=3, N=2, Q=[500.0, 500.0, 1000.0], R=1.0)
    backend = make_backend(name, mpc.qp(mpc.bounds(lower=-2.0)[0]))
    assert backend.name == name
    assert backend.solve(np.array([0.1, 0.0, 0.0, -2.0])).solver == name


# -- round six: what the sample's survivors showed untested -------------------------------------------------

def _repeated_bounds_qp():
    """min 1/2 |u|^2 - 5 u1 - 0.5 u2 with u1 <= 1 and u1 <= 2 (one input bounded twice on one side),
    -3 <= u1, -1 <= u2 <= 1: the optimum (1, 0.5) by hand; only the tighter upper row of u1 is active,
    multiplier 5 - 1 = 4, every other row's multiplier 0."""
    from gmt_mpc.qp.problem import ParametricQP

    A = np.array([[1.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    return ParametricQP(H=np.eye(2), A=A, F_q=np.array([[-5.0], [-0.5]]),
                        B_q=np.array([[1.0], [2.0], [3.0], [1.0], [1.0]]))


@pytest.mark.parametrize("name", [n for n in ("daqp", "osqp", "qpsolvers:quadprog", "qpsolvers:clarabel",
                                              "casadi:qpoases") if n in available()])
def test_repeated_bound_rows_get_the_multiplier_on_the_tighter_row_only(name):
    """The box multipliers of a backend mapped back to the rows when one input has two upper-bound rows:
    the hand values (and the exact solver's)."""
    qp = _repeated_bounds_qp()
    settings = {"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True} if name == "osqp" else None
    res = make_backend(name, qp, settings).solve(np.array([1.0]))
    exact = make_backend("exact", qp).solve(np.array([1.0]))
    np.testing.assert_allclose(exact.u, [1.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(exact.multipliers, [4.0, 0.0, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(res.u, [1.0, 0.5], atol=1e-6)
    np.testing.assert_allclose(res.multipliers, [4.0, 0.0, 0.0, 0.0, 0.0], atol=1e-6)


def test_a_family_of_one_solver_is_installed_only_when_its_module_imports():
    from gmt_mpc.qp.base import one_solver

    installed, known = one_solver("no_such_module_for_gmt_mpc")
    assert installed() == () and known() == ("",)
    installed, known = one_solver("numpy")
    assert installed() == ("",) and known() == ("",)


def test_osqp_warm_starts_unless_told_not_to():
    """OsqpBackend's documented default: warm-started (``warm_starting=True``); ``warm_start=False`` (the
    package's name for it) or ``warm_starting=False`` solves cold."""
    if "osqp" not in available():
        pytest.skip("OSQP not installed")
    mpc = g.LinearMPC(g.ErrorModel(0.1), P=3, N=2, Q=[500.0, 500.0, 1000.0], R=1.0)
    qp = mpc.qp(mpc.bounds(lower=-2.0)[0])
    assert make_backend("osqp", qp).warm is True
    assert make_backend("osqp", qp, {"warm_start": False}).warm is False
    assert make_backend("osqp", qp, {"warm_starting": False}).warm is False


def _own_answer(name, backend, out):
    """The input the solver's own call computed, from what each backend's own call returns."""
    if name == "daqp":
        return np.asarray(out[0])
    if name == "osqp":
        return np.asarray(out[1].x)
    if name.startswith("qpsolvers:"):
        return np.asarray(out.x)
    return backend._u.copy()  # CasADi: the Function's output buffer


@pytest.mark.parametrize("name", [n for n in ("daqp", "osqp", "qpsolvers:quadprog", "casadi:qpoases")
                                  if n in available()])
def test_the_solvers_own_call_computes_the_solves_answer(name):
    """``own_call`` (what ``bench qp`` times as the solver's own time) does the solve's work: run on a fresh
    backend, it gives the input that ``solve`` gives on another fresh one, at a point with an active
    bound."""
    mpc = g.LinearMPC(g.ErrorModel(0.1), P=3, N=2, Q=[500.0, 500.0, 1000.0], R=1.0)
    layout, values = mpc.bounds(lower=-2.0, u_min=-0.1, u_max=0.1)
    qp = mpc.qp(layout)
    x = np.r_[[0.3, -1.0, 0.0], values]
    own = make_backend(name, qp)
    answer = _own_answer(name, own, own.own_call(x)())
    res = make_backend(name, qp).solve(x)
    np.testing.assert_allclose(answer, res.u, rtol=0.0, atol=1e-12)
    assert np.max(np.abs(res.u)) == pytest.approx(0.1, abs=1e-3)  # a bound is active (OSQP: to its 1e-3)


def test_casadi_warm_starts_answer_as_cold_ones_and_start_from_the_last_answer():
    """CasADi with ``warm_start``: the Function takes the previous answer (u and both multipliers) as its
    start; a sequence of solves answers as a cold backend does, and the start after a solve is its answer."""
    if "casadi:qpoases" not in available():
        pytest.skip("qpOASES plugin not available")
    mpc = g.LinearMPC(g.ErrorModel(0.1), P=3, N=2, Q=[500.0, 500.0, 1000.0], R=1.0)
    layout, values = mpc.bounds(lower=-2.0, u_min=-0.1, u_max=0.1)
    qp = mpc.qp(layout)
    warm, cold = make_backend("casadi:qpoases", qp, {"warm_start": True}), make_backend("casadi:qpoases", qp)
    assert warm.warm and not cold.warm
    for e in ([0.3, -1.0, 0.0], [0.2, -0.5, 0.1], [-0.4, 0.3, 0.0]):
        x = np.r_[e, values]
        a, b = warm.solve(x), cold.solve(x)
        assert a.status == b.status == "optimal"
        np.testing.assert_allclose(a.u, b.u, atol=1e-9)
        np.testing.assert_array_equal(warm._starts[0], a.u)


def test_casadi_solves_print_nothing_and_report_the_plugins_status(capfd):
    """A CasADi backend is quiet (no timing lines on the standard output) and its message is the plugin's
    own return status (CasADi's stats), not a generic word."""
    if "casadi:qpoases" not in available():
        pytest.skip("qpOASES plugin not available")
    mpc = g.LinearMPC(g.ErrorModel(0.1), P=3, N=2, Q=[500.0, 500.0, 1000.0], R=1.0)
    layout, values = mpc.bounds(lower=-2.0)
    backend = make_backend("casadi:qpoases", mpc.qp(layout))
    capfd.readouterr()
    res = backend.solve(np.r_[[0.3, -1.0, 0.0], values])
    out, err = capfd.readouterr()
    assert (out, err) == ("", "")
    status = backend._buf.stats()["return_status"]  # the buffer CasADi evaluated
    assert res.message == str(status) and res.message not in ("success", "failed")


def test_a_backend_without_its_own_call_times_its_whole_solve():
    """ExternalBackend.own_call's default (a backend with no cheaper own call, e.g. one registered by a
    user): the returned function runs the backend's solve on the QP of x, f = F_q x and b = B_q x."""
    from gmt_mpc.qp.base import ExternalBackend

    seen = []

    class Recording(ExternalBackend):
        name = "recording"

        def _solve(self, x, f, b):
            seen.append((x, f, b))
            return np.zeros(self._n), None, True, 0, "recorded"

    mpc = g.LinearMPC(g.ErrorModel(0.1), P=3, N=2, Q=[500.0, 500.0, 1000.0], R=1.0)
    layout, values = mpc.bounds(lower=-2.0)
    qp = mpc.qp(layout)
    x = np.r_[[0.3, -1.0, 0.0], values]
    answer = Recording(qp).own_call(x)()
    assert answer[-1] == "recorded" and len(seen) == 1
    np.testing.assert_array_equal(seen[0][0], x)
    np.testing.assert_array_equal(seen[0][1], qp.F_q @ x)
    np.testing.assert_array_equal(seen[0][2], qp.B_q[list(qp.kept)] @ x)


@pytest.mark.parametrize(("factor", "status"), [(0.9, "optimal"), (1.1, "failed")])
def test_a_backends_answer_breaking_a_row_beyond_the_validation_tolerance_is_failed(factor, status):
    """ExternalBackend.solve's rule: "solved" with a kept row above VALIDATION_TOL (1 + |b|) is no solution,
    on both sides of it, at |b| = 100 (so that the relative part decides). A backend stub answers u."""
    from gmt_mpc.qp.base import ExternalBackend
    from gmt_mpc.qp.problem import VALIDATION_TOL, ParametricQP

    over = factor * VALIDATION_TOL * 101.0

    class Stub(ExternalBackend):
        def _solve(self, x, f, b):
            return np.array([b[0] + over]), np.zeros(1), True, 1, "stub"

    qp = ParametricQP(H=np.eye(1), A=np.array([[1.0]]), F_q=np.array([[-1.0]]), B_q=np.array([[1.0]]))
    res = Stub(qp).solve(np.array([100.0]))
    assert res.status == status and res.slack == pytest.approx(over, rel=1e-9)


def test_solve_u_is_the_solves_input():
    mpc = g.LinearMPC(g.ErrorModel(0.1), P=3, N=2, Q=[500.0, 500.0, 1000.0], R=1.0)
    layout, values = mpc.bounds(lower=-2.0, u_min=-0.1, u_max=0.1)
    qp = mpc.qp(layout)
    x = np.r_[[0.3, -1.0, 0.0], values]
    for name in [n for n in ("daqp", "qpsolvers:quadprog") if n in available()]:
        u = make_backend(name, qp).solve_u(x)
        assert u.dtype == np.float64
        np.testing.assert_allclose(u, make_backend(name, qp).solve(x).u, rtol=0.0, atol=1e-12)


@pytest.mark.skipif("qpsolvers:osqp" not in available(), reason="OSQP through qpsolvers not installed")
def test_qpsolvers_warm_starts_keep_the_callers_settings_and_start_from_nothing_first():
    """Warm-started through qpsolvers (OSQP): the caller's tolerances still apply to every call (at 1e-10
    the answers are the exact solver's to 1e-7; OSQP's default 1e-3 misses that, the premise, checked), and
    the first call has no previous answer to start from."""
    mpc = g.LinearMPC(g.ErrorModel(0.1), P=3, N=2, Q=[500.0, 500.0, 1000.0], R=1.0)
    layout, values = mpc.bounds(lower=-2.0, u_min=-0.1, u_max=0.1)
    qp = mpc.qp(layout)
    tight = {"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True}
    warm = make_backend("qpsolvers:osqp", qp, {"warm_start": True, **tight})
    loose = make_backend("qpsolvers:osqp", qp, {"warm_start": True})
    exact = make_backend("exact", qp)
    misses = 0.0
    for e in ([0.3, -1.0, 0.0], [0.2, -0.5, 0.1], [-0.4, 0.3, 0.0], [0.05, 0.02, -0.3]):
        x = np.r_[e, values]
        ref = exact.solve(x).u
        np.testing.assert_allclose(warm.solve(x).u, ref, atol=1e-7)
        misses = max(misses, float(np.max(np.abs(loose.solve(x).u - ref))))
    assert misses > 1e-7


# -- round six, part two: the third sample's survivors ---------------------------------------------------

def _mixed_box_qp():
    """min 1/2 |u|^2 - 5 u1 + 0.5 u2 with -3 <= u1 <= 1 and u2 <= 1 (u2 has no lower bound): by hand the
    optimum is (1, -0.5), the upper row of u1 active with multiplier 5 - 1 = 4, no general rows."""
    from gmt_mpc.qp.problem import ParametricQP

    A = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])
    return ParametricQP(H=np.eye(2), A=A, F_q=np.array([[-5.0], [0.5]]), B_q=np.array([[1.0], [3.0], [1.0]]))


@pytest.mark.parametrize("name", [n for n in ("daqp", "osqp", "qpsolvers:quadprog", "qpsolvers:clarabel",
                                              "casadi:qpoases") if n in available()])
def test_an_input_without_a_lower_bound_is_unbounded_below_and_only_bounds_give_multipliers(name):
    settings = {"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True} if name == "osqp" else None
    res = make_backend(name, _mixed_box_qp(), settings).solve(np.array([1.0]))
    assert res.status == QPStatus.OPTIMAL
    np.testing.assert_allclose(res.u, [1.0, -0.5], atol=1e-6)
    np.testing.assert_allclose(res.multipliers, [4.0, 0.0, 0.0], atol=1e-6)


def test_osqp_crossed_bounds_are_a_failure_with_nan_inputs():
    """x = -1: u1 <= -1 and u1 >= 3 (rows 1, 2 of the mixed-box QP): no input meets them."""
    res = make_backend("osqp", _mixed_box_qp()).solve(np.array([-1.0]))
    assert res.status != QPStatus.OPTIMAL and "crossed bounds" in res.message
    assert res.u.dtype == float and np.isnan(res.u).all()


@pytest.mark.parametrize("name", [n for n in ("osqp", "daqp", "casadi:qpoases", "qpsolvers:quadprog")
                                  if n in available()])
def test_a_qp_without_rows_is_solved_at_minus_h_inverse_f(name):
    from gmt_mpc.qp.problem import ParametricQP

    H = np.array([[2.0, 0.5], [0.5, 1.0]])
    qp = ParametricQP(H=H, A=np.zeros((0, 2)), F_q=np.array([[1.0], [-2.0]]), B_q=np.zeros((0, 1)))
    backend = make_backend(name, qp, {"eps_abs": 1e-10, "eps_rel": 1e-10} if name == "osqp" else None)
    for x in (1.0, -3.0):
        np.testing.assert_allclose(backend.solve(np.array([x])).u, -np.linalg.solve(H, [x, -2.0 * x]),
                                   atol=1e-5)


@pytest.mark.parametrize("name", [n for n in ("osqp", "daqp", "casadi:qpoases") if n in available()])
def test_the_backends_report_their_iteration_counts(name):
    res = make_backend(name, _mixed_box_qp()).solve(np.array([1.0]))
    assert isinstance(res.iterations, int) and res.iterations >= 0


def test_osqp_solves_an_infeasible_problem_without_raising_or_warning():
    """u1 <= -1 (a general row) and u1 >= 0 (a bound row): primal infeasible, a failed answer."""
    import warnings

    from gmt_mpc.qp.problem import ParametricQP

    qp = ParametricQP(H=np.eye(2), A=np.array([[1.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]), F_q=np.zeros((2, 1)),
                      B_q=np.array([[-1.0], [0.0], [0.0]]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = make_backend("osqp", qp).solve(np.array([1.0]))
    assert res.status != QPStatus.OPTIMAL
    backend = make_backend("osqp", qp)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        backend.own_call(np.array([1.0]))()


def test_daqp_warm_solves_follow_the_bounds_of_each_parameter():
    """The mixed-box QP at x = 1 then x = 0.5 (u1 <= 0.5, u2 <= 0.5, -1.5 <= u1): (0.5, -0.25) by hand."""
    backend = make_backend("daqp", _mixed_box_qp(), {"warm_start": True})
    np.testing.assert_allclose(backend.solve(np.array([1.0])).u, [1.0, -0.5], atol=1e-9)
    np.testing.assert_allclose(backend.solve(np.array([0.5])).u, [0.5, -0.25], atol=1e-9)
    np.testing.assert_allclose(backend.solve(np.array([0.2])).u, [0.2, -0.1], atol=1e-9)


def test_daqps_one_shot_arguments_are_the_workspaces_problem():
    daqp = pytest.importorskip("daqp")
    backend = make_backend("daqp", _mixed_box_qp())
    for x in (1.0, 0.5):
        u, *_ = daqp.solve(*backend.arguments(np.array([x])))
        np.testing.assert_allclose(u, backend.solve(np.array([x])).u, atol=1e-9)


def test_a_qpsolvers_answer_not_found_is_failed_even_with_an_x(monkeypatch):
    import qpsolvers

    backend = make_backend("qpsolvers:quadprog", _mixed_box_qp())
    sol = qpsolvers.Solution(backend.problem_at(np.array([1.0])))
    sol.found, sol.x, sol.z_box = False, np.array([1.0, -0.5]), np.array([4.0, 0.0])
    sol.extras = {"iter": 7, "other": 3}
    monkeypatch.setattr(backend, "_call", lambda problem: sol)
    res = backend.solve(np.array([1.0]))
    assert res.status != QPStatus.OPTIMAL and res.message == "not found" and res.multipliers is None
    assert res.iterations == 7


def test_qpsolvers_warm_solves_start_from_the_previous_answer(monkeypatch):
    import qpsolvers

    calls = []
    solve = qpsolvers.solve_problem

    def spy(problem, **kw):
        calls.append(kw.get("initvals"))
        return solve(problem, **kw)

    monkeypatch.setattr(qpsolvers, "solve_problem", spy)
    backend = make_backend("qpsolvers:quadprog", _mixed_box_qp(), {"warm_start": True})
    first = backend.solve(np.array([1.0])).u
    backend.solve(np.array([0.5]))
    assert calls[0] is None
    np.testing.assert_allclose(calls[1], first)


# -- the registry's messages and custom backends -----------------------------------------------------------

def test_an_unknown_name_gets_the_nearest_name_and_the_list_of_available_ones():
    from gmt_mpc.qp.registry import check

    with pytest.raises(g.errors.UnknownNameError) as err:
        check("daqpp")
    message = str(err.value)
    assert "(did you mean 'daqp'?)" in message and message.endswith("available: " + ", ".join(available()))
    with pytest.raises(g.errors.UnknownNameError) as err:
        check("zzzzzzzzzz")
    assert "did you mean" not in str(err.value)


def test_a_known_solver_not_installed_says_how_to_install_it(monkeypatch):
    from gmt_mpc.qp import casadi_backend, registry

    monkeypatch.setattr(casadi_backend, "installed", lambda: ())
    with pytest.raises(g.errors.BackendUnavailableError) as err:
        registry.check("casadi:qpoases")
    assert str(err.value) == ("solver 'casadi:qpoases' is known but not installed: "
                              + casadi_backend.missing("qpoases"))
    assert str(err.value).endswith(": its CasADi plugin does not load here (it ships with CasADi's own builds; "
                                   "pip's casadi wheel may lack it)")
    monkeypatch.setattr(registry, "_module", lambda family: None)
    with pytest.raises(g.errors.BackendUnavailableError) as err:
        registry.check("osqp")
    assert str(err.value) == f"solver 'osqp' is not installed: {registry.EXTRA}"


def test_a_custom_backend_is_built_from_the_qp_and_its_errors_are_one_line(monkeypatch):
    from gmt_mpc.qp import registry

    monkeypatch.setattr(registry, "_CUSTOM", {})
    qp = _mixed_box_qp()
    seen = []

    def factory(qp_, settings):
        seen.append((qp_, settings))
        return make_backend("exact", qp_, settings)

    registry.register("mine", factory)
    assert "mine" in available()
    backend = make_backend("mine", qp)
    assert seen[0][0] is qp and backend.solve(np.array([1.0])).status == QPStatus.OPTIMAL

    def bad(message):
        def factory(qp_, settings):
            raise ValueError(message)
        return factory

    registry.register("bad", bad("first line\nsecond line"))
    with pytest.raises(g.errors.SolverError) as err:
        make_backend("bad", qp, {"a": 1})
    assert str(err.value) == "solver 'bad' could not be set up (settings {'a': 1}): ValueError: first line"
    registry.register("empty", bad(""))
    with pytest.raises(g.errors.SolverError) as err:
        make_backend("empty", qp)
    assert str(err.value) == "solver 'empty' could not be set up (settings {}): ValueError: "


def test_casadi_solves_after_the_first_print_nothing_either(capfd):
    """The first solve is silenced by the adapter; the later ones are quiet by the plugin's own options."""
    if "casadi:qpoases" not in available():
        pytest.skip("qpOASES plugin not available")
    backend = make_backend("casadi:qpoases", _mixed_box_qp(), {"warm_start": True})
    backend.solve(np.array([1.0]))
    capfd.readouterr()
    for x in (0.5, 0.2):
        backend.solve(np.array([x]))
    assert capfd.readouterr() == ("", "")
