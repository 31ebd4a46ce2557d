"""QP data and the result record shared by every backend.

The constrained problem of eq. (50) is written in the form

    minimise 1/2 E^T H E + f^T E   subject to   A E <= b,

with ``f = F_q x`` and ``b = B_q x`` linear in a parameter vector ``x`` (for the MPC, ``x = [e(k)`` and the
bounds ``]``). ``H`` and ``A`` do not depend on the parameter, which lets a backend set up once and solve many
times. Rows are *soft* (output bounds, eq. 50's ``Y_min <= Y <= Y_max``) or *hard* (input bounds,
``E_min <= E <= E_max``): when no input meets every row, the answer minimises the total violation of the
soft rows inside the hard ones, then the cost (see :class:`QPResult`, status ``"softened"``).
"""

from __future__ import annotations

import enum
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ParameterError


class QPStatus(enum.StrEnum):
    """What happened to one QP: the one vocabulary of results, logs and summaries.

    The first four are outcomes of a solve; the last three are what the closed loop's fallback policy
    records when it replaced a backend's answer by the exact solver's (:mod:`gmt_mpc.qp.policy`).
    ``code`` is the integer stored in numeric logs.
    """

    NONE = "none"  #: no QP was needed (the closed form met every bound)
    OPTIMAL = "optimal"  #: solved, every row holds
    SOFTENED = "softened"  #: no input meets the soft rows: least total violation, then least cost
    FAILED = "failed"  #: the backend reported a failure
    RAISED = "raised"  #: the backend raised; replaced by exact
    INVALID = "invalid"  #: the backend's answer failed validation; replaced by exact
    LATE = "late"  #: the backend missed the deadline; replaced by exact

    @property
    def code(self) -> int:
        """Position in the enum, the value stored in numeric logs."""
        return _CODES[self]


_CODES = {s: i for i, s in enumerate(QPStatus)}

#: Rows of ``A`` whose largest entry is below this (relative to ``max |A|``) have no input in them.
ZERO_ROW_TOL = 1e-12


@dataclass(frozen=True)
class QPData:
    """One QP instance: minimise ``1/2 u'Hu + f'u`` subject to ``A u <= b``."""

    H: np.ndarray
    f: np.ndarray
    A: np.ndarray
    b: np.ndarray
    hard: tuple[int, ...] = ()


