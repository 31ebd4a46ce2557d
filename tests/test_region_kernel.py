"""The compiled region test and walk step of the exact solver (gmt_mpc.qp._regions) against Python.

The reference below is written from the rule's statement (ExactSolver's docstring), with NumPy's own
product and clip: y = maps @ x; a hit when y is finite and every check is >= 0 or >= -TOL times the size
of its terms; on a hit, u is clipped into the lower then the upper bound rows. The kernel takes x in two
pieces, x = [head, tail] (the MPC's error state and its bounds): any split gives the same bits.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gmt_mpc.qp.exact import region_kernel
from gmt_mpc.qp.kernels import TOL

WHOLE = np.empty(0)


def reference(maps: np.ndarray, x: np.ndarray, meta: np.ndarray, tol: float) -> tuple[np.ndarray, bool]:
    nc, u0, u1, lo, hi = (int(v) for v in meta)
    y = maps @ x
    if not np.all(np.isfinite(y)):
        return y, False
    terms = np.abs(maps[:nc]) @ np.abs(x)
    if not np.all((y[:nc] >= 0.0) | (y[:nc] >= -tol * terms)):
        return y, False
    n = u1 - u0
    if lo >= 0:
        y[u0:u1] = np.maximum(y[u0:u1], y[lo:lo + n])
    if hi >= 0:
        y[u0:u1] = np.minimum(y[u0:u1], y[hi:hi + n])
    return y, True


@st.composite
def regions(draw):
    nc = draw(st.integers(0, 6))
    n = draw(st.integers(1, 4))
    lo, hi = draw(st.booleans()), draw(st.booleans())
    m = nc + n + n * lo + n * hi + draw(st.integers(0, 3))  # extra rows: the multipliers
    p = draw(st.integers(1, 7))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    maps = rng.normal(size=(m, p)) * 10.0 ** rng.integers(-3, 4, size=(m, 1))
    x = rng.normal(size=p) * 10.0 ** draw(st.integers(-6, 6))
    meta = np.array([nc, nc, nc + n, nc + n if lo else -1, nc + n + n * lo if hi else -1], dtype=np.int64)
    return maps, x, meta, draw(st.integers(0, p))


@settings(max_examples=300, deadline=None)
@given(regions())
def test_the_compiled_test_agrees_with_numpy(region):
    maps, x, meta, split = region
    y = np.full(maps.shape[0], 7.0)
    holds = region_kernel()[0](maps, x, WHOLE, meta, TOL, y)
    # x in two pieces (the head a strided, read-only copy, as a caller's state may be): the same bits
    head = np.repeat(x[:split], 2)[::2]
    head.flags.writeable = False
    y_split = np.full(maps.shape[0], 7.0)
    assert region_kernel()[0](maps, head, x[split:].copy(), meta, TOL, y_split) == holds
    np.testing.assert_array_equal(y_split, y)
    ref, ref_holds = reference(maps, x, meta, TOL)
    scale = np.abs(maps) @ np.abs(x)  # the size of each entry's terms: its rounding is a few ulps of it
    nc = int(meta[0])
    failed = not np.all((ref[:nc] >= 0.0) | (ref[:nc] >= -TOL * scale[:nc]))
    written = nc if failed and not holds else len(y)  # a failed check: only the checks are written
    np.testing.assert_array_equal(y[written:], 7.0)
    if holds == ref_holds:
        atol = 0 if not scale.size else 1e-13 * float(scale.max()) + 1e-300
        np.testing.assert_allclose(y[:written], ref[:written], rtol=0, atol=atol)
    else:  # only a check within rounding of the tolerance's edge can differ between two summation orders
        nc = int(meta[0])
        edge = np.abs(ref[:nc] + TOL * scale[:nc]) <= 1e-13 * scale[:nc]
        assert edge.any()


@pytest.mark.parametrize(("x", "holds"), [([1.0, 1.0], True), ([1.0, 1.0 + 1e-12], True), ([1.0, 1.0 + 1e-6], False),
                                         ([-1.0, -(1.0 - 1e-12)], True), ([-1.0, -(1.0 - 1e-6)], False)])
def test_a_check_within_the_relative_tolerance_holds(x, holds):
    """Hand values: the check is x_0 - x_1, its terms |x_0| + |x_1| of size 2 (of either sign: the size is
    of each product, not of the signed sum). A check of -1e-12 is within TOL = 1e-9 of them (rounding),
    one of -1e-6 is not."""
    maps = np.array([[1.0, -1.0], [1.0, 0.0]])  # one check, then u = x_0
    meta = np.array([1, 1, 2, -1, -1], dtype=np.int64)
    x = np.array(x)
    y = np.empty(2)
    assert region_kernel()[0](maps, x, WHOLE, meta, TOL, y) is holds
    np.testing.assert_array_equal(y[:1] if not holds else y, (maps @ x)[:1] if not holds else maps @ x)


def test_the_size_of_a_check_counts_every_term():
    """Hand values: the check 0*x_0 + x_1 - x_2 at x = (5, 1, 1 + 1e-12) is -1e-12 with terms of size 2: it
    holds. Its first term alone (0) or the size of the signed products would make it fail."""
    maps = np.array([[0.0, 1.0, -1.0], [1.0, 0.0, 0.0]])
    y = np.empty(2)
    assert region_kernel()[0](maps, np.array([5.0, 1.0, 1.0 + 1e-12]), WHOLE, np.array([1, 1, 2, -1, -1]), TOL, y)


def test_a_parameter_or_output_of_the_wrong_length_is_never_read_past():
    maps = np.ones((3, 4))
    meta = np.array([1, 1, 2, -1, -1], dtype=np.int64)
    assert not region_kernel()[0](maps, np.ones(3), WHOLE, meta, TOL, np.empty(3))
    assert not region_kernel()[0](maps, np.ones(4), WHOLE, meta, TOL, np.empty(2))
    assert not region_kernel()[0](maps, np.ones(2), np.ones(1), meta, TOL, np.empty(3))  # the pieces' sum
    assert not region_kernel()[0](maps, np.ones(2), np.ones(3), meta, TOL, np.empty(3))


def test_only_float64_vectors_are_taken():
    """The signatures are given: another dtype or a matrix is a TypeError (the MPC's hot path then takes
    the general one), never a compilation inside a timed call."""
    maps, meta, y = np.ones((3, 4)), np.array([1, 1, 2, -1, -1], dtype=np.int64), np.empty(3)
    for head in (np.ones(2, dtype=np.int64), np.ones(2, dtype=np.float32), np.ones((2, 1))):
        with pytest.raises(TypeError, match="No matching definition"):
            region_kernel()[0](maps, head, np.ones(2), meta, TOL, y)


def test_without_a_writable_cache_the_kernels_compile_in_memory(monkeypatch):
    """Numba raises RuntimeError at decoration when cache=True finds no cache directory (a read-only
    install and home); the module then compiles without a cache."""
    import numba

    from gmt_mpc.qp import _regions

    def njit(**options):
        if options.get("cache"):
            raise RuntimeError("cannot cache function 'f': no locator available")
        return numba.njit(**options)

    monkeypatch.setattr(_regions, "njit", njit)
    double = _regions._compiled(lambda v: 2.0 * v)
    assert double(1.5) == 3.0


def test_an_overflow_is_not_a_hit_and_u_is_clipped_lower_then_upper():
    kernel = region_kernel()[0]
    y = np.empty(2)
    assert not kernel(np.array([[1.0], [1e308]]), np.array([1e10]), WHOLE, np.array([1, 1, 2, -1, -1]), TOL, y)
    # u = 5 with lower bound 7 and upper bound 6 (crossed): the upper bound, applied last, wins
    maps = np.array([[5.0], [7.0], [6.0]])
    y = np.empty(3)
    assert kernel(maps, np.array([1.0]), WHOLE, np.array([0, 0, 1, 1, 2]), TOL, y)
    assert y[0] == 6.0


def reference_step(checks: list[float], k: int, significant: float) -> int:
    """The walk's rule as stated (ExactSolver._walk): drop the most negative multiplier when it is below
    ``significant`` or no slack is negative, else add the most negative slack; the first of equal ones."""
    mults, slacks = checks[:k], checks[k:]
    low, least = min(mults, default=0.0), min(slacks, default=0.0)
    if low < 0.0 and (low < significant or least >= 0.0):
        return mults.index(low)
    return k + slacks.index(least) if least < 0.0 else -1  # nothing negative: no step


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from([-2.0, -1.0, -1e-12, 0.0, 1e-12, 1.0]), max_size=8), st.data())
def test_the_compiled_walk_step_follows_the_rule(checks, data):
    """Values drawn with ties and near-zero entries, so that the first-of-equals and the significance
    threshold both matter."""
    k = data.draw(st.integers(0, len(checks)))
    significant = data.draw(st.sampled_from([-1e-9, -0.5, 0.0]))
    got = region_kernel()[1](np.array([*checks, 7.0]), k, len(checks), significant)  # a u entry after the checks
    assert got == reference_step(checks, k, significant)


def test_views_and_read_only_parameters_give_the_same_answer_without_a_new_compilation():
    """A strided view, a read-only array, a big-endian array and a list of the same parameter: the same
    answer as the contiguous array, and the compiled test keeps its one signature (a new one would be a
    compilation inside a timed call)."""
    import gmt_mpc as g
    from gmt_mpc.qp import ExactSolver

    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=10, N=3, Q=[500, 500, 1000], R=1.0)
    layout, values = mpc.bounds(lower=-2.0, upper=3.0, u_min=-4.0, u_max=4.0)
    solver = ExactSolver(mpc.qp(layout))
    x = np.concatenate([[-1.5, -3.0, 0.2], values])
    expected = solver.solve(x).u.copy()
    kernel = region_kernel()[0]
    signatures = len(kernel.signatures)
    read_only = x.copy()
    read_only.flags.writeable = False
    for variant in (np.repeat(x, 2)[::2], read_only, x.astype(">f8"), x.tolist()):
        np.testing.assert_array_equal(solver.solve(variant).u, expected)
        np.testing.assert_array_equal(solver.solve_u(variant), expected)
    assert len(kernel.signatures) == signatures


def test_a_failed_check_is_not_reset_by_a_later_one_within_the_tolerance():
    """Hand values (a reviewer's): check 0 is -1 (fails), check 1 is -1e-12 (within TOL of its terms): no hit."""
    maps = np.array([[1.0, -2.0], [1.0, -1.0], [1.0, 0.0]])
    assert not region_kernel()[0](maps, np.array([1.0, 1.0 + 1e-12]), WHOLE, np.array([2, 2, 3, -1, -1]), TOL,
                                  np.empty(3))


def test_the_tolerance_counts_the_terms_of_the_tail():
    """Hand values (a reviewer's): the check x_0 - x_1 with head (1,) and tail (1 + 1.5e-9,) is -1.5e-9, its
    terms of size 2, half of them in the tail: within TOL of 2, not of 1, so it holds only if they count."""
    maps = np.array([[1.0, -1.0], [1.0, 0.0]])
    assert region_kernel()[0](maps, np.array([1.0]), np.array([1.0 + 1.5e-9]), np.array([1, 1, 2, -1, -1]), TOL,
                              np.empty(2))
