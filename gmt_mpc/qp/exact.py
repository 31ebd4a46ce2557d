"""The built-in exact solver for the fallback QP of eq. (50).

**Critical regions, built lazily** (explicit MPC on the sets met). For an active set ``S`` (linearly
independent rows) the KKT system gives ``u``, the multipliers ``lambda_S`` and the slacks of the other rows
as linear maps of the parameter ``x``. They are stacked into one matrix per set, built the first time the
set is met and cached, so that one matrix product evaluates the candidate answer and every KKT condition.
For a strictly convex QP exactly one point satisfies them all, so a set whose multipliers and slacks are
all non-negative (to :data:`~gmt_mpc.qp.kernels.TOL` relative to the size of each check's terms) gives the
optimum. That test (the product, the checks, the clip into the input bounds) is compiled by Numba
(:mod:`gmt_mpc.qp._regions`, loaded with the first solver of a process). Online:

1. **Warm start:** the set of the previous call (in MPC it rarely changes), then that set shifted one
   step along the horizon (:attr:`~gmt_mpc.qp.problem.ParametricQP.shift`), the usual change.
2. **Walk:** otherwise the neighbouring set: drop the row of the most negative multiplier, or else add
   the most violated row (a primal-dual active-set step), until the checks hold; every set visited is
   cached. A set visited twice or a dependent row ends the walk; then the sets found last are tried.
3. **LDP / NNLS** (Lawson & Hanson, *Solving Least Squares Problems*, ch. 23), the robust path: the QP is
   turned into a least-distance problem solved by ``scipy.optimize.nnls``; the active set it finds is
   re-solved exactly and checked; a guess that fails the KKT check is finished by a primal active-set
   method (Nocedal & Wright, *Numerical Optimization*, alg. 16.3). The set found is cached for the next
   call.

When no input inside the hard rows (input bounds) meets every soft row (output bounds), the answer is
the lexicographic one (status ``"softened"``): first the least total violation ``V*`` of the soft rows, a
linear program (HiGHS, through ``highspy``), then the least cost among the inputs whose violation
is ``V*``. That set is ``{E in the hard rows: sum_i max(0, A_i E - b_i) <= V*}``, the intersection of the
half-spaces ``sum_{i in S} (A_i E - b_i) <= V*`` over every subset ``S`` of the soft rows; the solver adds
the one violated at the current answer (a cutting plane) and re-solves exactly until none is, which takes
at most one round per distinct ``S`` (capped at :data:`MAX_CUTS`; past it the status is ``"failed"``).
Every cut is tight at the answer; when that degeneracy makes the active-set method cycle, the cuts are
solved again with slacks spread within the tolerance; when it still cycles, the status is ``"failed"``.

Hard simple bounds hold exactly: an active one is copied from the parameter, and an answer is clipped
into the others. Rows with no input in them (``C B = 0`` under Euler) are left out and reported; see
:class:`~gmt_mpc.qp.problem.QPResult`. SciPy is imported only by the robust path and the soft phase
(:meth:`ExactSolver.warm_up` imports it ahead of a timed call).
"""

from __future__ import annotations

import functools
import importlib
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from itertools import combinations
from typing import Any

import numpy as np

from ..errors import ParameterError, ParameterTypeError, SolverError
from ..stops import deferred_signals
from .kernels import (
    TOL,
    blas_controller,
    highs,
    kkt_holds,
    kkt_maps,
    least_violation,
    one_blas_thread,
    primal_active_set,
    rows_hold,
)
from .problem import ParametricQP, QPData, QPResult, QPStatus

#: ``"regions"`` (the default: cached critical regions, then the robust path) or ``"nnls"`` (the robust
#: path only, a check of the other).
METHOD = "regions"

#: Most cutting planes of the soft phase; an answer not settled by then is reported as failed.
MAX_CUTS = 500

#: How many of the regions found last (by a shift or a walk) are tried when a walk fails.
RECENT = 4

#: Most bytes of cached region maps per solver; past it the cache is emptied and refilled.
CACHE_BYTES = 64 * 2**20


_F64 = np.dtype(np.float64)
#: A region that holds at ``x``, with its ``y = maps @ x``.
_Found = tuple["_Region", np.ndarray]
#: The region test: ``(maps, head, tail, meta, tol, y) -> holds`` (:func:`gmt_mpc.qp._regions.evaluate`).
_Kernel = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, np.ndarray], bool]
#: The empty tail of a parameter passed whole (see :func:`gmt_mpc.qp._regions.evaluate`).
_WHOLE = np.empty(0)
#: The fields of a region's record that are the same for every call (see ``ExactSolver._from_region``).
_RECORD = {"status": QPStatus.OPTIMAL, "slack": 0.0, "solver": "exact", "iterations": None, "message": "region",
           "max_violation": None, "primal_residual": None, "kkt_residual": None, "validated": None}


def _size(x: np.ndarray) -> float:
    """``max |x_j|``: with rows of 1-norm 1, no term of a check is larger."""
    return max(map(abs, x.tolist()), default=0.0)


