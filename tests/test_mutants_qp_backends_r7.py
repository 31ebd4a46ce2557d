"""The adapters of the external QP backends, round seven: what qp-backends' full mutation run left (every open
survivor read; these tests are for the real gaps among them, each checked against a value by hand, a second
solver or the exact message)."""

import time
import warnings

import numpy as np
import pytest

import gmt_mpc as g
from gmt_mpc.qp.base import ACTIVE_TOL, ExternalBackend
from gmt_mpc.qp.problem import VALIDATION_TOL, ParametricQP, QPStatus
from gmt_mpc.qp.registry import available, known, make_backend

#: Backends of every family that go through the adapters' bound handling (one or two per family).
ADAPTERS = [n for n in ("daqp", "osqp", "qpsolvers:quadprog", "qpsolvers:clarabel", "casadi:qpoases", "casadi:daqp")
            if n in available()]
TIGHT = {"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True}


def _settings(name, **more):
    """OSQP's own tolerance (1e-3) is too loose for values by hand: the tight one for it."""
    return {**(TIGHT if name == "osqp" else {}), **more}


def _qp(A, F_q, B_q, H=None):
    A = np.asarray(A, dtype=float)
    return ParametricQP(H=np.eye(A.shape[1]) if H is None else np.asarray(H, dtype=float), A=A,
                        F_q=np.asarray(F_q, dtype=float), B_q=np.asarray(B_q, dtype=float))


def _mixed_box_qp():
    """min 1/2 |u|^2 - 5 u1 + 0.5 u2 with -3 <= u1 <= 1 and u2 <= 1 (times x): (x, -0.5 x) by hand for x > 0,
    the upper row of u1 active with multiplier 5x - x = 4x."""
    return _qp([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]], [[-5.0], [0.5]], [[1.0], [3.0], [1.0]])


class _Stub(ExternalBackend):
    """A backend whose solver answers what the test gives it (``answer(b)`` -> u, lam)."""

    name = "stub"
    answer = None

    def _solve(self, x, f, b):
        u, lam = type(self).answer(b)
        return u, lam, True, 1, "stub"


def _stub(answer, qp):
    return type("Stub", (_Stub,), {"answer": staticmethod(answer)})(qp)


# -- ExternalBackend: the record of a solve -----------------------------------------------------------------

def test_the_build_time_is_the_set_up_time_in_seconds():
    """build_s is a duration (a float, >= 0) inside the wall time of the whole construction."""
    qp = _mixed_box_qp()
    for name in ADAPTERS:
        t0 = time.perf_counter()
        backend = make_backend(name, qp)
        elapsed = time.perf_counter() - t0
        assert isinstance(backend.build_s, float) and 0.0 <= backend.build_s <= elapsed


def test_a_solve_not_attempted_is_nan_inputs_no_multipliers_and_failed():
    backend = _stub(None, _mixed_box_qp())
    u, lam, ok, iterations, message = backend.failure("why")
    assert u.dtype == np.float64 and u.shape == (2,) and np.isnan(u).all()
    assert (lam, ok, iterations, message) == (None, False, None, "why")


def test_the_answer_of_a_solver_is_a_1d_float_array_whatever_its_shape_and_type():
    """A solver that answers a column of ints (a user's backend): QPResult.u and its multipliers are 1-D float
    arrays of the same values, and solve_u gives floats too."""
    qp = _mixed_box_qp()  # at x = 1: b = (1, 3, 1)
    backend = _stub(lambda b: (np.array([[1], [0]]), np.array([[4], [0], [0]])), qp)
    res = backend.solve(np.array([1.0]))
    assert res.u.dtype == np.float64 and res.u.shape == (2,)
    np.testing.assert_array_equal(res.u, [1.0, 0.0])
    assert res.multipliers.dtype == np.float64 and res.multipliers.shape == (3,)
    np.testing.assert_array_equal(res.multipliers, [4.0, 0.0, 0.0])
    ints = _stub(lambda b: ([1, 0], None), qp)
    assert ints.solve(np.array([1.0])).u.dtype == np.float64
    u = ints.solve_u(np.array([1.0]))
    assert u.dtype == np.float64
    np.testing.assert_array_equal(u, [1.0, 0.0])


