"""qp/exact.py's behaviours that its mutation run (tools/mutation.py qp, round six) found untested: the soft
phase and the clip into the hard bounds when only some inputs have bounds (a partial box)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gmt_mpc.errors import ParameterError
from gmt_mpc.qp import ExactSolver
from gmt_mpc.qp.problem import ParametricQP


def test_the_soft_phase_with_a_bound_on_one_input_only():
    """Hard u1 <= 1 (the only bound), soft u1 + u2 >= 5 and u2 <= 2: no input meets all three. By hand, the
    least total violation is 2, reached only at u1 = 1 with 2 <= u2 <= 4; the least-norm such input is
    (1, 2), whose largest violation is 2 (the row u1 + u2 >= 5). Both methods, the bound met exactly."""
    qp = ParametricQP(H=np.eye(2), A=np.array([[1.0, 0.0], [-1.0, -1.0], [0.0, 1.0]]), F_q=np.zeros((2, 1)),
                      B_q=np.array([[1.0], [-5.0], [2.0]]), hard=(0,))
    for method in ("regions", "nnls"):
        r = ExactSolver(qp, method).solve(np.array([1.0]))
        assert r.status == "softened"
        np.testing.assert_allclose(r.u, [1.0, 2.0], atol=1e-9)
        assert r.u[0] <= 1.0 and abs(r.slack - 2.0) <= 1e-9
        # the hard row's multiplier from the last cutting-plane QP, the soft rows' 0 (documented)
        assert np.all(np.isfinite(r.multipliers)) and r.multipliers[0] >= 0.0 and r.multipliers[1:].tolist() == [0, 0]


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_answers_meet_a_partial_box_exactly(seed):
    """Hard bounds on some inputs only (u1 <= ub, u3 >= lb; u2 free) and a general soft row: every optimal
    answer is inside the bounds exactly (not to rounding), and is the nnls method's (a second method, its
    own active set) to 1e-9."""
    rng = np.random.default_rng(seed)
    m = rng.normal(size=(3, 3))
    H = m @ m.T + 0.5 * np.eye(3)
    A = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], rng.normal(size=3)])
    qp = ParametricQP(H=H, A=A, F_q=rng.normal(size=(3, 2)) * 5.0, B_q=np.array([[0.3, 0.0], [0.2, 0.0],
                                                                                [1.0, 0.5]]), hard=(0, 1))
    regions, nnls = ExactSolver(qp, "regions"), ExactSolver(qp, "nnls")
    for x in rng.normal(size=(10, 2)):
        a, b = regions.solve(x), nnls.solve(x)
        if a.status != "optimal":
            continue
        ub, lb = 0.3 * x[0], -0.2 * x[0]
        assert a.u[0] <= ub and a.u[2] >= lb  # exactly
        np.testing.assert_allclose(a.u, b.u, atol=1e-9 * (1.0 + np.abs(b.u).max()))


def test_an_unknown_method_is_named_in_the_error():
    qp = ParametricQP(H=np.eye(1), A=np.array([[1.0]]), F_q=np.array([[1.0]]), B_q=np.array([[1.0]]))
    with pytest.raises(ParameterError, match=r"^method \('simplex'\) must be 'regions' or 'nnls'$"):
        ExactSolver(qp, "simplex")


@pytest.mark.parametrize(("H", "ok"), [
    # ExactSolver's own check (a ParametricQP takes any H): H = H' to 1e-12 relative and 1e-12 max(1, max|H|)
    ([[2.0, 1.0 + 1e-13], [1.0, 2.0]], True), ([[2.0, 1.0 + 1e-8], [1.0, 2.0]], False),
    ([[0.5, 0.9e-12], [0.0, 0.5]], True), ([[0.5, 1.7e-12], [0.0, 0.5]], False),
    ([[1e6, 0.5e-6], [0.0, 1e6]], True), ([[1e6, 1e-5], [0.0, 1e6]], False),
])
def test_the_solvers_symmetry_check_at_its_tolerances(H, ok):
    """|H - H'| <= 1e-12 max(1, max|H|) + 1e-12 |H'| entry by entry (numpy's allclose), on both sides: at
    max|H| = 0.5 the absolute part is 1e-12 (not 2e-12), at 1e6 it is 1e-6; the relative part 1e-12."""
    qp = ParametricQP(H=np.array(H), A=np.array([[1.0, 0.0]]), F_q=np.array([[1.0], [0.0]]), B_q=np.array([[1.0]]))
    if ok:
        assert ExactSolver(qp).solve(np.array([1.0])).status == "optimal"
    else:
        with pytest.raises(ParameterError, match=r"^H must be symmetric \(eq\. 49's Hessian G'QG \+ R\)$"):
            ExactSolver(qp)


@pytest.mark.parametrize("method", ["regions", "nnls"])
def test_the_record_names_the_dropped_rows_and_scales_its_slack_with_the_parameter(method):
    """A row with no input (0 u <= x) is dropped and named in every record. The QP is linear in its
    parameter, so at x = 1e-3 (scaled inside the robust path) every figure is 1e-3 times that at x = 1:
    min 1/2 u^2 - 2 x u s.t. u <= x gives u = x (multiplier x); at x < 0 the dropped row breaks by -x
    (softened, slack -x) and u = 2 x. The hand soft QP at x = 1e-12, 1e-3 and 1e3 likewise (u = (x, 2x), slack 2x)."""
    qp = ParametricQP(H=np.eye(1), A=np.array([[1.0], [0.0]]), F_q=np.array([[-2.0]]), B_q=np.array([[1.0], [1.0]]))
    for x in (1.0, 1e-3):
        ok, broken = ExactSolver(qp, method).solve(np.array([x])), ExactSolver(qp, method).solve(np.array([-x]))
        assert ok.dropped == broken.dropped == (1,)
        assert ok.status == "optimal" and ok.slack == 0.0
        np.testing.assert_allclose([ok.u[0], ok.multipliers[0]], [x, x], rtol=1e-12)
        assert broken.status == "softened"
        np.testing.assert_allclose([broken.u[0], broken.slack], [-2.0 * x, x], rtol=1e-12)
    soft = ParametricQP(H=np.eye(2), A=np.array([[1.0, 0.0], [-1.0, -1.0], [0.0, 1.0]]), F_q=np.zeros((2, 1)),
                        B_q=np.array([[1.0], [-5.0], [2.0]]), hard=(0,))
    for x in (1e-12, 1e-3, 1e3):  # at 1e-12 every row is far below TOL: unscaled, all would seem to hold
        r = ExactSolver(soft, method).solve(np.array([x]))
        assert r.status == "softened" and r.dropped == ()
        np.testing.assert_allclose(r.u, [x, 2.0 * x], rtol=1e-9)
        assert abs(r.slack - 2.0 * x) <= 1e-9 * x


def test_the_counters_over_a_hand_sequence():
    """min 1/2 u^2 - x1 u s.t. -1 <= u <= x2 (x2 = 1): three regions (free, upper, lower), no shift map.
    The first call finds the free region (the solver starts from the empty set), then the previous set
    answers again (a hit) or a walk to a neighbour does; lower -> upper is one walk of two steps. By hand:
    hits 1, 2, 2, 3, 3, 3, 3 and walks 0, 0, 1, 1, 2, 3, 4, never the robust path."""
    qp = ParametricQP(H=np.eye(1), A=np.array([[1.0], [-1.0]]), F_q=np.array([[-1.0, 0.0]]),
                      B_q=np.array([[0.0, 1.0], [0.0, 1.0]]))
    solver = ExactSolver(qp)
    seen = []
    for x1, u in ((0.5, 0.5), (0.6, 0.6), (2.0, 1.0), (3.0, 1.0), (0.2, 0.2), (-2.0, -1.0), (2.0, 1.0)):
        r = solver.solve(np.array([x1, 1.0]))
        assert r.status == "optimal" and r.u[0] == pytest.approx(u, abs=1e-15)
        seen.append((solver.hits, solver.walks))
    assert seen == [(1, 0), (2, 0), (2, 1), (3, 1), (3, 2), (3, 3), (3, 4)]
    assert (solver.shifts, solver.recalls, solver.robust) == (0, 0, 0)


def test_the_region_cache_is_emptied_past_its_limit(monkeypatch):
    """The cache of built regions holds at most CACHE_BYTES of maps (then it starts again): with the limit
    set to three regions' bytes, walking through a QP's many regions never keeps more than four, and the
    answers stay the nnls method's."""
    from gmt_mpc.qp import exact

    rng = np.random.default_rng(5)
    A = np.vstack([np.eye(2), -np.eye(2), rng.normal(size=(4, 2))])
    qp = ParametricQP(H=np.array([[2.0, 0.5], [0.5, 1.0]]), A=A, F_q=rng.normal(size=(2, 2)),
                      B_q=np.c_[np.zeros(8), np.ones(8)])
    solver, nnls = ExactSolver(qp), ExactSolver(qp, "nnls")
    one = solver._region(()).maps.nbytes
    monkeypatch.setattr(exact, "CACHE_BYTES", 3 * one)
    sizes = []
    for x1 in rng.normal(scale=3.0, size=60):
        x = np.array([x1, 1.0])
        np.testing.assert_allclose(solver.solve(x).u, nnls.solve(x).u, atol=1e-9)
        sizes.append(len(solver._regions))
    assert max(sizes) <= 4 and len(set(sizes)) > 1


# -- ParametricQP's checks (qp/problem.py): each error exactly, each tolerance on both sides ------------------

def _qp(**kw):
    args = {"H": np.eye(2), "A": np.array([[1.0, 0.0], [0.0, 1.0]]), "F_q": np.ones((2, 1)), "B_q": np.ones((2, 1))}
    return ParametricQP(**{**args, **kw})


@pytest.mark.parametrize(("kw", "message"), [
    ({"H": [["a", "b"], ["c", "d"]]}, r"^H must be an array of real numbers$"),
    ({"H": np.ones(2)}, r"^H must be a matrix \(its ndim is 1; a parameter of one entry"),
    ({"A": np.ones(2)}, r"^A must be a matrix \(its ndim is 1; "),
    ({"B_q": np.ones((2, 1, 1))}, r"^B_q must be a matrix \(its ndim is 3; "),
    ({"H": np.ones((2, 3)), "A": np.ones((2, 3))},
     r"^H has shape \(2, 3\), must be \(2, 2\) for H \(2, 3\), A \(2, 3\), F_q \(2, 1\)$"),
    ({"F_q": np.ones(2)}, r"^F_q must be a matrix \(its ndim is 1; a parameter of one entry is a matrix of "
                          r"one column\)$"),  # round six's message said "must be (2, -1)"
    ({"hard": (2,)}, r"^hard \(\(2,\)\) must hold row indices in 0\.\.1$"),
    ({"shift": (0,)}, r"^shift must give one row in -1\.\.1 for each of the 2 rows$"),
])
def test_bad_qp_data_are_each_named_exactly(kw, message):
    with pytest.raises(ParameterError, match=message):
        _qp(**kw)


def test_a_qp_without_rows_is_the_unconstrained_one():
    """m = 0 (A of shape (0, n)): nothing to drop or bound; the answer is -H^-1 f by hand."""
    qp = ParametricQP(H=np.diag([2.0, 4.0]), A=np.zeros((0, 2)), F_q=np.array([[-2.0], [4.0]]), B_q=np.zeros((0, 1)))
    assert qp.dropped == () and qp.bounds == ()
    np.testing.assert_allclose(ExactSolver(qp).solve(np.array([1.0])).u, [1.0, -1.0], rtol=1e-15)


@pytest.mark.parametrize(("big", "small", "dropped"), [
    # a row is "no input" when its largest entry is <= 1e-12 max(1, max|A|), on both sides, at max|A| = 1 and 1e6
    (1.0, 0.5e-12, True), (1.0, 1.5e-12, False), (1e6, 0.5e-6, True), (1e6, 2e-6, False),
])
def test_the_zero_row_tolerance_is_relative_to_the_largest_entry(big, small, dropped):
    qp = _qp(A=np.array([[big, 0.0], [small, 0.0]]))
    assert qp.dropped == ((1,) if dropped else ())


def test_integer_data_are_float_arrays_and_answer_as_floats_everywhere():
    """Lists of ints become float64 arrays (the compiled kernels and DAQP take float64): the hand QP of
    test_mutants_qp.py, min u1^2 + u2^2 - 2 u1 - 5 u2 s.t. u1 + u2 <= 1, u = (-1/4, 5/4), by the exact
    solver and DAQP."""
    from gmt_mpc.qp.registry import available, make_backend

    qp = ParametricQP(H=[[2, 0], [0, 2]], A=[[1, 1]], F_q=[[-2], [-5]], B_q=[[1]])
    assert {qp.H.dtype, qp.A.dtype, qp.F_q.dtype, qp.B_q.dtype} == {np.dtype(float)}
    for name in ["exact", *(["daqp"] if "daqp" in available() else [])]:
        np.testing.assert_allclose(make_backend(name, qp).solve(np.array([1.0])).u, [-0.25, 1.25], rtol=1e-9)


def test_a_parameter_beyond_the_float_range_gives_the_overflow_record_without_a_warning():
    """F_q x overflows for x = 1e308 (F_q's entries are 10): the data are infinite, numpy's RuntimeWarning is not
    raised, and the exact solver answers with its overflow record (failed, NaN inputs)."""
    import warnings

    qp = _qp(F_q=np.full((2, 1), 10.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        data = qp.instance(np.array([1e308]))
        assert np.all(np.isinf(data.f)) and np.all(np.isfinite(data.b))
        res = ExactSolver(qp).solve(np.array([1e308]))
    assert res.status == "failed" and res.message == "overflow" and np.all(np.isnan(res.u))
