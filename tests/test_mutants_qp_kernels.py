"""qp/kernels.py's behaviours that its mutation run (tools/mutation.py qp, round six) found untested: the
primal active-set method's documented rules at their tolerances (which rows start active, when a point is
stationary, which multipliers are accepted), its iteration cap, its failure on a singular system and its
guard against rows that rounding makes look blocking; the HiGHS instance's settings and the file
descriptors its first construction borrows.

Each case is small enough to follow by hand: ``H = I`` (the step from ``u`` on no working row is
``-(u + f)``), rows that are input bounds, and ``max_iter=1`` to see what one iteration decides.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

from gmt_mpc.qp import kernels
from gmt_mpc.qp.kernels import TOL, highs, least_violation, primal_active_set


def _corner(slack: tuple[float, float], b: float = 4.0) -> tuple[np.ndarray, bool]:
    """min 1/2 |u|^2 - 10 (u1 + u2)  s.t.  u1 <= b, u2 <= b, from u = (b, b) - slack, one iteration.

    The optimum is the corner (b, b), multipliers 10 - b > 0. A row met within TOL (1 + |b|) starts
    active; with both active, the first iteration finds the point stationary (n rows fix u) and accepts it.
    """
    u0 = np.array([b - slack[0], b - slack[1]])
    u, lam, ok = primal_active_set(np.eye(2), np.array([-10.0, -10.0]), np.eye(2), np.array([b, b]), u0, max_iter=1)
    if ok:
        np.testing.assert_array_equal(u, u0)  # nothing moved: the start was the answer
        np.testing.assert_allclose(lam, 10.0 - u0, rtol=1e-12)
    return u, ok


def test_rows_met_within_the_tolerance_start_active():
    """The rule "rows that u meets to within TOL (relative) start active", on both sides of TOL (1 + |b|)
    at |b| = 4 (so that a tolerance without the relative part, or with 1 - |b|, differs)."""
    edge = TOL * (1.0 + 4.0)
    assert _corner((0.0, 0.0))[1]  # exactly on both rows
    assert _corner((0.9 * edge, 0.9 * edge))[1]  # within the tolerance: both start active
    assert not _corner((0.9 * edge, 1.1 * edge))[1]  # the second row is not met: one iteration is a step
    assert not _corner((1.1 * edge, 1.1 * edge))[1]


def test_the_start_never_takes_more_rows_than_it_can_hold_independent():
    """Three rows met at the corner of a 2-input problem: the first two start active (n rows fix u, and the
    third is the second minus the first), and the corner is accepted at once with the third's multiplier 0."""
    A = np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    b = np.array([4.0, 8.0, 4.0])
    u, lam, ok = primal_active_set(np.eye(2), np.array([-10.0, -10.0]), A, b, np.array([4.0, 4.0]), max_iter=1)
    assert ok
    np.testing.assert_array_equal(u, [4.0, 4.0])
    # rows 0 and 1 start active (row 2 = row 1 - row 0 is dependent): -(u + f) = (6, 6) = A_w' lam
    np.testing.assert_allclose(lam, [0.0, 6.0, 0.0], atol=1e-12)


@pytest.mark.parametrize(("u", "factor", "stationary"), [
    (0.5, 0.9, True), (0.5, 1.1, False), (1.0, 0.9, True), (1.0, 1.1, False), (1e4, 0.9, True), (1e4, 1.1, False),
])
def test_a_step_within_the_tolerance_is_stationary(u, factor, stationary):
    """The rule "the point is stationary when the step is within TOL (1 + max|u|)", on both sides, with no
    rows: min 1/2 u^2 + f u from u, whose step is p = -(u + f). Stationary, the first iteration returns u as
    it is (converged); otherwise it takes the step and has no iteration left to see it is done."""
    p = factor * TOL * (1.0 + u)
    f = -(u + p)
    out, lam, ok = primal_active_set(np.eye(1), np.array([f]), np.zeros((0, 1)), np.zeros(0), np.array([u]), max_iter=1)
    assert ok is stationary and lam.size == 0
    assert out[0] == (u if stationary else pytest.approx(u + p, abs=1e-15 * (1.0 + u)))


def test_a_point_already_optimal_on_its_rows_is_accepted_in_one_iteration():
    """One row active at the start, and the start is the minimum on it (the step is exactly 0): accepted
    at the first iteration, not after a zero step."""
    # min 1/2 |u|^2 - 10 u1 - 2 u2  s.t.  u1 <= 4: the optimum (4, 2), multiplier 6
    u, lam, ok = primal_active_set(np.eye(2), np.array([-10.0, -2.0]), np.array([[1.0, 0.0]]), np.array([4.0]),
                                   np.array([4.0, 2.0]), max_iter=1)
    assert ok
    np.testing.assert_array_equal(u, [4.0, 2.0])
    np.testing.assert_allclose(lam, [6.0], rtol=1e-12)