@functools.cache
def region_kernel() -> tuple[_Kernel, Callable[[np.ndarray, int, int, float], int]]:
    """The compiled region test and walk step (:func:`gmt_mpc.qp._regions.evaluate`, ``walk_step``),
    loaded and run once on a tiny region so that no timed call pays for Numba's import, compilation or
    cache load. Ctrl-C (SIGTERM, SIGHUP) is held until the import is done: cut short, it would leave Numba
    half-imported for the rest of the process."""
    with deferred_signals():
        from ._regions import evaluate, walk_step

        y = np.empty(2)
        evaluate(np.eye(2), np.ones(2), _WHOLE, np.array([1, 1, 2, -1, -1]), TOL, y)
        walk_step(y, 1, 2, -TOL)
    return evaluate, walk_step


class _Region:
    """One active set's maps: ``y = maps @ x`` holds the scaled checks, ``u``, the multipliers, and the
    bound values used to clip ``u`` (see :meth:`ExactSolver._build`)."""

    __slots__ = ("active", "k", "maps", "record", "rows", "shifted", "size")

    def __init__(self, active: tuple[int, ...], maps: np.ndarray, rows: list[int],
                 shifted: tuple[int, ...] | None, dropped: tuple[int, ...]) -> None:
        self.active = active  # the active rows, sorted
        self.size = maps.shape[0]  # rows of y
        self.record = {**_RECORD, "active": active, "dropped": dropped}  # the fields of its every answer
        self.maps = maps
        self.rows = rows  # the row of each check: the active rows (multipliers), then the others (slacks)
        self.k = len(active)
        self.shifted = shifted  # the set one step later along the horizon (None: no shift is known)


@dataclass(frozen=True)
class ExplicitQP:
    """The QP as an explicit piecewise-affine law (every critical region): see :meth:`ExactSolver.explicit`.

    For a parameter ``x``, region ``r`` holds when every entry of ``checks[r] @ x`` is >= -TOL times the
    size of its terms (:data:`~gmt_mpc.qp.kernels.TOL`; the rows are scaled to 1-norm 1); the answer is
    then ``u[r] @ x``, clipped into the hard bounds (``u[j] <= upper_map[i] @ x`` for ``j = upper_vars[i]``,
    likewise ``lower``). When no region holds the soft phase is needed. A row of ``dropped_map @ x`` > 0
    is a broken row that no input enters (the answer is then ``"softened"``).
    """

    checks: tuple[np.ndarray, ...]  # per region, (kept rows, p)
    u: tuple[np.ndarray, ...]  # per region, (n, p)
    upper_vars: np.ndarray
    upper_map: np.ndarray
    lower_vars: np.ndarray
    lower_map: np.ndarray
    dropped_map: np.ndarray