@dataclass(frozen=True)
class ParametricQP:
    """A family of QPs with fixed ``H``, ``A`` and ``f = F_q x``, ``b = B_q x``.

    Parameters
    ----------
    H, A, F_q, B_q : numpy.ndarray
        ``(n, n)``, ``(m, n)``, ``(n, p)``, ``(m, p)`` for ``n`` inputs, ``m`` rows, ``p`` parameters.
    hard : tuple of int
        Rows that must hold (input bounds); every other row is soft (output bounds). Default: none.
    shift : tuple of int
        For a receding horizon: the row that each row becomes at the next step (the same bound one step
        earlier; -1 for a first step), a warm-start guess of the next active set. Default: none.

    Attributes
    ----------
    dropped : tuple of int
        Rows of ``A`` with no input in them (all entries ~0). They cannot be changed by the input, so
        backends leave them out; a violated one is reported as slack (see :class:`QPResult`).
    bounds : tuple of (int, int, float)
        ``(row, variable, sign)`` for each row that is a simple bound ``sign * E[variable] <= b[row]``
        (one nonzero entry, of magnitude 1), for backends that take bounds as bounds.
    """

    H: np.ndarray
    A: np.ndarray
    F_q: np.ndarray
    B_q: np.ndarray
    hard: tuple[int, ...] = ()
    shift: tuple[int, ...] = ()
    dropped: tuple[int, ...] = field(init=False)
    bounds: tuple[tuple[int, int, float], ...] = field(init=False)

    def __post_init__(self) -> None:
        for name in ("H", "A", "F_q", "B_q"):
            try:
                object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))
            except (TypeError, ValueError):
                raise ParameterError(f"{name} must be an array of real numbers") from None
        for name in ("H", "A", "F_q", "B_q"):
            if getattr(self, name).ndim != 2:
                raise ParameterError(f"{name} must be a matrix (its ndim is {getattr(self, name).ndim}; a "
                                     "parameter of one entry is a matrix of one column)")
        n, m, p = self.H.shape[0], self.A.shape[0], self.F_q.shape[1]
        for name, arr, shape in (("H", self.H, (n, n)), ("A", self.A, (m, n)), ("F_q", self.F_q, (n, p)),
                                 ("B_q", self.B_q, (m, p))):
            if arr.shape != shape:
                raise ParameterError(f"{name} has shape {arr.shape}, must be {shape} for H {self.H.shape}, "
                                     f"A {self.A.shape}, F_q {self.F_q.shape}")
            if not np.all(np.isfinite(arr)):
                raise ParameterError(f"{name} must be finite (it holds NaN or infinity)")
        for name, rows, low in (("hard", self.hard, 0), ("shift", self.shift, -1)):
            if any(isinstance(r, bool) or not isinstance(r, int | np.integer) or not low <= r < m for r in rows):
                raise ParameterError(f"{name} ({rows!r}) must hold row indices in {low}..{m - 1}")
        if self.shift and len(self.shift) != m:
            raise ParameterError(f"shift must give one row in -1..{m - 1} for each of the {m} rows")
        scale = max(float(np.max(np.abs(self.A), initial=0.0)), 1.0)
        zero = np.max(np.abs(self.A), axis=1, initial=0.0) <= ZERO_ROW_TOL * scale
        if any(zero[i] for i in self.hard):
            raise ParameterError(f"hard rows {[i for i in self.hard if zero[i]]} hold no input: a hard row must "
                                 "hold at least one (a bound on the parameter alone is not a constraint on u)")
        object.__setattr__(self, "dropped", tuple(int(i) for i in np.flatnonzero(zero)))
        simple = []
        for i, row in enumerate(self.A):
            nz = np.flatnonzero(row)
            if nz.size == 1 and abs(row[nz[0]]) == 1.0:
                simple.append((i, int(nz[0]), float(row[nz[0]])))
        object.__setattr__(self, "bounds", tuple(simple))

    def simple_bounds(self, rows: Iterable[int]) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
        """The simple bounds among ``rows``: ``(lower, upper)``, lists of ``(row, variable)`` for the rows
        ``-E[variable] <= b[row]`` and ``E[variable] <= b[row]`` (in row order)."""
        among = set(rows)
        lower = [(r, j) for r, j, sign in self.bounds if r in among and sign < 0]
        upper = [(r, j) for r, j, sign in self.bounds if r in among and sign > 0]
        return lower, upper

    @property
    def soft(self) -> tuple[int, ...]:
        """Rows that may be violated when nothing else is possible (output bounds)."""
        return tuple(i for i in range(self.A.shape[0]) if i not in self.hard)

    @property
    def kept(self) -> tuple[int, ...]:
        """Rows that hold at least one input."""
        return tuple(i for i in range(self.A.shape[0]) if i not in self.dropped)

    def instance(self, x: np.ndarray) -> QPData:
        """The QP for parameter ``x``. A parameter beyond the float range gives infinite data, silently: the
        solvers answer it with their overflow record."""
        with np.errstate(over="ignore", invalid="ignore"):
            return QPData(self.H, self.F_q @ x, self.A, self.B_q @ x, self.hard)


