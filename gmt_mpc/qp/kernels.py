"""The linear-algebra kernels of the exact solver (:mod:`gmt_mpc.qp.exact`).

The KKT system of an active set, a primal active-set method (Nocedal & Wright, *Numerical Optimization*,
alg. 16.3), the least-violation linear program of the soft phase (HiGHS through its own Python API,
``highspy``), and the checks that keep the solver from reporting success on a wrong answer.
"""

from __future__ import annotations

import functools
import os
import sys
import threading
from typing import Any

import numpy as np

from .problem import QPData

#: Relative tolerance of the feasibility and sign checks.
TOL = 1e-9


def kkt_maps(h: np.ndarray, a_s: np.ndarray, fq: np.ndarray, bq_s: np.ndarray) -> tuple[np.ndarray, ...]:
    """Linear maps ``x -> u`` and ``x -> lambda_S`` of the KKT system with active rows ``S``.

    ``[[H, A_S'], [A_S, 0]] [u; lambda_S] = [-F_q x; B_q,S x]``.
    """
    n, k = h.shape[0], a_s.shape[0]
    kkt = np.zeros((n + k, n + k))
    kkt[:n, :n] = h
    kkt[:n, n:] = a_s.T
    kkt[n:, :n] = a_s
    sol = np.linalg.solve(kkt, np.vstack([-fq, bq_s]))
    return sol[:n], sol[n:]


def one_blas_thread() -> Any:
    """A context in which BLAS and LAPACK run on one thread (``threadpoolctl``), for the robust path and the
    soft phase: their matrices are at most a few hundred rows, where threads only cost, and on busy cores
    OpenBLAS's default threads made a 2x2 triangular solve take 8 ms instead of microseconds. Restored on
    exit (about 30 us). The limit is set when this is called, so call it only in a ``with``. It is
    process-wide: two threads in it at once may leave BLAS at one thread."""
    return blas_controller().limit(limits=1, user_api="blas")


@functools.cache
def blas_controller() -> Any:
    """The BLAS libraries (a ``threadpoolctl.ThreadpoolController``), looked up once per process after
    SciPy's own OpenBLAS is loaded (a few ms)."""
    import scipy.linalg  # noqa: F401  (its OpenBLAS, loaded before the controller looks)
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def highs() -> Any:
    """A HiGHS instance for :func:`least_violation`: silent, presolve off (the LPs are small, and each is new:
    presolve cost more than it saved), feasibility tolerances 1e-10."""
    import highspy  # the soft phase only: not imported by the hot path

    _first_highs(highspy)
    solver = highspy.Highs()
    for name, value in (("output_flag", False), ("presolve", "off"), ("primal_feasibility_tolerance", 1e-10),
                        ("dual_feasibility_tolerance", 1e-10)):
        solver.setOptionValue(name, value)
    return solver


_FIRST = threading.Lock()
_QUIET: list[bool] = []  # [True] once the process's first HiGHS instance was made


def _first_highs(highspy: Any) -> None:
    """Make the process's first HiGHS instance with the standard output (file descriptor 1) sent to
    /dev/null: HiGHS prints a banner there at its first construction in a process (only then), which would
    corrupt a run's output. Once per process, under a lock (another thread's output in that instant is
    lost too); with no file descriptor 1 (closed), nothing to protect."""
    with _FIRST:
        if _QUIET:
            return
        _QUIET.append(True)
        try:
            if sys.stdout is not None:
                sys.stdout.flush()
            saved = os.dup(1)
        except (OSError, ValueError):  # fd 1 closed, or sys.stdout closed: the banner goes nowhere visible
            highspy.Highs()
            return
        try:
            with open(os.devnull, "w") as null:
                os.dup2(null.fileno(), 1)
                highspy.Highs()
        finally:
            os.dup2(saved, 1)
            os.close(saved)


def least_violation(a_s: np.ndarray, b_s: np.ndarray, a_h: np.ndarray, b_h: np.ndarray, n: int, solver: Any
                    ) -> np.ndarray | None:
    """An input inside ``a_h u <= b_h`` of least ``sum max(0, a_s u - b_s)``; None if there is none.

    The LP in ``(u, s)``: minimise ``sum s`` subject to ``a_s u - s <= b_s``, ``a_h u <= b_h``, ``s >= 0``,
    solved by ``solver`` (a :func:`highs` instance; its model is replaced). A hard row on one input (an
    input bound) is passed as that column's bound, which the simplex method meets exactly when it is active
    (as a row it may end up within the feasibility tolerance of it, and the cutting planes would start from
    a violation that much too large).
    """
    import highspy

    inf = highspy.kHighsInf
    single = np.count_nonzero(a_h, axis=1) == 1
    col = np.argmax(a_h[single] != 0.0, axis=1)
    coef = a_h[single, col]
    value = b_h[single] / coef
    lower, upper = np.full(n, -inf), np.full(n, inf)
    np.minimum.at(upper, col[coef > 0.0], value[coef > 0.0])
    np.maximum.at(lower, col[coef < 0.0], value[coef < 0.0])
    a_h, b_h = a_h[~single], b_h[~single]
    ns, nh = a_s.shape[0], a_h.shape[0]
    rows = np.block([[a_s, -np.eye(ns)], [a_h, np.zeros((nh, ns))]])
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = n + ns, ns + nh
    lp.col_cost_ = np.r_[np.zeros(n), np.ones(ns)]
    lp.col_lower_, lp.col_upper_ = np.r_[lower, np.zeros(ns)], np.r_[upper, np.full(ns, inf)]
    lp.row_lower_, lp.row_upper_ = np.full(ns + nh, -inf), np.r_[b_s, b_h]
    lp.a_matrix_.format_ = highspy.MatrixFormat.kRowwise
    row, column = np.nonzero(rows)
    lp.a_matrix_.start_ = np.searchsorted(row, np.arange(ns + nh + 1)).astype(np.int32)
    lp.a_matrix_.index_, lp.a_matrix_.value_ = column.astype(np.int32), rows[row, column]
    solver.passModel(lp)
    solver.run()
    if solver.getModelStatus() != highspy.HighsModelStatus.kOptimal:
        return None
    return np.array(solver.getSolution().col_value[:n])


