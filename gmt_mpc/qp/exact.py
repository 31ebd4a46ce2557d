"""The built-in exact solver for the fallback QP of eq. (50).

Two exact methods, both ending in a solve of the equality-constrained KKT system of the optimal active set:

* **Enumeration** (explicit MPC). For every candidate active set ``S`` (linearly independent rows, at most
  ``n`` of them) the KKT system gives ``u`` and the multipliers as linear maps of the parameter ``x``;
  they are precomputed. Online, one matrix product evaluates the multipliers of ``S`` and the slacks of
  the other rows for every candidate at once, and the candidate whose worst value is largest is taken:
  for a strictly convex QP exactly one ``u`` satisfies all the KKT conditions, so the candidate with no
  negative value is the optimum. Used while the number of candidates is small (``P = 3, N = 2``: 4 or 7).
* **LDP / NNLS** (Lawson & Hanson, *Solving Least Squares Problems*, ch. 23), for large horizons: the QP
  is turned into a least-distance problem solved by ``scipy.optimize.nnls``; the active set it finds is
  then re-solved exactly, and checked; a guess that fails the KKT check is finished by a primal active-set
  method (Nocedal & Wright, *Numerical Optimization*, alg. 16.3).

When no input inside the hard rows (input bounds) meets every soft row (output bounds), the answer is
the lexicographic one (status ``"softened"``): first the least total violation ``V*`` of the soft rows, a
linear program (``scipy.optimize.linprog``, HiGHS), then the least cost among the inputs whose violation
is ``V*``. That set is ``{E in the hard rows: sum_i max(0, A_i E - b_i) <= V*}``, the intersection of the
half-spaces ``sum_{i in S} (A_i E - b_i) <= V*`` over every subset ``S`` of the soft rows; the solver adds
the one violated at the current answer (a cutting plane) and re-solves exactly until none is, which takes
at most one round per distinct ``S`` (capped at :data:`MAX_CUTS`; past it the status is ``"failed"``).

Rows with no input in them (``C B = 0`` under Euler) are left out and reported; see
:class:`~gmt_mpc.qp.problem.QPResult`.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from itertools import combinations
from math import comb
from typing import Any

import numpy as np
from scipy.linalg import solve_triangular
from scipy.optimize import nnls

from ..errors import ParameterError, ParameterTypeError, SolverError
from .kernels import TOL, kkt_holds, kkt_maps, least_violation, primal_active_set, rows_hold
from .problem import ParametricQP, QPData, QPResult, QPStatus

#: Above this many candidate active sets the solver uses the LDP/NNLS method.
MAX_CANDIDATES = 4096


#: Most cutting planes of the soft phase; an answer not settled by then is reported as failed.
MAX_CUTS = 500


class ExactSolver:
    """Exact solution of a :class:`ParametricQP` (the default ``"exact"`` backend).

    Parameters
    ----------
    qp : ParametricQP
        ``H`` must be symmetric positive definite.
    """

    name = "exact"

    def __init__(self, qp: ParametricQP) -> None:
        t0 = time.perf_counter()
        self.qp = qp
        self.kept = np.array(qp.kept, dtype=int)
        self.dropped = np.array(qp.dropped, dtype=int)
        self._chol = np.linalg.cholesky(qp.H)  # lower, H = L L'
        n, k = qp.H.shape[0], self.kept.size
        self.n_candidates = sum(comb(k, j) for j in range(min(n, k) + 1))
        self._dropped_violation = -qp.B_q[self.dropped]  # A_j = 0, so A_j u - b_j = -B_q,j x
        hard = set(qp.hard)
        self._soft = np.array(qp.soft, dtype=int)
        self._soft_kept = np.array([i for i in qp.kept if i not in hard], dtype=int)
        # Hard simple bounds, for clipping an answer into them exactly: u[var] <= B_q[row] x (upper), or >=
        # -B_q[row] x (lower).
        upper = [(r, j) for r, j, sign in qp.bounds if r in hard and sign > 0]
        lower = [(r, j) for r, j, sign in qp.bounds if r in hard and sign < 0]
        self._upper_vars = np.array([j for _, j in upper], dtype=int)
        self._upper_map = qp.B_q[[r for r, _ in upper]]
        self._lower_vars = np.array([j for _, j in lower], dtype=int)
        self._lower_map = -qp.B_q[[r for r, _ in lower]]
        self.method = "enumeration" if self.n_candidates <= MAX_CANDIDATES else "nnls"
        if self.method == "enumeration":
            self._build_enumeration()
        self.build_s = time.perf_counter() - t0

    # -- enumeration ------------------------------------------------------------------------------------
    def _build_enumeration(self) -> None:
        qp, kept = self.qp, self.kept
        n = qp.H.shape[0]
        sets, u_maps, lam_maps, checks, scales = [], [], [], [], []
        for size in range(min(n, kept.size) + 1):
            for s in combinations(kept.tolist(), size):
                a_s = qp.A[list(s)]
                if size and np.linalg.matrix_rank(a_s) < size:
                    continue
                u_map, lam_map = kkt_maps(qp.H, a_s, qp.F_q, qp.B_q[list(s)])
                rest = [j for j in kept.tolist() if j not in s]
                slack_map = qp.B_q[rest] - qp.A[rest] @ u_map  # b_j - A_j u >= 0
                check = np.vstack([lam_map, slack_map])
                sets.append(s)
                u_maps.append(u_map)
                lam_maps.append(lam_map)
                checks.append(check)
                scales.append(1.0 / np.maximum(np.abs(check).sum(axis=1), 1e-300))
        self._sets = sets
        self._u_maps = np.array(u_maps)  # (n_cand, n, nx)
        self._lam_maps = lam_maps
        self._set_rows = [np.array(s, dtype=int) for s in sets]
        self._nk = kept.size
        # Scale each check row so that candidates compare on the same footing.
        self._checks = (np.vstack(checks) * np.concatenate(scales)[:, None]) if kept.size else None
        self._ncand = len(sets)

    def _pick(self, x: np.ndarray) -> tuple[int, float]:
        """Index of the optimal candidate and its worst (scaled) check value."""
        if self._checks is None:
            return 0, 0.0
        worst = (self._checks @ x).reshape(self._ncand, self._nk).min(axis=1)
        i = int(worst.argmax())
        return i, float(worst[i])

    def solve_u(self, x: np.ndarray) -> np.ndarray:
        """Only the optimal input sequence for parameter ``x`` (the fast path of the closed loop)."""
        if self.method == "enumeration":
            i, worst = self._pick(x)
            if worst >= -TOL:
                return self._u_maps[i] @ x
        return self.solve(x).u

    # -- nnls -------------------------------------------------------------------------------------------
    def _active_set_nnls(self, data: QPData) -> tuple[int, ...] | None:
        """Active set of the kept rows by LDP -> NNLS; ``None`` if the kept rows are infeasible."""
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
            violation of a soft row.
        """
        qp = self.qp
        x = np.asarray(x, dtype=float)
        lam = np.zeros(qp.A.shape[0])
        ok = True
        if self.method == "enumeration":
            i, worst = self._pick(x)
            if worst >= -TOL:  # every kept row holds: this candidate is the optimum (the fast path)
                lam[self._set_rows[i]] = self._lam_maps[i] @ x
                return self._result(self._clip(self._u_maps[i] @ x, x), x, lam, self._sets[i], True, True, None)
            data = qp.instance(x)
            u, lam, ok = self._soften(data, x)
            return self._result(self._clip(u, x), x, lam, (), False, ok, data)
        data = qp.instance(x)
        found = self._active_set_nnls(data)
        active = found or ()
        # Re-solve the KKT system of the active set found (exact to rounding), then check it: LDP's
        # infeasibility test misses nearly inconsistent rows, and its active set may be a guess.
        rows = list(active)
        u_col, lam_s = kkt_maps(qp.H, qp.A[rows], data.f[:, None], data.b[rows, None])
        u = u_col[:, 0]
        lam[rows] = lam_s[:, 0]
        feasible = found is not None and kkt_holds(data, self.kept, u, lam)
        if found is not None and not feasible and rows_hold(data, self.kept, u):
            u, lam_k, ok = primal_active_set(data.H, data.f, data.A[self.kept], data.b[self.kept], u)
            lam[:] = 0.0
            lam[self.kept] = lam_k
            active, feasible = tuple(int(r) for r in self.kept[lam_k > 0]), True
        if not feasible:  # a kept row that the answer breaks: the soft phase finds the least violation
            u, lam, ok = self._soften(data, x)
            active = ()
        return self._result(self._clip(u, x), x, lam, active, feasible, ok, data)

    def _result(self, u: np.ndarray, x: np.ndarray, lam: np.ndarray, active: tuple[int, ...], feasible: bool,
                ok: bool, data: QPData | None) -> QPResult:
        """The record: ``feasible`` says the kept rows were found to hold (else the soft phase answered)."""
        qp = self.qp
        # Rows with no input: their violation is -b_j, whatever u is.
        dropped = float(np.max(self._dropped_violation @ x, initial=0.0)) if self.dropped.size else 0.0
        slack = dropped
        if not feasible:
            data = data or qp.instance(x)
            soft_kept = self._soft_kept
            g = data.A[soft_kept] @ u - data.b[soft_kept]
            scale = 1.0 + float(np.max(np.abs(data.b[soft_kept]), initial=0.0))
            kept_slack = float(np.max(g, initial=0.0))
            feasible = kept_slack <= TOL * scale
            slack = max(slack, kept_slack)
        if not ok:
            status = QPStatus.FAILED
        elif feasible and dropped <= 0.0:
            status, slack = QPStatus.OPTIMAL, 0.0
        else:
            status = QPStatus.SOFTENED
        return QPResult(u=u, status=status, slack=max(slack, 0.0), active=tuple(active), multipliers=lam,
                        solver=self.name, dropped=qp.dropped, message=self.method)

    def _clip(self, u: np.ndarray, x: np.ndarray) -> np.ndarray:
        """``u`` inside the hard simple bounds exactly (an answer may miss them by rounding)."""
        if self._upper_vars.size:
            u[self._upper_vars] = np.minimum(u[self._upper_vars], self._upper_map @ x)
        if self._lower_vars.size:
            u[self._lower_vars] = np.maximum(u[self._lower_vars], self._lower_map @ x)
        return u

    # -- soft rows --------------------------------------------------------------------------------------
    def _soften(self, data: QPData, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """The lexicographic answer when the kept rows cannot all hold: ``(u, multipliers, ok)``.

        ``multipliers`` are those of the hard rows in the last cutting-plane QP (0 for soft rows). The caller
        clips ``u`` into the hard bounds.
        """
        n = data.H.shape[0]
        hard = np.array(data.hard, dtype=int)
        soft = self._soft_kept
        a_s, b_s, a_h, b_h = data.A[soft], data.b[soft], data.A[hard], data.b[hard]
        u = least_violation(a_s, b_s, a_h, b_h, n)
        lam = np.zeros(data.A.shape[0])
        if u is None:  # HiGHS failed (e.g. bounds ~1e20 it cannot scale): the unconstrained optimum
            return np.linalg.solve(data.H, -data.f), lam, False
        u = self._clip(u, x)  # the LP meets the hard bounds to its tolerance; the active set needs them exactly
        violation = np.maximum(a_s @ u - b_s, 0.0)
        v_star = float(violation.sum())
        start = u
        cut_a: list[np.ndarray] = []
        cut_b: list[float] = []
        seen: set[bytes] = set()
        ok = False
        # the cuts hold to TOL relative to their right-hand sides V* + sum(b_S): the same scale here
        tol = TOL * (1.0 + v_star + float(np.abs(b_s).sum()))
        for _ in range(MAX_CUTS):
            u, lam_all, solved = primal_active_set(data.H, data.f, np.vstack([a_h, *cut_a]) if cut_a else a_h,
                                                   np.concatenate([b_h, cut_b]), start)
            viol = a_s @ u - b_s
            broken = viol > 0.0
            key = np.packbits(broken).tobytes()
            if solved and float(viol[broken].sum()) <= v_star + tol:
                ok = True
                break
            if not solved or key in seen:  # no progress: report a failure rather than a wrong answer
                break
            seen.add(key)
            cut_a.append(a_s[broken].sum(axis=0))
            cut_b.append(v_star + float(b_s[broken].sum()))
        lam[hard] = lam_all[: hard.size]
        return u, lam, ok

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