@dataclass(frozen=True)
class QPResult:
    """What a backend returns (one record for every backend).

    Attributes
    ----------
    u : numpy.ndarray
        The input sequence ``E`` (length N).
    status : QPStatus
        A ``str`` enum: ``"optimal"``: solved and every row holds. ``"softened"``: no input inside the hard
        rows meets every soft row; ``u`` minimises the total violation ``sum max(0, A_i u - b_i)`` of the
        soft rows (an exact L1 penalty), then the cost, over the hard rows. Rows with no input in them
        (dropped) count in that total, and since their violation does not depend on ``u`` they change
        nothing else. ``"failed"``: the backend reported a failure.
    slack : float
        Largest violation ``max(A u - b)`` over the soft rows (dropped ones included), 0 when optimal.
    active : tuple of int
        Rows of ``A`` that hold with equality at ``u`` with a positive multiplier (the optimum's active
        set). Empty when the exact solver's soft phase answered by cutting planes: its last working set is
        of cuts (sums of the broken soft rows, module :mod:`gmt_mpc.qp.exact`), not of rows.
    multipliers : numpy.ndarray or None
        Lagrange multipliers, one per row of ``A`` (0 for inactive and dropped rows); None when the
        backend gives none.
    solver : str
        Name of the backend (or ``"closed-form"`` for eq. (51)).
    dropped : tuple of int
        Rows left out because no input enters them.
    iterations : int or None
        The backend's iteration count, when it reports one.
    message : str
        The backend's own status text.
    max_violation, primal_residual, kkt_residual : float or None
        Filled in by :func:`validate`: the worst violation of the kept rows, its 2-norm, and the relative
        KKT residual (stationarity, dual feasibility, complementarity).
    validated : bool or None
        Filled in by :func:`validate`: whether the answer passed the checks (None: not checked).
    """

    u: np.ndarray
    status: QPStatus
    slack: float
    active: tuple[int, ...]
    multipliers: np.ndarray | None
    solver: str
    dropped: tuple[int, ...] = ()
    iterations: int | None = None
    message: str = ""
    max_violation: float | None = None
    primal_residual: float | None = None
    kkt_residual: float | None = None
    validated: bool | None = None

    def residuals(self, qp: QPData) -> dict[str, float]:
        """KKT residuals of ``u`` and ``multipliers`` for ``qp``, over the rows that were not dropped.

        Without multipliers from the backend, they are estimated by non-negative least squares on the rows
        that are active at ``u``.

        Returns
        -------
        dict
            ``stationarity`` (max abs of ``H u + f + A' lambda``), ``primal`` (max violation of
            ``A u <= b``, 0 if none), ``dual`` (most negative multiplier, as a positive number) and
            ``complementarity`` (max abs of ``lambda_i (A u - b)_i``).
        """
        keep = np.ones(qp.A.shape[0], dtype=bool)
        keep[list(self.dropped)] = False
        a, b = qp.A[keep], qp.b[keep]
        g = a @ self.u - b
        grad = qp.H @ self.u + qp.f
        lam = _estimate_multipliers(a, g, grad, b) if self.multipliers is None else self.multipliers[keep]
        return {
            "stationarity": float(np.max(np.abs(grad + a.T @ lam), initial=0.0)),
            "primal": float(max(np.max(g, initial=0.0), 0.0)),
            "dual": float(max(-np.min(lam, initial=0.0), 0.0)),
            "complementarity": float(np.max(np.abs(lam * g), initial=0.0)),
        }


def _estimate_multipliers(a: np.ndarray, g: np.ndarray, grad: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Multipliers >= 0 of the rows active at u that best cancel the gradient (scipy's NNLS)."""
    from scipy.optimize import nnls

    lam = np.zeros(a.shape[0])
    act = np.flatnonzero(g >= -1e-7 * (1.0 + np.abs(b)))
    if act.size:
        lam[act] = nnls(a[act].T, -grad)[0]
    return lam


#: Default tolerance of :func:`validate` (the benchmark's success threshold).
VALIDATION_TOL = 1e-6


def validate(result: QPResult, qp: QPData, tol: float = VALIDATION_TOL) -> QPResult:
    """Check an answer against the QP: constraint violation and KKT conditions, both relative to ``tol``.

    An answer passes when its status is not ``"failed"``, ``u`` is finite, the kept rows hold to
    ``tol (1 + |b|)`` and the KKT residual, relative to ``1 + |f| + |H u|``, is below ``tol``. Backends'
    own statuses are not trusted: a "solved" that breaks these checks fails. The residuals are filled in
    for a "failed" answer too, to tell a false alarm from a real failure. A ``"softened"`` answer breaks
    soft rows on purpose; it passes when ``u`` is finite and the hard rows hold (its optimality is that of
    a lexicographic problem, checked by the exact solver's tests, not by the KKT conditions of this QP).
    """
    if np.shape(result.u) != (qp.H.shape[0],) or not np.all(np.isfinite(result.u)):
        return replace(result, validated=False)  # a u of the wrong length or with NaN cannot be used
    if result.status == QPStatus.SOFTENED:
        hard = list(qp.hard)
        worst = float(np.max(qp.A[hard] @ result.u - qp.b[hard], initial=0.0))
        b_scale = 1.0 + float(np.max(np.abs(qp.b[hard]), initial=0.0))
        return replace(result, max_violation=max(worst, 0.0), validated=bool(worst <= tol * b_scale))
    keep = np.ones(qp.A.shape[0], dtype=bool)
    keep[list(result.dropped)] = False
    viol = np.maximum(qp.A[keep] @ result.u - qp.b[keep], 0.0)
    res = result.residuals(qp)
    scale = 1.0 + float(np.max(np.abs(qp.f), initial=0.0)) + float(np.max(np.abs(qp.H @ result.u), initial=0.0))
    kkt = max(res["stationarity"], res["dual"], res["complementarity"]) / scale
    b_scale = 1.0 + float(np.max(np.abs(qp.b[keep]), initial=0.0))
    worst = float(np.max(viol, initial=0.0))
    ok = result.status != "failed" and worst <= tol * b_scale and kkt <= tol
    return replace(result, max_violation=worst, primal_residual=float(np.linalg.norm(viol)), kkt_residual=kkt,
                   validated=bool(ok))