def rows_hold(data: QPData, kept: np.ndarray, u: np.ndarray) -> bool:
    """Whether ``u`` meets the kept rows to :data:`TOL` (relative)."""
    return bool(np.all(data.A[kept] @ u - data.b[kept] <= TOL * (1.0 + np.abs(data.b[kept]))))


def kkt_holds(data: QPData, kept: np.ndarray, u: np.ndarray, lam: np.ndarray) -> bool:
    """Whether ``u``, ``lam`` meet the KKT conditions of the kept rows to :data:`TOL` (relative)."""
    a, b, l_k = data.A[kept], data.b[kept], lam[kept]
    g = a @ u - b
    grad = data.H @ u + data.f
    scale = 1.0 + float(np.max(np.abs(data.f), initial=0.0)) + float(np.max(np.abs(data.H @ u), initial=0.0))
    return bool(np.all(g <= TOL * (1.0 + np.abs(b))) and np.all(l_k >= -TOL * scale)
                and np.max(np.abs(grad + a.T @ l_k), initial=0.0) <= TOL * scale
                and np.max(np.abs(l_k * g), initial=0.0) <= TOL * scale * (1.0 + float(np.max(np.abs(b), initial=0.0))))


def primal_active_set(H: np.ndarray, f: np.ndarray, A: np.ndarray, b: np.ndarray, u: np.ndarray,
                      max_iter: int | None = None) -> tuple[np.ndarray, np.ndarray, bool]:
    """``min 1/2 u'Hu + f'u  s.t.  A u <= b`` from a feasible ``u`` (Nocedal & Wright, alg. 16.3).

    Returns ``(u, multipliers, converged)``. Rows that ``u`` meets to within :data:`TOL` start active.
    Each iteration solves the equality-constrained step on the working set, then either moves to the
    first blocking row (and adds it) or, at a stationary point, drops the most negative multiplier. The
    point is stationary when the step is within :data:`TOL` of zero, and also, whatever its rounding, when
    ``n`` rows are working (they fix ``u``) or the last step was a full one (it reached the minimum on the
    working rows): at long horizons an ill-conditioned KKT system gave steps of 1e-8 there, and the method
    crept along them to its iteration limit.
    """
    m, n = A.shape
    u = np.asarray(u, dtype=float).copy()
    working: list[int] = []
    for i in np.flatnonzero(A @ u - b >= -TOL * (1.0 + np.abs(b))):
        if np.linalg.matrix_rank(A[[*working, int(i)]]) == len(working) + 1 and len(working) < n:
            working.append(int(i))
    lam_full = np.zeros(m)
    dependent: set[int] = set()  # rows found in the span of the working rows when they would block
    settled = False  # the last step was a full one
    for _ in range(max_iter or 20 * (m + n) + 50):
        k = len(working)
        kkt = np.zeros((n + k, n + k))
        kkt[:n, :n] = H
        kkt[:n, n:] = A[working].T
        kkt[n:, :n] = A[working]
        try:
            sol = np.linalg.solve(kkt, np.r_[-(H @ u + f), np.zeros(k)])
        except np.linalg.LinAlgError:  # the working rows are independent by construction; a failure is reported
            return u, lam_full, False
        p, lam = sol[:n], sol[n:]
        if settled or k == n or np.max(np.abs(p), initial=0.0) <= TOL * (1.0 + np.max(np.abs(u), initial=0.0)):
            settled = False
            if k == 0 or lam.min() >= -TOL * (1.0 + np.abs(lam).max()):
                lam_full[:] = 0.0
                lam_full[working] = lam
                return u, lam_full, True
            working.pop(int(lam.argmin()))
            dependent.clear()
            continue
        ap = A @ p
        alpha, block = 1.0, None
        # A row in the span of the working rows cannot block (a_i p = 0 in exact arithmetic); with many
        # nearly parallel rows (long horizons) rounding can say otherwise, so the blocking row is checked.
        for i in np.flatnonzero(ap > TOL * np.linalg.norm(A, axis=1) * np.linalg.norm(p)):
            if int(i) in working or int(i) in dependent:
                continue
            step = max(b[i] - A[i] @ u, 0.0) / ap[i]
            if step < alpha:
                alpha, block = step, int(i)
        if block is not None and (len(working) >= n or
                                  np.linalg.matrix_rank(A[[*working, block]]) < len(working) + 1):
            dependent.add(block)
            continue
        u = u + alpha * p
        if block is not None:
            working.append(block)
            dependent.clear()
        else:
            settled = True
    return u, lam_full, False