@pytest.mark.parametrize(("small", "accepted"), [(-0.5, True), (-0.99, True), (-1.005, False), (-2.0, False)])
def test_a_multiplier_within_the_tolerance_is_accepted(small, accepted):
    """The rule for multipliers at a stationary point: the most negative one is dropped unless it is within
    TOL (1 + max|lambda|), on both sides, with max|lambda| = 100 (so that 1 - max or 2 + max differ: -1.005
    is below -TOL (1 + 100) and above -TOL (2 + 100)).
    Both bounds u <= 0 are met at the start; lambda = -f."""
    scale = TOL * (1.0 + 100.0)
    f = np.array([-100.0, -small * scale])
    u, lam, ok = primal_active_set(np.eye(2), f, np.eye(2), np.zeros(2), np.zeros(2), max_iter=1)
    assert ok is accepted
    np.testing.assert_array_equal(u, [0.0, 0.0])  # stationary at the start: nothing moves either way
    if accepted:
        np.testing.assert_allclose(lam, [100.0, small * scale], rtol=1e-12, atol=1e-13)
    else:  # the small one was dropped: no iteration left to take the step
        np.testing.assert_array_equal(lam, [0.0, 0.0])


def test_the_iteration_cap_is_reported_as_not_converged():
    """From the origin to the corner (4, 4) of u <= 4: two blocking steps and the final check, three
    iterations (hand count); with fewer the answer is reported not converged, with three it is the corner."""
    args = (np.eye(2), np.array([-10.0, -8.0]), np.eye(2), np.array([4.0, 4.0]), np.zeros(2))
    for cap in (1, 2):
        assert not primal_active_set(*args, max_iter=cap)[2]
    u, lam, ok = primal_active_set(*args, max_iter=3)
    assert ok
    np.testing.assert_allclose(u, [4.0, 4.0], rtol=1e-15)
    np.testing.assert_allclose(lam, [6.0, 4.0], rtol=1e-12)


def test_a_singular_system_is_reported_as_a_failure():
    """H = 0 (outside the contract, H > 0): the step's system is singular, and the method says it failed
    rather than answering."""
    u, lam, ok = primal_active_set(np.zeros((1, 1)), np.array([1.0]), np.zeros((0, 1)), np.zeros(0), np.array([2.0]))
    assert not ok and u.tolist() == [2.0] and lam.size == 0


def test_a_short_row_blocks_beside_a_long_one():
    """Rows of very different norms (1e10 u2 <= 5e10 and u1 <= 1): each row's blocking test is relative to
    its own norm, so the short row still stops the step. The optimum is (1, 5), by hand."""
    A = np.array([[0.0, 1e10], [1.0, 0.0]])
    b = np.array([5e10, 1.0])
    u, lam, ok = primal_active_set(np.eye(2), np.array([-10.0, -10.0]), A, b, np.zeros(2))
    assert ok
    np.testing.assert_allclose(u, [1.0, 5.0], rtol=1e-12)
    np.testing.assert_allclose(lam, [5.0 / 1e10, 9.0], rtol=1e-9)


def test_a_row_numerically_in_the_span_of_the_working_rows_does_not_stop_the_method():
    """Row 1 (u1 + 1e-8 u2 <= 3e-8) is, to matrix_rank's tolerance (largest singular value 1e8), in the span
    of the working row 0 (1e8 u1 <= 0), yet its product with the step along u2 passes the blocking test:
    it is set aside, not added (the system would be nearly singular), and the real blocking row 2 (u2 <= 5,
    after it in the list) stops the step. By hand: the step (0, 10) from the origin, then the corner of
    rows 0 and 2, u = (0, 5), multiplier 5 on row 2."""
    A = np.array([[1e8, 0.0], [1.0, 1e-8], [0.0, 1.0]])
    assert np.linalg.matrix_rank(A[[0, 1]]) == 1  # the premise: "dependent" to the rank test
    b = np.array([0.0, 3e-8, 5.0])
    u, lam, ok = primal_active_set(np.eye(2), np.array([0.0, -10.0]), A, b, np.zeros(2), max_iter=6)
    assert ok
    # to 1e-7: keeping row 1 gives the exact optimum (-2e-8, 5), where row 1 holds too; both are right to the
    # rank test's tolerance. Passing row 2, or stopping at the set-aside row, is not.
    np.testing.assert_allclose(u, [0.0, 5.0], atol=1e-7)
    assert u[1] <= 5.0 + 1e-12  # the real blocking row holds
    np.testing.assert_allclose(lam, [0.0, 0.0, 5.0], atol=1e-7)