def test_solve_u_hands_the_parameter_to_the_solver():
    seen = []

    class Recording(ExternalBackend):
        def _solve(self, x, f, b):
            seen.append(x)
            return np.zeros(self._n), None, True, 0, ""

    x = np.array([0.7])
    Recording(_mixed_box_qp()).solve_u(x)
    assert seen[0] is x


@pytest.mark.parametrize("name", [n for n in ADAPTERS if n.startswith("casadi:")])
def test_casadis_solve_u_is_its_solves_input(name):
    """CasADi's solve reads the parameter itself (x enters the Function symbolically)."""
    qp = _mixed_box_qp()
    for x in (1.0, 0.5):
        u = make_backend(name, qp).solve_u(np.array([x]))
        np.testing.assert_allclose(u, [x, -0.5 * x], atol=1e-9)


@pytest.mark.parametrize("name", [n for n in ("osqp", "daqp", "casadi:qpoases", "qpsolvers:quadprog")
                                  if n in available()])
def test_a_qp_without_rows_is_optimal_with_no_active_rows(name):
    H = np.array([[2.0, 0.5], [0.5, 1.0]])
    qp = ParametricQP(H=H, A=np.zeros((0, 2)), F_q=np.array([[1.0], [-2.0]]), B_q=np.zeros((0, 1)))
    res = make_backend(name, qp, _settings(name)).solve(np.array([1.0]))
    np.testing.assert_allclose(res.u, -np.linalg.solve(H, [1.0, -2.0]), atol=1e-6)
    assert res.status == QPStatus.OPTIMAL and res.active == () and res.slack == 0.0


@pytest.mark.parametrize("name", ADAPTERS)
def test_the_active_rows_are_those_that_hold_with_equality(name):
    """The mixed-box QP at x = 1: only row 0 (u1 <= 1) is tight; at x = 0.5 still row 0 (u1 = 0.5)."""
    backend = make_backend(name, _mixed_box_qp(), _settings(name))
    for x in (1.0, 0.5):
        res = backend.solve(np.array([x]))
        assert res.active == (0,)


def _one_row(u_of_b):
    """u <= b (one row, b = x): a stub answers u_of_b(b)."""
    qp = _qp([[1.0]], [[0.0]], [[1.0]])
    return _stub(lambda b: (np.array([u_of_b(b[0])]), np.zeros(1)), qp)


def test_a_row_within_the_active_tolerance_is_active_relative_to_1_plus_b():
    """Active: |A u - b| <= ACTIVE_TOL (1 + |b|), the bound included (b = 0: exactly 1e-7 above b)."""
    assert _one_row(lambda b: b + ACTIVE_TOL).solve(np.array([0.0])).active == (0,)
    assert _one_row(lambda b: b + 1.5 * ACTIVE_TOL).solve(np.array([0.0])).active == ()
    assert _one_row(lambda b: b - 1.5 * ACTIVE_TOL).solve(np.array([0.0])).active == ()
    # at |b| = 100 the tolerance is 101 times larger
    assert _one_row(lambda b: b - 50.0 * ACTIVE_TOL).solve(np.array([100.0])).active == (0,)
    assert _one_row(lambda b: b - 200.0 * ACTIVE_TOL).solve(np.array([100.0])).active == ()


def test_a_row_broken_by_exactly_the_validation_tolerance_is_not_broken():
    """Failed only *beyond* VALIDATION_TOL (1 + |b|): at b = 0, u - b = 1e-6 exactly is optimal, 1.5e-6 is not."""
    at = _one_row(lambda b: b + VALIDATION_TOL).solve(np.array([0.0]))
    assert at.status == QPStatus.OPTIMAL and at.slack == VALIDATION_TOL
    assert _one_row(lambda b: b + 1.5 * VALIDATION_TOL).solve(np.array([0.0])).status == QPStatus.FAILED