class ExactSolver:
    """Exact solution of a :class:`ParametricQP` (the default ``"exact"`` backend).

    Parameters
    ----------
    qp : ParametricQP
        ``H`` must be symmetric positive definite.
    method : {"regions", "nnls"}, optional
        Default: :data:`METHOD`. ``"nnls"`` skips the cached regions (every call takes the robust path).

    Attributes
    ----------
    hits, shifts, walks, recalls, robust : int
        Calls answered by the previous call's set, by that set shifted, by a walk, by a set found lately,
        and by the robust path (or the soft phase).
    """

    name = "exact"

    def __init__(self, qp: ParametricQP, method: str | None = None) -> None:
        t0 = time.perf_counter()
        self.qp = qp
        self.method = method or METHOD
        if self.method not in ("regions", "nnls"):
            raise ParameterError(f"method ({self.method!r}) must be 'regions' or 'nnls'")
        self.kept = np.array(qp.kept, dtype=int)
        self.dropped = np.array(qp.dropped, dtype=int)
        if not np.allclose(qp.H, qp.H.T, rtol=1e-12, atol=1e-12 * max(1.0, float(np.abs(qp.H).max(initial=0.0)))):
            raise ParameterError("H must be symmetric (eq. 49's Hessian G'QG + R)")
        try:
            self._chol = np.linalg.cholesky(qp.H)  # lower, H = L L'
        except np.linalg.LinAlgError:
            raise ParameterError("H must be symmetric positive definite (eq. 49: R > 0)") from None
        self._n = qp.H.shape[0]
        self._nc = self.kept.size
        self._shape = (qp.B_q.shape[1],)  # the parameter's
        hard = set(qp.hard)
        self._soft_kept = np.array([i for i in qp.kept if i not in hard], dtype=int)
        # Hard simple bounds: u[var] <= B_q[row] x (sign +1) or u[var] >= -B_q[row] x (sign -1).
        lower, upper = qp.simple_bounds(hard)
        self._hard_bounds = {r: (j, -1.0) for r, j in lower} | {r: (j, 1.0) for r, j in upper}
        self._upper_vars = np.array([j for _, j in upper], dtype=int)
        self._upper_map = qp.B_q[[r for r, _ in upper]]
        self._lower_vars = np.array([j for _, j in lower], dtype=int)
        self._lower_map = -qp.B_q[[r for r, _ in lower]]
        # A bound on every input, each var once, in order (eq. 50's E_min, E_max): a region's maps then give
        # the bound vectors themselves, and the region test clips u into them. Otherwise (some inputs
        # bounded, e.g. by solve_qp) the clip indexes the bounded ones.
        n = self._n
        full_lo = self._lower_vars.tolist() == list(range(n))
        full_hi = self._upper_vars.tolist() == list(range(n))
        self._indexed_clip = not ((full_lo or not self._lower_vars.size) and (full_hi or not self._upper_vars.size))
        self._has_dropped = bool(self.dropped.size)
        self._clipped = not (self._indexed_clip or self._has_dropped)
        self._dropped_map = -qp.B_q[self.dropped]  # A_j = 0, so A_j u - b_j = -B_q,j x
        tail = [np.zeros((0, qp.B_q.shape[1]))]
        if full_lo:
            tail.append(self._lower_map)
        if full_hi:
            tail.append(self._upper_map)
        self._tail = np.vstack(tail)
        nc, m = self._nc, qp.A.shape[0]
        self._u = slice(nc, nc + n)
        self._lam = slice(nc + n, nc + n + m)
        off = nc + n + m
        lo, hi = (off if full_lo else -1), (off + n * full_lo if full_hi else -1)
        self._meta = np.array([nc, nc, nc + n, lo, hi], dtype=np.int64)  # see gmt_mpc.qp._regions
        self._test: _Kernel = self._first_test  # the compiled kernels, loaded at the first test
        self._step: Callable[[np.ndarray, int, int, float], int] = self._first_step
        self._regions: dict[tuple[int, ...], _Region | None] = {}
        self._bytes = 0
        self._last: _Region | None = None
        self._missed = _WHOLE  # the y of the last failed test of the previous call's set (solve_last)
        self._highs: Any = None  # the soft phase's LP solver (kernels.highs), made at its first use
        self._recent: list[_Region | None] = [None]  # the regions found last by shifts and walks, latest first
        self.hits = self.shifts = self.walks = self.recalls = self.robust = 0
        if self.method == "regions":
            self._last = self._region(())
        self.build_s = time.perf_counter() - t0

    def _first_test(self, *args: Any) -> bool:
        """The region test of the first call: loads the compiled kernels (:func:`region_kernel`), which
        then answer every later call. Numba costs about 100 MiB and 0.5 s, which a process that builds
        solvers but never solves online (the compiled engine's, whose graph holds the explicit law) does
        not pay; a loop with a deadline loads them when it is built (:meth:`warm_up`)."""
        self._test, self._step = region_kernel()
        return self._test(*args)

    def _first_step(self, *args: Any) -> int:
        """The walk step before any test (see :meth:`_first_test`)."""
        self._test, self._step = region_kernel()
        return self._step(*args)

    @staticmethod
    def warm_up() -> None:
        """Load what the region test, the robust path and the soft phase use (Numba's compiled kernels,
        SciPy and HiGHS, about 1 s the first time) and make the process's first HiGHS instance, so that a
        timed first call does not pay for it (the closed loop's deadline)."""
        region_kernel()
        for module in ("scipy.linalg", "scipy.optimize"):
            importlib.import_module(module)
        highs()
        blas_controller()

    def explicit(self, max_regions: int) -> ExplicitQP | None:
        """Every critical region of the QP (explicit MPC, offline), built as the online solver builds them
        (:meth:`_build`), so that a region taken from it is one this solver accepts; None when there are
        more than ``max_regions`` candidate sets (every set of at most ``n`` kept rows)."""
        kept, n, nc = self.kept.tolist(), self._n, self._nc
        if sum(math.comb(nc, size) for size in range(min(n, nc) + 1)) > max_regions:
            return None
        sets = (s for size in range(min(n, nc) + 1) for s in combinations(kept, size))
        regions = [r for r in map(self._build, sets) if r is not None]
        return ExplicitQP(checks=tuple(r.maps[:nc] for r in regions), u=tuple(r.maps[self._u] for r in regions),
                          upper_vars=self._upper_vars, upper_map=self._upper_map, lower_vars=self._lower_vars,
                          lower_map=self._lower_map, dropped_map=self._dropped_map)

    # -- regions ----------------------------------------------------------------------------------------
    def _region(self, active: tuple[int, ...]) -> _Region | None:
        """The cached region of a sorted active set, built on first use; None if its rows are dependent."""
        if active in self._regions:
            return self._regions[active]
        reg = self._build(active)
        if self._bytes > CACHE_BYTES:
            self._regions.clear()
            self._bytes = 0
        self._regions[active] = reg
        self._bytes += reg.maps.nbytes if reg is not None else 0
        return reg

    def _build(self, active: tuple[int, ...]) -> _Region | None:
        """``maps`` = ``[checks; u; multipliers; lower bounds; upper bounds]`` as maps of ``x`` (the bounds only
        when every input has one, for the clip of :meth:`_region_u`).

        Checks: the multipliers of ``active``, then the slacks ``b_j - A_j u`` of the other kept rows, each
        scaled by its row's 1-norm so that one tolerance fits all. An active hard bound's ``u`` is the
        bound's value itself (so it holds exactly).
        """
        qp, rows = self.qp, list(active)
        if rows and np.linalg.matrix_rank(qp.A[rows]) < len(rows):
            return None
        u_map, lam_map = kkt_maps(qp.H, qp.A[rows], qp.F_q, qp.B_q[rows])
        for r in rows:
            if r in self._hard_bounds:
                j, sign = self._hard_bounds[r]
                u_map[j] = sign * qp.B_q[r]
        rest = [j for j in self.kept.tolist() if j not in active]
        check = np.vstack([lam_map, qp.B_q[rest] - qp.A[rest] @ u_map])
        check /= np.maximum(np.abs(check).sum(axis=1), 1e-300)[:, None]
        lam_full = np.zeros((qp.A.shape[0], qp.B_q.shape[1]))
        lam_full[rows] = lam_map
        maps = np.ascontiguousarray(np.vstack([check, u_map, lam_full, self._tail]))
        shifted = tuple(sorted(s for r in rows if (s := qp.shift[r]) >= 0)) if qp.shift else None
        return _Region(active, maps, [*rows, *rest], shifted, qp.dropped)

    def _walk(self, reg: _Region, y: np.ndarray, x: np.ndarray) -> _Found | None:
        """From ``reg``, whose checks (the first of ``y = maps @ x``) fail at ``x``, to the region whose
        checks hold: ``(region, y)``, or None when the walk revisits a set or meets a dependent row.

        Each step drops the row of the most negative multiplier, or else adds the most violated row (a
        primal-dual active-set step); in MPC one or two steps are the rule.
        """
        nc, n = self._nc, self._n
        visited = {reg.active}
        significant = -TOL * _size(x)  # below this a check is negative beyond its rounding
        for _ in range(nc + n + 1):
            pos = self._step(y, reg.k, nc, significant)
            if pos < 0:
                return None
            if pos < reg.k:  # drop
                nxt = tuple(r for r in reg.active if r != reg.rows[pos])
            else:  # add
                nxt = tuple(sorted((*reg.active, reg.rows[pos])))
            if nxt in visited or len(nxt) > n:
                return None
            cand = self._region(nxt)
            if cand is None:
                return None
            visited.add(nxt)
            reg = cand
            y, holds = self._evaluate(reg, x)
            if holds:
                return reg, y
        return None

    def _shifted(self, reg: _Region, x: np.ndarray) -> _Found | None:
        """The region of ``reg``'s set moved one step along the horizon (:attr:`ParametricQP.shift`) with its
        ``y`` at ``x``, if its checks hold there."""
        if reg.shifted is None:
            return None
        nxt = self._region(reg.shifted)
        if nxt is None or nxt is reg:
            return None
        y, holds = self._evaluate(nxt, x)
        return (nxt, y) if holds else None

    def _recall(self, reg: _Region, x: np.ndarray) -> _Found | None:
        """The first of the regions found last (other than ``reg``) whose checks hold at ``x``."""
        for other in self._recent:
            if other is not None and other is not reg:
                y, holds = self._evaluate(other, x)
                if holds:
                    return other, y
        return None

    def _from_region(self, reg: _Region, y: np.ndarray, x: np.ndarray, tail: np.ndarray = _WHOLE) -> QPResult:
        """The record of a region's answer ``y`` (tested and clipped by :meth:`_evaluate`) at the parameter
        ``[x, tail]``, with no copies: ``u`` and the multipliers are views of ``y``.

        An active hard bound holds exactly by construction, and ``u`` is clipped into the others (its
        rounding may cross one by an ulp).
        """
        # The record without the frozen dataclass's __init__ (which sets each of its 13 fields through
        # object.__setattr__): the same fields, filled in place from the region's own. This is the hot path.
        r = object.__new__(QPResult)
        d = r.__dict__
        d.update(reg.record)
        d["u"] = u = y[self._u]
        d["multipliers"] = y[self._lam]
        if self._clipped:  # every bound applied by the compiled test, no dropped row: the common case
            return r
        if tail.size:
            x = np.concatenate((x, tail))
        if self._indexed_clip:
            self._clip(u, x)
        if self._has_dropped:  # the same product as the robust path's, so that both say the same
            worst_dropped = float(self._dropped_map.dot(x).max())
            if worst_dropped > 0.0:
                d["slack"], d["status"] = worst_dropped, QPStatus.SOFTENED
        return r

    def _region_u(self, y: np.ndarray, x: np.ndarray) -> np.ndarray:
        """A region's ``u`` (a view of ``y``), inside the hard bounds exactly (see :meth:`_from_region`):
        :meth:`_evaluate` has clipped it into bound vectors; bounds on some inputs only are applied here."""
        u = y[self._u]
        if self._indexed_clip:
            self._clip(u, x)
        return u

    def __getstate__(self) -> dict[str, Any]:
        """The state to pickle (a sweep sends its scenario's loops to workers): the soft phase's HiGHS
        instance cannot be pickled, and is made again at the next soft phase."""
        return {**self.__dict__, "_highs": None}

    def solve_array(self, x: np.ndarray, tested: bool = False) -> QPResult:
        """:meth:`solve` for a float64 array made by the caller (the hot path of
        :meth:`~gmt_mpc.mpc.LinearMPC.solve_constrained`), checked only when the previous call's set does
        not hold at it (a NaN, an infinity or a wrong length never does: the compiled test refuses them).
        ``tested``: the caller has checked ``x`` (finite, of the right length) and :meth:`solve_last` has
        just missed at it: neither the checks nor the test are repeated."""
        return self._solve(x, checked=tested, tested=tested)

    def solve_last(self, head: np.ndarray, tail: np.ndarray = _WHOLE) -> QPResult | None:
        """:meth:`solve`'s answer at ``x = [head, tail]`` when the previous call's set holds there, else
        None (and no other path is tried). The MPC's hot path: ``head`` is its error state as given (any
        float64 vector), ``tail`` its bounds' values, a contiguous array made once. A NaN, an infinity or
        a wrong length never holds (the compiled test refuses them), so nothing is checked here."""
        reg = self._last
        if reg is None:
            return None
        self._missed = y = np.empty(reg.size)  # on a miss, _solve's walk starts from it
        if self._test(reg.maps, head, tail, self._meta, TOL, y):
            self.hits += 1
            if self._clipped:  # _from_region's record, inlined (a call costs 0.3 us of a 2 us hot path)
                r = object.__new__(QPResult)
                d = r.__dict__
                d.update(reg.record)
                d["u"], d["multipliers"] = y[self._u], y[self._lam]
                return r
            return self._from_region(reg, y, head, tail)
        return None

    def solve_u(self, x: np.ndarray) -> np.ndarray:
        """Only the optimal input sequence for parameter ``x`` (no record on the previous call's set)."""
        x = self._parameter(x)
        if self._last is not None:
            y, holds = self._evaluate(self._last, x)
            if holds:
                self.hits += 1
                return self._region_u(y, x)
        return self._solve(x).u

    def _parameter(self, x: object) -> np.ndarray:
        """``x`` as a finite float64 vector of the QP's parameter length, or a one-line ParameterError."""
        if type(x) is np.ndarray and x.dtype is _F64:  # a view or a read-only array: a copy, so that the
            arr = x if x.flags.c_contiguous and x.flags.writeable else x.copy()  # compiled test has one type
        else:
            try:
                arr = np.array(x, dtype=float)  # a copy: contiguous and writeable
            except (TypeError, ValueError):
                raise ParameterTypeError(f"x ({x!r}) must be a vector of real numbers") from None
        if arr.shape != self._shape:
            raise ParameterError(f"x has shape {arr.shape}, must be {self._shape}: the QP's parameter")
        total = sum(arr.tolist())
        if total - total != 0.0 and not np.all(np.isfinite(arr)):  # the sum is the cheap test
            raise ParameterError(f"x ({arr.tolist()}) must be finite")
        return arr

    def _evaluate(self, reg: _Region, x: np.ndarray) -> tuple[np.ndarray, bool]:
        """``y = maps @ x`` and whether the region holds at ``x`` (its checks, the first ``nc`` entries of
        ``y``, are >= 0 or within ``TOL`` of the size of their terms; ``y`` is finite). On a hit ``u`` is
        clipped into the bound vectors. Compiled: :func:`gmt_mpc.qp._regions.evaluate`."""
        y = np.empty(reg.size)
        return y, self._test(reg.maps, x, _WHOLE, self._meta, TOL, y)

    # -- nnls -------------------------------------------------------------------------------------------
    def _active_set_nnls(self, data: QPData) -> tuple[int, ...] | None:
        """Active set of the kept rows by LDP -> NNLS; ``None`` if the kept rows are infeasible."""
        from scipy.linalg import solve_triangular
        from scipy.optimize import nnls

        kept = self.kept
        if kept.size == 0:  # nothing to constrain (and scipy's nnls crashes on an empty matrix)
            return ()
        norms = np.linalg.norm(data.A[kept], axis=1)
        a, b = data.A[kept] / norms[:, None], data.b[kept] / norms  # unit rows: same set, better scaled
        # u = L^-T (z - L^-1 f): min ||z||  s.t.  A L^-T z <= b + A H^-1 f.
        l_inv_f = solve_triangular(self._chol, data.f, lower=True)
        g = solve_triangular(self._chol, a.T, lower=True).T  # A L^-T
        h = b + g @ l_inv_f
        e = np.vstack([-g.T, -h[None, :]])
        rhs = np.zeros(e.shape[0])
        rhs[-1] = 1.0
        w, _ = nnls(e, rhs, maxiter=50 * e.shape[1] + 100)
        r = e @ w - rhs
        if abs(r[-1]) <= 1e-12:  # the residual vanishes only when the constraints are inconsistent
            return None
        z = -r[:-1] / r[-1]
        u = solve_triangular(self._chol.T, z - l_inv_f, lower=False)
        viol = a @ u - b
        # LDP's z loses digits when |h| >> |G|; take the rows it finds near-active, then refine exactly.
        guess = tuple(int(kept[j]) for j in np.flatnonzero(viol >= -1e-6 * (1.0 + np.abs(b))))
        return self._refine(self._independent(guess), data)

    def _refine(self, active: tuple[int, ...], data: QPData, max_iter: int = 100) -> tuple[int, ...]:
        """Correct an active-set guess until the KKT conditions hold exactly (primal-dual active set).

        Each round solves the equality-constrained KKT system of ``active``, then drops the most negative
        multiplier, or else adds the most violated kept row; it stops when neither exists.
        """
        kept = self.kept
        rows = list(active)
        for _ in range(max_iter):
            u_col, lam = kkt_maps(data.H, data.A[rows], data.f[:, None], data.b[rows, None])
            lam = lam[:, 0]
            if lam.size and lam.min() < -TOL * (1.0 + np.abs(lam).max()):
                rows.pop(int(lam.argmin()))
                continue
            viol = data.A[kept] @ u_col[:, 0] - data.b[kept]
            worst = int(viol.argmax())
            if viol[worst] > TOL * (1.0 + abs(data.b[kept][worst])) and kept[worst] not in rows:
                candidate = [*rows, int(kept[worst])]
                if np.linalg.matrix_rank(data.A[candidate]) == len(candidate):
                    rows = candidate
                    continue
            break
        return tuple(rows)

    # -- full result ------------------------------------------------------------------------------------
    def solve(self, x: np.ndarray) -> QPResult:
        """Solve the QP for parameter ``x``; never raises on infeasibility.

        Returns
        -------
        QPResult
            ``status`` is ``"optimal"``, ``"softened"`` (see the module docstring) or, only if the hard rows
            themselves cannot hold or an iteration limit is hit, ``"failed"``; ``slack`` is the largest
            violation of a soft row. ``message`` names the path: ``"region"`` or ``"nnls"``.
        """
        return self._solve(self._parameter(x))

    def _solve(self, x: np.ndarray, checked: bool = True, tested: bool = False) -> QPResult:
        """:meth:`solve` for a float64 vector of the right length, finite unless not ``checked``; the
        previous call's set already tested at ``x`` (and missed) when ``tested``."""
        reg = self._last
        if not tested:
            hit = self.solve_last(x)  # the previous call's set: the hot path
            if hit is not None:
                return hit
        y = self._missed
        if not checked:
            x = self._parameter(x)
        if reg is not None:
            # in MPC the next active set is often the last one, shifted
            found = self._shifted(reg, x)
            if found is not None:
                self.shifts += 1
            else:
                found = self._walk(reg, y, x)
                if found is not None:
                    self.walks += 1
                else:
                    found = self._recall(reg, x)
                    self.recalls += found is not None
            if found is not None:
                if found[0] not in self._recent:
                    self._recent = [found[0], *self._recent[: RECENT - 1]]
                self._last = found[0]
                return self._from_region(*found, x)
        self.robust += 1
        with one_blas_thread():
            return self._robust_answer(x)

    def _robust_answer(self, x: np.ndarray) -> QPResult:
        """:meth:`_solve` when no cached region holds at ``x``: the robust path, then the region of the set
        it found (which warm-starts the next call), or its own record."""
        # The QP is homogeneous in x (u(c x) = c u(x), and so are the multipliers and the slack). The robust
        # path's tolerances are TOL (1 + |b_i|) per row, relative for rows of size >= 1: a parameter smaller
        # than that is multiplied up to unit size by a power of two (exactly) first. A larger one is left as
        # it is, so that a loose bound (1e12 as "no bound") does not shrink the other rows below the
        # tolerances (the soft phase's LP is scaled on its own: see _soften).
        size = _size(x)
        k = min(math.frexp(size)[1], 0) if size > 0.0 else 0
        unit = np.ldexp(x, -k)
        found = self._robust(unit)
        if isinstance(found, QPResult):
            return found
        u, lam, active, feasible, ok, data = found
        if feasible and self._last is not None:  # the answer of this set's region, which warm-starts the next call
            reg = self._region(tuple(sorted(active)))
            if reg is not None:
                y, holds = self._evaluate(reg, x)
                if holds:  # the same answer for the same x, whichever path found the set
                    self._last = reg
                    return self._from_region(reg, y, x)
        result = self._result(self._clip(u, unit), unit, lam, active, feasible, ok, data)
        if k == 0:
            return result
        with np.errstate(over="ignore"):  # beyond the float range: infinite (then an overflow, below)
            u, slack = np.ldexp(result.u, k), float(np.ldexp(result.slack, k))
            multipliers = None if result.multipliers is None else np.ldexp(result.multipliers, k)
        if not np.all(np.isfinite(u)):
            return self._overflow()
        return replace(result, u=u, slack=slack, multipliers=multipliers)

    def _robust(self, x: np.ndarray) -> QPResult | tuple[np.ndarray, np.ndarray, tuple[int, ...], bool, bool, QPData]:
        """The robust path at parameter ``x`` (of unit size): ``(u, multipliers, active, feasible, ok, data)``
        (``feasible``: the kept rows hold, else the soft phase answered), or the record of an overflow."""
        qp = self.qp
        lam = np.zeros(qp.A.shape[0])
        ok = True
        data = qp.instance(x)
        if not (np.all(np.isfinite(data.f)) and np.all(np.isfinite(data.b))):  # f = F_q x or b = B_q x overflowed
            return self._overflow()
        try:
            found_set = self._active_set_nnls(data)
        except ValueError:  # an overflow inside LDP (SciPy's nnls refuses infinities)
            return self._overflow()
        active = found_set or ()
        # Re-solve the KKT system of the active set found (exact to rounding), then check it: LDP's
        # infeasibility test misses nearly inconsistent rows, and its active set may be a guess.
        rows = list(active)
        u_col, lam_s = kkt_maps(qp.H, qp.A[rows], data.f[:, None], data.b[rows, None])
        u = u_col[:, 0]
        lam[rows] = lam_s[:, 0]
        feasible = found_set is not None and kkt_holds(data, self.kept, u, lam)
        if found_set is not None and not feasible and rows_hold(data, self.kept, u):
            u, lam, ok, active = self._finish(data, u)
            feasible = True
        if not feasible:  # a kept row that the answer breaks: the soft phase finds the least violation
            u, lam, ok, active, feasible = self._soften(data, x)
        return u, lam, active, feasible, ok, data

    def _finish(self, data: QPData, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool, tuple[int, ...]]:
        """The optimum from an input ``u`` that meets the kept rows (a primal active set): ``(u, multipliers
        of every row, ok, active rows)``, ``ok`` only if it converged and meets the KKT conditions (as every
        answer called optimal)."""
        kept = self.kept
        u, lam_k, ok = primal_active_set(data.H, data.f, data.A[kept], data.b[kept], u)
        lam = np.zeros(data.A.shape[0])
        lam[kept] = lam_k
        return u, lam, ok and kkt_holds(data, kept, u, lam), tuple(int(r) for r in kept[lam_k > 0])

    def _overflow(self) -> QPResult:
        """The record of a parameter so large that the QP's data overflow: failed, with NaN inputs."""
        return QPResult(u=np.full(self._n, np.nan), status=QPStatus.FAILED, slack=math.inf, active=(),
                        multipliers=None, solver=self.name, dropped=self.qp.dropped, message="overflow")

    def _result(self, u: np.ndarray, x: np.ndarray, lam: np.ndarray, active: tuple[int, ...], feasible: bool,
                ok: bool, data: QPData) -> QPResult:
        """The record: ``feasible`` says the kept rows were found to hold (else the soft phase answered)."""
        qp = self.qp
        # Rows with no input: their violation is -b_j, whatever u is.
        dropped = float(np.max(self._dropped_map @ x, initial=0.0)) if self.dropped.size else 0.0
        slack = dropped
        if not feasible:
            soft_kept = self._soft_kept
            g = data.A[soft_kept] @ u - data.b[soft_kept]
            kept_slack = float(np.max(g, initial=0.0))
            feasible = bool(np.all(g <= TOL * (1.0 + np.abs(data.b[soft_kept]))))  # row by row, as rows_hold
            slack = max(slack, kept_slack)
        if not ok:
            status = QPStatus.FAILED
        elif feasible and dropped <= 0.0:
            status, slack = QPStatus.OPTIMAL, 0.0
        else:
            status = QPStatus.SOFTENED
        return QPResult(u=u, status=status, slack=max(slack, 0.0), active=tuple(sorted(active)), multipliers=lam,
                        solver=self.name, dropped=qp.dropped, message="nnls")

    def _clip(self, u: np.ndarray, x: np.ndarray) -> np.ndarray:
        """``u`` inside the hard simple bounds exactly (an answer may miss them by rounding)."""
        if self._upper_vars.size:  # .at: two bound rows on one input both apply (the tighter wins)
            np.minimum.at(u, self._upper_vars, self._upper_map @ x)
        if self._lower_vars.size:
            np.maximum.at(u, self._lower_vars, self._lower_map @ x)
        return u

    # -- soft rows --------------------------------------------------------------------------------------
    def _soften(self, data: QPData, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool, tuple[int, ...], bool]:
        """The lexicographic answer when the kept rows cannot all hold: ``(u, multipliers, ok, active,
        feasible)``.

        ``multipliers`` are those of the hard rows in the last cutting-plane QP (0 for soft rows). When the
        least violation's input meets every kept row after all (nearly inconsistent rows that LDP took for
        inconsistent), the answer is the ordinary optimum from that input instead (a primal active set:
        ``feasible``, with its ``active`` rows and multipliers). The caller clips ``u`` into the hard bounds.
        """
        n = data.H.shape[0]
        hard = np.array(data.hard, dtype=int)
        soft = self._soft_kept
        a_s, b_s, a_h, b_h = data.A[soft], data.b[soft], data.A[hard], data.b[hard]
        # HiGHS's tolerances are absolute, so its LP leaves out the soft rows that no input inside a box of
        # hard bounds can break (a loose bound, 1e12 as "no bound", beside rows of size 1 made its answer
        # inexact), and rows of a typical size far above 1 are divided by a power of two near it (the median
        # |b|), u multiplied back.
        can_break = np.ones(soft.size, dtype=bool)
        if not self._indexed_clip and self._lower_vars.size and self._upper_vars.size:  # a full box
            lo, hi = self._lower_map @ x, self._upper_map @ x
            can_break = np.maximum(a_s * hi, a_s * lo).sum(axis=1) > b_s  # the row's largest value in the box
        lp_s, lp_b = a_s[can_break], b_s[can_break]
        typical = float(np.median(np.abs(np.r_[lp_b, b_h]))) if lp_b.size + b_h.size else 0.0
        k = max(math.frexp(typical)[1], 0) if math.isfinite(typical) else 0
        if self._highs is None:
            self._highs = highs()
        u = least_violation(lp_s, np.ldexp(lp_b, -k), a_h, np.ldexp(b_h, -k), n, self._highs)
        lam = np.zeros(data.A.shape[0])
        if u is None:  # HiGHS failed (e.g. bounds ~1e20 it cannot scale): the unconstrained optimum
            return np.linalg.solve(data.H, -data.f), lam, False, (), False
        u = self._clip(np.ldexp(u, k), x)  # the LP meets the hard bounds to its tolerance only
        if rows_hold(data, self.kept, u):
            return (*self._finish(data, u), True)
        violation = np.maximum(a_s @ u - b_s, 0.0)
        v_star = float(violation.sum())
        # the cuts hold to TOL relative to their right-hand sides V* + sum(b_S): the same scale here
        tol = TOL * (1.0 + v_star + float(np.abs(lp_b).sum()))  # over the rows that can break
        # Every cut is tight at the answer, so the working set is degenerate and the active-set method can
        # cycle. If it does, the cuts are solved again with distinct slacks within the tolerance, which break
        # the ties (a perturbation of b, Wolfe 1963), at the price of an answer exact to the tolerance only.
        start = u
        for spread in (0.0, tol / (2 * MAX_CUTS)):
            u, lam_all, ok = self._cuts(data, a_s, b_s, a_h, b_h, start, v_star, tol, spread)
            if ok:
                break
        lam[hard] = lam_all[: hard.size]
        return u, lam, ok, (), False

    @staticmethod
    def _cuts(data: QPData, a_s: np.ndarray, b_s: np.ndarray, a_h: np.ndarray, b_h: np.ndarray, start: np.ndarray,
              v_star: float, tol: float, spread: float) -> tuple[np.ndarray, np.ndarray, bool]:
        """The least cost among the inputs of total violation ``V*`` by cutting planes (module docstring):
        ``(u, multipliers of the rows and cuts, settled)``; cut ``j`` gets ``j * spread`` more slack."""
        cut_a: list[np.ndarray] = []
        cut_b: list[float] = []
        seen: set[bytes] = set()
        u = start
        for _ in range(MAX_CUTS):
            u, lam_all, solved = primal_active_set(data.H, data.f, np.vstack([a_h, *cut_a]) if cut_a else a_h,
                                                   np.concatenate([b_h, cut_b]), start)
            viol = a_s @ u - b_s
            broken = viol > 0.0
            key = np.packbits(broken).tobytes()
            if solved and float(viol[broken].sum()) <= v_star + tol:
                return u, lam_all, True
            if not solved or key in seen:  # no progress: report a failure rather than a wrong answer
                break
            seen.add(key)
            cut_a.append(a_s[broken].sum(axis=0))
            cut_b.append(v_star + float(b_s[broken].sum()) + spread * (len(cut_b) + 1))
        return u, lam_all, False

    def _independent(self, rows: tuple[int, ...]) -> tuple[int, ...]:
        """A linearly independent subset of ``rows`` (greedy, in order)."""
        out: list[int] = []
        for r in rows:
            if np.linalg.matrix_rank(self.qp.A[[*out, r]]) == len(out) + 1:
                out.append(r)
        return tuple(out)