def _option(solver, name: str):
    value = solver.getOptionValue(name)
    return value[1] if isinstance(value, tuple) else value  # (status, value) in some highspy versions


def test_the_lp_solver_is_configured_as_documented():
    """highs()'s documented settings: presolve off and feasibility tolerances 1e-10 (HiGHS's defaults are
    "choose" and 1e-7), read back from the instance."""
    solver = highs()
    assert _option(solver, "presolve") == "off"
    assert _option(solver, "primal_feasibility_tolerance") == 1e-10
    assert _option(solver, "dual_feasibility_tolerance") == 1e-10
    assert _option(solver, "output_flag") is False


def test_the_lp_solver_prints_nothing_while_it_solves(capfd):
    """HiGHS logs every solve to the standard output unless told not to: a run's output would fill with
    it. The least violation of u <= -1 with u >= 0 is at u = 0 (by hand), and nothing is printed."""
    solver = highs()
    capfd.readouterr()
    u = least_violation(np.array([[1.0]]), np.array([-1.0]), np.array([[-1.0]]), np.array([0.0]), 1, solver)
    out, err = capfd.readouterr()
    assert u is not None and u.tolist() == [0.0]
    assert out == "" and err == ""


def test_the_first_instance_gives_back_both_standard_streams(capfd, monkeypatch):
    """The first HiGHS instance is made with file descriptor 1 on /dev/null; afterwards fds 1 and 2 are what
    they were (each still reaches its own stream), and Python's buffered output made before is not lost."""
    import highspy

    monkeypatch.setattr(kernels, "_QUIET", [])  # as in a new process
    capfd.readouterr()
    print("buffered before", end="")
    kernels._first_highs(highspy)
    os.write(1, b" out after")
    os.write(2, b"err after")
    out, err = capfd.readouterr()
    assert out == "buffered before out after" and err == "err after"
    assert kernels._QUIET  # once per process: the next call borrows nothing
    kernels._first_highs(highspy)
    os.write(1, b"again")
    assert capfd.readouterr().out == "again"


def test_the_first_instance_without_a_python_standard_output(monkeypatch, capfd):
    """sys.stdout may be None (pythonw, a detached process): nothing to flush, and the instance is made."""
    import highspy

    monkeypatch.setattr(kernels, "_QUIET", [])
    monkeypatch.setattr(sys, "stdout", None)
    kernels._first_highs(highspy)
    os.write(1, b"fd 1 still there")
    assert capfd.readouterr().out == "fd 1 still there"


def test_after_a_full_step_the_point_is_stationary_whatever_the_rounding():
    """The rule "stationary ... after a full step (it reached the minimum on the working rows)": with no
    rows and H of condition 1e12 (a seeded rotation of diag(1, 1e-6, 1e-12)), the first iteration steps to
    H^-1 (-f) and the second accepts it, although the step recomputed there is rounding far above
    TOL (1 + max|u|) (the premise, checked): judged by the step alone, the method would creep on."""
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    H = q @ np.diag([1.0, 1e-6, 1e-12]) @ q.T
    H = (H + H.T) / 2.0
    f = rng.normal(size=3)
    u, lam, ok = primal_active_set(H, f, np.zeros((0, 3)), np.zeros(0), np.zeros(3), max_iter=2)
    assert ok and lam.size == 0
    np.testing.assert_array_equal(u, np.linalg.solve(H, -f))  # the one step, from u = 0
    again = np.linalg.solve(H, -(H @ u + f))
    assert np.max(np.abs(again)) > 100.0 * TOL * (1.0 + np.max(np.abs(u)))  # what the step test would see


def test_a_row_at_a_small_angle_to_a_short_step_blocks():
    """The blocking test is relative to |a_i| |p| (the cosine of the angle, against TOL): a short step
    p = (1e-3, 0) meets the row 1e-4 u1 + u2 <= 5e-8 at a cosine of 1e-4, which is far above TOL, so the row
    stops it; the optimum lies on the row (its multiplier, by hand, (1e-7 - 5e-8) / |a|^2), and the answer
    meets it to rounding, not only to TOL."""
    a = np.array([1e-4, 1.0])
    u, lam, ok = primal_active_set(np.eye(2), np.array([-1e-3, 0.0]), a[None, :], np.array([5e-8]), np.zeros(2))
    assert ok
    assert a @ u <= 5e-8 + 1e-20
    t = (1e-7 - 5e-8) / (a @ a)
    np.testing.assert_allclose(u, np.array([1e-3, 0.0]) - t * a, rtol=1e-9, atol=1e-20)
    np.testing.assert_allclose(lam, [t], rtol=1e-9)