@pytest.mark.parametrize("name", ADAPTERS)
def test_the_result_names_the_rows_left_out(name):
    """Row 1 has no input in it (0 u <= x2): left out, reported in ``dropped``, softened when x2 < 0."""
    qp = _qp([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0], [1.0, 1.0]], [[-5.0, 0.0], [0.5, 0.0]],
             [[1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [3.0, 0.0]])
    assert qp.dropped == (1,)
    backend = make_backend(name, qp, _settings(name))
    for x2, status in ((1.0, QPStatus.OPTIMAL), (-1.0, QPStatus.SOFTENED)):
        res = backend.solve(np.array([1.0, x2]))
        assert res.dropped == (1,) and res.status == status
        np.testing.assert_allclose(res.u, [1.0, -0.5], atol=1e-6)
        np.testing.assert_allclose(res.multipliers, [4.0, 0.0, 0.0, 0.0], atol=1e-6)


# -- ExternalBackend.kept_multipliers: the solver's multipliers back on the kept rows --------------------------

def _general_and_box_qp(repeated):
    """Rows 0, 1 general (u1 + u2 <= 1, u1 - u2 <= 1), then bound rows: u1 <= 1, -u2 <= 1 (u2 >= -1) and,
    when ``repeated``, a second, looser u1 <= 2 first (row 2), so that the tight u1 row is row 3."""
    if repeated:
        return _qp([[1.0, 1.0], [1.0, -1.0], [1.0, 0.0], [1.0, 0.0], [0.0, -1.0]], np.zeros((2, 1)),
                   [[1.0], [1.0], [2.0], [1.0], [1.0]])
    return _qp([[1.0, 1.0], [1.0, -1.0], [1.0, 0.0], [0.0, -1.0]], np.zeros((2, 1)), [[1.0], [1.0], [1.0], [1.0]])


@pytest.mark.parametrize("repeated", [False, True])
def test_kept_multipliers_put_the_signed_box_multipliers_on_their_rows(repeated):
    """z_box = (3, -1.5): u1's (tight) upper row gets 3, u2's lower row 1.5; the general rows their own
    (2, 0.5). Columns (a solver's (m, 1) arrays) give the same; without box multipliers (None) the bound rows
    get 0."""
    backend = ExternalBackend(_general_and_box_qp(repeated))
    assert backend._repeated is repeated
    b = backend._fbq[2:] @ np.ones(1)
    expected = [2.0, 0.5, 0.0, 3.0, 1.5] if repeated else [2.0, 0.5, 3.0, 1.5]
    for lam_general, z_box in ((np.array([2.0, 0.5]), np.array([3.0, -1.5])),
                               (np.array([[2.0], [0.5]]), np.array([[3.0], [-1.5]]))):
        lam = backend.kept_multipliers(b, lam_general, z_box)
        assert lam.shape == (len(expected),)
        np.testing.assert_array_equal(lam, expected)
    np.testing.assert_array_equal(backend.kept_multipliers(b, np.array([2.0, 0.5]), None),
                                  [2.0, 0.5] + [0.0] * (len(expected) - 2))