def solve_qp(H: np.ndarray, f: np.ndarray, A: np.ndarray, b: np.ndarray, hard: tuple[int, ...] = ()) -> QPResult:
    """Solve one QP ``min 1/2 u'Hu + f'u  s.t.  A u <= b`` exactly (a convenience for single instances).

    ``hard`` rows must hold; the others are soft (see the module docstring).
    """
    try:
        f = np.atleast_1d(np.asarray(f, dtype=float))
        b = np.atleast_1d(np.asarray(b, dtype=float))
        h = np.asarray(H, dtype=float)
        a = np.asarray(A, dtype=float).reshape(-1, f.size)
    except (TypeError, ValueError) as exc:
        raise ParameterTypeError(f"H, f, A, b must be real arrays of matching sizes: {exc}") from None
    n = f.size
    if h.shape != (n, n):
        raise ParameterError(f"H has shape {h.shape}, must be ({n}, {n}) for f of length {n}")
    if a.shape[0] != b.size:
        raise ParameterError(f"A has {a.shape[0]} rows but b has {b.size} values")
    if not (np.all(np.isfinite(h)) and np.all(np.isfinite(f)) and np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ParameterError("H, f, A and b must be finite")
    if not np.allclose(h, h.T, rtol=1e-12, atol=1e-12 * max(1.0, float(np.abs(h).max()))) or \
            np.linalg.eigvalsh((h + h.T) / 2).min() <= 0.0:
        raise ParameterError("H must be symmetric positive definite")
    rows = []
    for i in hard if isinstance(hard, tuple | list) else (hard,):
        if isinstance(i, bool) or not isinstance(i, int | np.integer) or not 0 <= i < b.size:
            raise ParameterError(f"hard ({hard!r}) must hold row indices in 0..{b.size - 1}")
        rows.append(int(i))
    qp = ParametricQP(H=h, A=a, F_q=f[:, None], B_q=b[:, None], hard=tuple(rows))
    return ExactSolver(qp).solve(np.ones(1))


# -- the family interface (the same in every backend module; see gmt_mpc.qp.registry) ------------------
def installed() -> tuple[str, ...]:
    """``("",)``: the exact solver is always here (a one-solver family named ``exact``)."""
    return ("",)


def known() -> tuple[str, ...]:
    """The solvers of this family."""
    return ("",)


def make(solver: str, qp: ParametricQP, settings: Mapping[str, Any] | None) -> ExactSolver:
    """The exact solver for ``qp``; it takes no settings."""
    if settings:
        raise SolverError(f"solver 'exact' takes no settings (got {dict(settings)})")
    return ExactSolver(qp)
