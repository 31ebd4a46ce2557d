"""The adapters of the external QP backends: what their mutation run (tools/mutation.py qp-backends, round
five's sample) found untested."""

import numpy as np
import pytest

import gmt_mpc as g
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