@pytest.mark.parametrize("name", ADAPTERS)
def test_two_equal_bound_rows_on_one_input_share_no_multiplier(name):
    """u1 <= 1 twice (rows 0 and 1, the same bound): the multiplier 4 (by hand: 5 - 1) goes to the first,
    and stationarity H u + f + A' lam = 0 holds (two rows with 4 each would count it twice)."""
    qp = _qp([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, -1.0]], [[-5.0], [0.5]], [[1.0], [1.0], [1.0], [1.0]])
    assert qp.kept == (0, 1, 2, 3)
    res = make_backend(name, qp, _settings(name)).solve(np.array([1.0]))
    np.testing.assert_allclose(res.u, [1.0, -0.5], atol=1e-6)
    np.testing.assert_allclose(res.multipliers, [4.0, 0.0, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(qp.H @ res.u + qp.F_q @ [1.0] + qp.A.T @ res.multipliers, 0.0, atol=1e-6)


@pytest.mark.parametrize("name", ADAPTERS)
def test_an_input_fixed_by_equal_lower_and_upper_bounds_is_not_crossed(name):
    """u1 <= x and -u1 <= -x (u1 = x exactly), u2 <= 1: (x, -0.5 x) by hand, optimal; the upper row takes the
    multiplier 4x (the bound rows' multipliers are the max(+-z, 0) of one signed box multiplier)."""
    qp = _qp([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]], [[-5.0], [0.5]], [[1.0], [-1.0], [1.0]])
    backend = make_backend(name, qp, _settings(name))
    for x in (1.0, 0.5):
        res = backend.solve(np.array([x]))
        assert res.status == QPStatus.OPTIMAL
        np.testing.assert_allclose(res.u, [x, -0.5 * x], atol=1e-6)
        assert res.multipliers[0] - res.multipliers[1] == pytest.approx(4.0 * x, abs=1e-6)


@pytest.mark.parametrize("name", ADAPTERS)
def test_the_last_input_s_bound_holds_without_general_rows(name):
    """Only bound rows, u1 <= 1 and u2 <= 1, min 1/2 |u|^2 - 5 (u1 + u2): (1, 1) by hand, both active."""
    qp = _qp([[1.0, 0.0], [0.0, 1.0]], [[-5.0], [-5.0]], [[1.0], [1.0]])
    res = make_backend(name, qp, _settings(name)).solve(np.array([1.0]))
    np.testing.assert_allclose(res.u, [1.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(res.multipliers, [4.0, 4.0], atol=1e-6)


@pytest.mark.parametrize("name", ADAPTERS)
def test_the_tighter_of_two_lower_bound_rows_holds(name):
    """u1 >= -1 (row 0) and u1 >= -3 (row 1, looser, after it), min 1/2 |u|^2 + 5 u1 + 0.5 u2, |u2| <= 1:
    (-1, -0.5) by hand, multiplier 4 on row 0."""
    qp = _qp([[-1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]], [[5.0], [0.5]], [[1.0], [3.0], [1.0], [1.0]])
    res = make_backend(name, qp, _settings(name)).solve(np.array([1.0]))
    np.testing.assert_allclose(res.u, [-1.0, -0.5], atol=1e-6)
    np.testing.assert_allclose(res.multipliers, [4.0, 0.0, 0.0, 0.0], atol=1e-6)


@pytest.mark.parametrize(("name", "message"), [(n, m) for n, m in (("osqp", "crossed bounds (lb > ub)"),
                                                                   ("casadi:qpoases", "crossed bounds (lbx > ubx)"))
                                               if n in available()])
def test_crossed_bounds_are_failed_with_their_message(name, message):
    """The mixed-box QP at x = -1: u1 <= -1 and u1 >= 3, no input meets them."""
    res = make_backend(name, _mixed_box_qp()).solve(np.array([-1.0]))
    assert res.status == QPStatus.FAILED and res.message == message
    assert res.multipliers is None and np.isnan(res.u).all()


# -- CasADi ---------------------------------------------------------------------------------------------------

needs_qpoases = pytest.mark.skipif("casadi:qpoases" not in available(), reason="qpOASES plugin not available")


def _infeasible_qp():
    """u1 + u2 <= -1 and u1 + u2 >= 1 (two general rows): no input meets both."""
    return _qp([[1.0, 1.0], [-1.0, -1.0]], np.zeros((2, 1)), [[-1.0], [-1.0]])


@needs_qpoases
def test_a_casadi_backend_is_named_by_its_plugin():
    backend = make_backend("casadi:qpoases", _mixed_box_qp())
    assert backend.name == "casadi:qpoases"
    assert backend.solve(np.array([1.0])).solver == "casadi:qpoases"


@needs_qpoases
def test_a_casadi_plugin_that_fails_gives_a_failed_status_not_an_error():
    """qpOASES on the infeasible QP: CasADi's conic must not raise (error_on_fail off); the plugin's own
    status is the message."""
    res = make_backend("casadi:qpoases", _infeasible_qp()).solve(np.array([1.0]))
    assert res.status == QPStatus.FAILED
    assert res.message == "Initial QP could not be solved due to infeasibility!"


class _Stats:
    """A CasADi FunctionBuffer whose plugin reports ``stats`` (a plugin's own keys), else as the real one."""

    def __init__(self, buf, **stats):
        self._buf, self._stats = buf, stats

    def ret(self):
        return self._buf.ret()

    def stats(self):
        return self._stats


@needs_qpoases
def test_casadis_ok_needs_the_plugins_success_and_without_a_status_the_message_says_which():
    """A plugin that gives no ``return_status`` (superscs, for one): the message is "success" or "failed"
    from its success flag; a plugin that reports failure fails even when its answer meets the rows."""
    backend = make_backend("casadi:qpoases", _mixed_box_qp())
    backend._buf = _Stats(backend._buf, success=True, iter_count=3)
    res = backend.solve(np.array([1.0]))
    assert (res.status, res.message, res.iterations) == (QPStatus.OPTIMAL, "success", 3)
    backend._buf = _Stats(backend._buf._buf, success=False, iter_count=3)
    res = backend.solve(np.array([1.0]))
    np.testing.assert_allclose(res.u, [1.0, -0.5], atol=1e-9)  # the answer is right and kept ...
    assert (res.status, res.message) == (QPStatus.FAILED, "failed")  # ... but the plugin said it failed


@needs_qpoases
def test_casadis_iteration_count_is_the_plugins_and_none_when_it_has_none():
    """qpOASES counts working-set changes: 0 is a count (a second solve in the first one's active set);
    a plugin without a count gives -1 (casadi:daqp), reported as None."""
    backend = make_backend("casadi:qpoases", _mixed_box_qp())
    backend.solve(np.array([1.0]))
    res = backend.solve(np.array([0.5]))
    assert backend._buf.stats()["iter_count"] == 0 and res.iterations == 0
    if "casadi:daqp" in available():
        other = make_backend("casadi:daqp", _mixed_box_qp())
        res = other.solve(np.array([1.0]))
        assert other._buf.stats()["iter_count"] == -1 and res.iterations is None


@pytest.mark.skipif("casadi:osqp" not in available(), reason="CasADi's OSQP plugin not available")
def test_casadi_settings_of_a_plugins_own_table_are_merged_with_the_quiet_ones(capfd):
    """{"osqp": {...tolerances}} for casadi:osqp: the tolerances apply (the hand values to 1e-7; OSQP's default
    1e-3 misses them) and OSQP's ``verbose: False`` from QUIET stays (later solves print nothing)."""
    backend = make_backend("casadi:osqp", _mixed_box_qp(), {"osqp": TIGHT})
    backend.solve(np.array([1.0]))
    capfd.readouterr()
    for x in (0.5, 0.2):
        res = backend.solve(np.array([x]))
        np.testing.assert_allclose(res.u, [x, -0.5 * x], atol=1e-7)
        assert res.status == QPStatus.OPTIMAL
    assert capfd.readouterr() == ("", "")


def _general_rows_qp():
    """Three inputs, two general rows (u1 + u2 <= 1, u2 + u3 <= 1) and bounds u1 <= 1, u2 >= -2, u1 >= -0.5,
    u3 <= 0.2; min 1/2 |u|^2 - (5, 4, -3) x . u."""
    return _qp([[1.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 1.0], [-1.0, 0.0, 0.0],
                [0.0, 0.0, 1.0]], [[-5.0], [-4.0], [3.0]], [[1.0], [1.0], [2.0], [1.0], [0.5], [0.2]])


@needs_qpoases
def test_casadi_warm_starts_with_more_inputs_than_general_rows():
    """n = 3 inputs, 2 general rows: the warm start's multipliers have one entry per general row; warm
    solves answer as the exact solver does."""
    qp = _general_rows_qp()
    warm, exact = make_backend("casadi:qpoases", qp, {"warm_start": True}), make_backend("exact", qp)
    for x in (1.0, 0.4, 2.0):
        res, ref = warm.solve(np.array([x])), exact.solve(np.array([x]))
        assert res.status == QPStatus.OPTIMAL
        np.testing.assert_allclose(res.u, ref.u, atol=1e-9)
        np.testing.assert_allclose(res.multipliers, ref.multipliers, atol=1e-8)


@pytest.mark.skipif("casadi:qrqp" not in available(), reason="CasADi's qrqp plugin not available")
def test_casadi_warm_starts_reach_the_plugin():
    """qrqp (CasADi's active-set solver) uses all three starts: warm from its own answer to the same QP it
    needs no step (the mixed-box QP, bounds only) and on the QP with two general rows fewer iterations than
    cold; the answers are the cold ones'."""
    for qp, x, most in ((_mixed_box_qp(), 1.0, 0), (_general_rows_qp(), 1.0, 1)):
        warm, cold = make_backend("casadi:qrqp", qp, {"warm_start": True}), make_backend("casadi:qrqp", qp)
        first, ref = warm.solve(np.array([x])), cold.solve(np.array([x]))
        again = warm.solve(np.array([x]))
        np.testing.assert_allclose(again.u, ref.u, atol=1e-9)
        np.testing.assert_allclose(first.u, ref.u, atol=1e-9)
        assert again.iterations <= most < ref.iterations
    qp = _mixed_box_qp()
    warm, exact = make_backend("casadi:qrqp", qp, {"warm_start": True}), make_backend("exact", qp)
    for x in (1.0, 0.5, 0.2, 1.0):
        res = warm.solve(np.array([x]))
        assert res.status == QPStatus.OPTIMAL
        np.testing.assert_allclose(res.u, exact.solve(np.array([x])).u, atol=1e-9)


@pytest.mark.skipif("casadi:hpipm" not in available(), reason="CasADi's hpipm plugin not available")
def test_casadi_hpipm_solves_a_qp_of_bounds_only():
    """Without general rows the adapter gives CasADi one zero row with uba = +inf: hpipm solves that, (1, 1)
    by hand for u1, u2 <= 1 and min 1/2 |u|^2 - 5 (u1 + u2)."""
    qp = _qp([[1.0, 0.0], [0.0, 1.0]], [[-5.0], [-5.0]], [[1.0], [1.0]])
    res = make_backend("casadi:hpipm", qp).solve(np.array([1.0]))
    assert res.status == QPStatus.OPTIMAL
    np.testing.assert_allclose(res.u, [1.0, 1.0], atol=1e-6)


# -- DAQP and OSQP ----------------------------------------------------------------------------------------------

needs_daqp = pytest.mark.skipif("daqp" not in available(), reason="DAQP not installed")
needs_osqp = pytest.mark.skipif("osqp" not in available(), reason="OSQP not installed")


@needs_daqp
def test_daqp_takes_the_warm_start_setting():
    assert make_backend("daqp", _mixed_box_qp(), {"warm_start": True}).warm is True
    assert make_backend("daqp", _mixed_box_qp()).warm is False


@needs_daqp
def test_daqp_cold_solves_start_from_the_empty_working_set_each_time():
    """Cold, every solve counts the iterations of the one-shot daqp.solve (which starts from nothing),
    also at a parameter solved just before (a warm workspace would need fewer)."""
    daqp = pytest.importorskip("daqp")
    for qp in (_mixed_box_qp(), _general_rows_qp()):
        backend = make_backend("daqp", qp)
        for x in (1.0, 1.0, 0.4, 0.4):
            *_, info = daqp.solve(*backend.arguments(np.array([x])))
            res = backend.solve(np.array([x]))
            assert res.iterations == info["iterations"] >= 2


@needs_osqp
def test_osqp_takes_the_packages_warm_start_name_both_ways():
    qp = _mixed_box_qp()
    assert make_backend("osqp", qp, {"warm_start": True}).warm is True
    assert make_backend("osqp", qp, {"warm_start": False}).warm is False


@needs_osqp
def test_osqps_message_is_its_status():
    res = make_backend("osqp", _mixed_box_qp(), TIGHT).solve(np.array([1.0]))
    assert res.status == QPStatus.OPTIMAL and res.message == "solved"


@needs_osqp
def test_osqps_own_call_on_crossed_bounds_does_nothing():
    """Crossed bounds: nothing for OSQP to do, the own call is a no-op (returns None, leaves OSQP alone)."""
    backend = make_backend("osqp", _mixed_box_qp())
    calls = []
    backend._solver = type("Spy", (), {"update": lambda self, **kw: calls.append(kw),
                                       "solve": lambda self, **kw: calls.append(kw)})()
    assert backend.own_call(np.array([-1.0]))() is None and calls == []


# -- qpsolvers ------------------------------------------------------------------------------------------------

def test_without_qpsolvers_the_family_offers_nothing_and_knows_its_package_list(monkeypatch):
    from gmt_mpc.qp import qpsolvers_backend

    monkeypatch.setattr(qpsolvers_backend, "qpsolvers", None)
    assert qpsolvers_backend.installed() == ()
    assert qpsolvers_backend.known() == tuple(qpsolvers_backend.PACKAGES)


def test_qpsolvers_says_how_to_install_a_missing_solver():
    from gmt_mpc.qp.qpsolvers_backend import missing

    assert missing("daqp") == "pip install 'gmt-mpc[backends]'"
    assert missing("gurobi") == "install the solver's Python package (qpsolvers backend 'gurobi')"


def _spy_solutions(monkeypatch, first):
    """qpsolvers.solve_problem answering ``first(problem)`` on its first call, itself after; the initvals."""
    import qpsolvers

    calls, solve = [], qpsolvers.solve_problem

    def spy(problem, **kw):
        calls.append(kw.get("initvals"))
        return first(problem) if len(calls) == 1 else solve(problem, **kw)

    monkeypatch.setattr(qpsolvers, "solve_problem", spy)
    return calls


@pytest.mark.parametrize("x", [np.array([1.0, -0.5]), np.array([np.nan, 0.0]), None])
def test_a_qpsolvers_warm_start_skips_an_answer_not_found_or_not_finite(monkeypatch, x):
    """After a solve whose answer was not found (with a finite x or not), or found but not finite, the next
    call starts from nothing (initvals None)."""
    import qpsolvers

    for found in (False, True):
        if found and x is not None and np.isfinite(x).all():
            continue

        def first(problem, found=found):
            sol = qpsolvers.Solution(problem)
            sol.found, sol.x = found, x
            return sol

        calls = _spy_solutions(monkeypatch, first)
        backend = make_backend("qpsolvers:quadprog", _mixed_box_qp(), {"warm_start": True})
        backend.solve(np.array([1.0]))
        res = backend.solve(np.array([0.5]))
        assert calls == [None, None]
        np.testing.assert_allclose(res.u, [0.5, -0.25], atol=1e-9)


def test_qpsolvers_gets_only_the_sides_that_have_bound_rows():
    """lb is None without lower-bound rows, ub None without upper ones (one row is enough for a side)."""
    from gmt_mpc.qp.registry import make_backend as make

    up = make("qpsolvers:quadprog", _qp([[1.0, 0.0], [1.0, 1.0]], [[-5.0], [-5.0]], [[1.0], [3.0]]))
    problem = up.problem_at(np.array([1.0]))
    assert problem.lb is None
    np.testing.assert_array_equal(problem.ub, [1.0, np.inf])
    res = up.solve(np.array([1.0]))  # u1 <= 1, u1 + u2 <= 3: (1, 2) by hand
    np.testing.assert_allclose(res.u, [1.0, 2.0], atol=1e-9)
    low = make("qpsolvers:quadprog", _qp([[-1.0, 0.0], [1.0, 1.0]], [[5.0], [-5.0]], [[1.0], [3.0]]))
    problem = low.problem_at(np.array([1.0]))
    assert problem.ub is None
    np.testing.assert_array_equal(problem.lb, [-1.0, -np.inf])


@pytest.mark.skipif("qpsolvers:clarabel" not in available(), reason="Clarabel not installed")
def test_a_sparse_solver_gets_csc_matrices_once_and_qpsolvers_converts_nothing():
    """Clarabel (sparse only): no "Converted matrix" warning from qpsolvers; u1 + u2 <= 1, u1 - u2 <= 1,
    -u1 + 2 u2 <= 1, min 1/2 |u|^2 - 5 (u1 + u2): (0.5, 0.5) by hand."""
    qp = _qp([[1.0, 1.0], [1.0, -1.0], [-1.0, 2.0]], [[-5.0], [-5.0]], [[1.0], [1.0], [1.0]])
    backend = make_backend("qpsolvers:clarabel", qp)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = backend.solve(np.array([1.0]))
    np.testing.assert_allclose(res.u, [0.5, 0.5], atol=1e-6)


def _answer(monkeypatch, backend, z, z_box):
    import qpsolvers

    x = np.array([1.0])
    sol = qpsolvers.Solution(backend.problem_at(x))
    sol.found, sol.x, sol.z, sol.z_box = True, make_backend("exact", backend.qp).solve(x).u, z, z_box
    monkeypatch.setattr(backend, "_call", lambda problem: sol)
    return backend.solve(x)


def test_qpsolvers_multipliers_need_every_part_the_qp_has(monkeypatch):
    """A solver that gives no z for a QP with general rows, or no z_box for one with bounds: no multipliers;
    a QP without bounds needs no z_box, one without general rows no z."""
    general_only = _qp([[1.0, 1.0], [1.0, -1.0]], [[-5.0], [-5.0]], [[1.0], [1.0]])  # (0.5, 0.5), z = (4.5, 0)
    backend = make_backend("qpsolvers:quadprog", general_only)
    assert _answer(monkeypatch, backend, None, None).multipliers is None
    np.testing.assert_allclose(_answer(monkeypatch, backend, np.array([4.5, 0.0]), None).multipliers, [4.5, 0.0])
    bounds_only = make_backend("qpsolvers:quadprog", _mixed_box_qp())  # (1, -0.5), z_box = (4, 0)
    assert _answer(monkeypatch, bounds_only, None, None).multipliers is None
    np.testing.assert_allclose(_answer(monkeypatch, bounds_only, None, np.array([4.0, 0.0])).multipliers,
                               [4.0, 0.0, 0.0])


def test_qpsolvers_message_says_found():
    res = make_backend("qpsolvers:quadprog", _mixed_box_qp()).solve(np.array([1.0]))
    assert res.status == QPStatus.OPTIMAL and res.message == "found"


# -- the registry ---------------------------------------------------------------------------------------------

def test_the_registry_names_a_familys_solvers_family_colon_solver():
    names = known()
    assert "qpsolvers:quadprog" in names and "casadi:qpoases" in names and "qpsolvers" not in names
    assert "qpsolvers:quadprog" in available() and "daqp" in names


def test_a_name_that_is_not_a_string_is_refused_with_the_rule():
    from gmt_mpc.qp.registry import check

    with pytest.raises(g.errors.UnknownNameError) as err:
        check(3)
    assert str(err.value) == "solver (3) must be a backend name such as 'exact' or 'qpsolvers:daqp'"


def test_an_unknown_name_far_from_every_name_gets_the_list_only():
    from gmt_mpc.qp.registry import check

    with pytest.raises(g.errors.UnknownNameError) as err:
        check("zzzzzzzzzz")
    assert str(err.value) == "solver ('zzzzzzzzzz') is unknown; available: " + ", ".join(available())


def test_a_known_solver_not_installed_says_what_to_install(monkeypatch):
    """A family without ``missing`` (DAQP's) points to the extra; qpsolvers names the missing solver."""
    from gmt_mpc.qp import daqp_backend, registry

    monkeypatch.setattr(daqp_backend, "installed", lambda: ())
    with pytest.raises(g.errors.BackendUnavailableError) as err:
        registry.check("daqp")
    assert str(err.value) == "solver 'daqp' is known but not installed: pip install 'gmt-mpc[backends]'"
    assert "qpsolvers:gurobi" in known() and "qpsolvers:gurobi" not in available()
    with pytest.raises(g.errors.BackendUnavailableError) as err:
        registry.check("qpsolvers:gurobi")
    assert str(err.value) == ("solver 'qpsolvers:gurobi' is known but not installed: install the solver's "
                              "Python package (qpsolvers backend 'gurobi')")


def test_a_custom_backend_gets_the_settings(monkeypatch):
    from gmt_mpc.qp import registry

    monkeypatch.setattr(registry, "_CUSTOM", {})
    seen = []
    registry.register("mine", lambda qp, settings: seen.append(settings) or make_backend("exact", qp))
    make_backend("mine", _mixed_box_qp(), {"k": 1})
    assert seen == [{"k": 1}]
