"""The compiled hot path of the exact solver: one critical region evaluated at one parameter.

:func:`evaluate` is compiled by Numba (``cache=True``: once per machine, then loaded from the cache) and
is the only definition of a region's test (see :meth:`~gmt_mpc.qp.exact.ExactSolver`): ``y = maps @ x``,
whether every check (the first ``nc`` entries of ``y``) holds, and on a hit the clip of ``u`` into the
bound vectors. The parameter comes in two pieces, ``x = [head, tail]``, so that the MPC's hot path passes
the error state as it is and its bounds as an array made once (no parameter is formed per call).
Its signatures are given (compiled, or loaded from the cache, when the module is imported): ``head`` may
be any float64 vector (a view, read-only), the other arrays are the solver's own, and any other type is a
TypeError, never a compilation inside a timed call. Imported by :func:`gmt_mpc.qp.exact.region_kernel`
only when a solver is built, so that ``import gmt_mpc`` does not load Numba.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit, types

#: ``meta``'s entries: the number of checks, u's first and end rows, the first row of the lower and of
#: the upper bound vectors (-1: none).
NC, U0, U1, LO, HI = range(5)


def _compiled(fn: Callable[..., Any], signatures: list[Any] | None = None) -> Any:
    """``fn`` compiled by Numba (for ``signatures`` only, when given), cached on disk; in memory only where
    no cache directory is writable (a read-only install with a read-only home: Numba then has no cache
    locator)."""
    args = () if signatures is None else (signatures,)
    try:
        return njit(*args, cache=True, nogil=True)(fn)
    except RuntimeError:
        return njit(*args, nogil=True)(fn)


_VECTOR, _MATRIX = types.float64[::1], types.float64[:, ::1]
#: evaluate's signatures: ``head`` contiguous or not, writable or not; the solver's own arrays contiguous.
_EVALUATE = [types.boolean(_MATRIX, head, _VECTOR, types.int64[::1], types.float64, _VECTOR)
             for layout in ("C", "A") for head in (types.Array(types.float64, 1, layout),
                                                  types.Array(types.float64, 1, layout, readonly=True))]


def _evaluate(maps: np.ndarray, head: np.ndarray, tail: np.ndarray, meta: np.ndarray, tol: float,
              y: np.ndarray) -> bool:  # pragma: no cover
    """``y[:] = maps @ x`` with ``x = [head, tail]``; True when the region holds at ``x``, with ``u``
    (``y[U0:U1]``) then clipped into the bound rows of ``y``.

    A check holds when it is >= 0, or >= ``-tol`` times the size of its terms ``sum_j |maps_rj x_j|`` (the
    scale of its rounding). An overflow (inf or NaN anywhere in ``y``) is not a hit. The checks (the first
    ``nc`` rows) come first: when one fails, only they are written (a walk from this region reads no
    other row), and the rest of ``y`` is left as it was. (Not covered: Numba compiles it; the tests check
    it against NumPy.)
    """
    m, p = maps.shape
    h = head.shape[0]
    if h + tail.shape[0] != p or y.shape[0] != m:  # never read or write past an array
        return False
    nc = meta[NC]
    holds = True
    total = 0.0
    for i in range(m):
        if i == nc and not holds:
            return False
        acc = 0.0
        for j in range(h):
            acc += maps[i, j] * head[j]
        for j in range(h, p):
            acc += maps[i, j] * tail[j - h]
        y[i] = acc
        total += acc
        if i < nc and acc < 0.0 and holds:
            terms = 0.0
            for j in range(h):
                terms += abs(maps[i, j] * head[j])
            for j in range(h, p):
                terms += abs(maps[i, j] * tail[j - h])
            holds = acc >= -tol * terms
    if not holds or total - total != 0.0:
        return False
    u0, u1, lo, hi = meta[U0], meta[U1], meta[LO], meta[HI]
    for k in range(u1 - u0):
        if lo >= 0 and y[u0 + k] < y[lo + k]:
            y[u0 + k] = y[lo + k]
        if hi >= 0 and y[u0 + k] > y[hi + k]:
            y[u0 + k] = y[hi + k]
    return True


evaluate = _compiled(_evaluate, _EVALUATE)


@_compiled
def walk_step(y: np.ndarray, k: int, nc: int, significant: float) -> int:  # pragma: no cover
    """The check a walk step changes (:meth:`~gmt_mpc.qp.exact.ExactSolver._walk`), from a region's ``y``
    whose first ``k`` checks are multipliers and the next ``nc - k`` slacks: the most negative multiplier
    (an index < ``k``: drop its row) when it is below ``significant`` or no slack is negative, else the
    most negative slack (an index >= ``k``: add its row); the first of equal ones; -1 when no check is
    negative (only with NaN checks: the region would hold).
    """
    drop, low = -1, 0.0
    for i in range(k):
        if y[i] < low:
            drop, low = i, y[i]
    add = -1
    for i in range(k, nc):
        if add < 0 or y[i] < y[add]:
            add = i
    if drop >= 0 and (low < significant or add < 0 or y[add] >= 0.0):
        return drop
    return add if add >= 0 and y[add] < 0.0 else -1
