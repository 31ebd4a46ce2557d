"""Linear MPC of one error loop: prediction, closed form (eq. 51) and the constrained fallback (eq. 50).

Cost (eq. 49), with ``Y`` the stacked predicted error states ``e(k+1|k) ... e(k+P|k)`` and ``E`` the
stacked relative accelerations ``e_a(k) ... e_a(k+N-1)``:

    J = Y' Qbar Y + E' Rbar E,   Qbar = blockdiag(Q, ..., Q),   Rbar = diag(R).

``Q`` weighs the full error state ``[e, de/dt, int e]`` at each prediction step; that is the only reading of
Table 2 (Q is 3x3 for P = 1 and P = 3 alike) in which the integral state enters the cost.

Horizons are given in steps (``int``) or in seconds as a string with an ``s`` suffix (``"3s"``), converted
with the model's ``Ts``; the seconds must be a whole number of steps.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from itertools import compress
from typing import Any

import numpy as np

from . import _validate as v
from ._validate import horizon_steps
from .choices import RULES
from .errors import ParameterError, ParameterTypeError
from .models.error_dynamics import POSITION, ErrorModel, check_horizons
from .qp import ExactSolver, ParametricQP, QPResult, QPStatus, make_backend
from .qp.policy import Fallback
from .qp.registry import Backend


def _weights(Q: object, R: object, N: int) -> tuple[np.ndarray, np.ndarray]:
    """Validated ``Q`` (3x3, symmetric, >= 0) and ``R`` (length N, > 0)."""
    try:
        q = np.asarray(Q, dtype=float)
        r = np.asarray(R, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ParameterTypeError(f"Q ({Q!r}) and R ({R!r}) must be numbers or arrays of numbers") from exc
    if q.shape == (3,):
        q = np.diag(q)
    if q.shape != (3, 3):
        raise ParameterError(f"Q has shape {q.shape}, must be 3 weights or a 3x3 matrix")
    if not np.all(np.isfinite(q)) or not np.allclose(q, q.T):
        raise ParameterError("Q must be finite and symmetric")
    if np.min(np.linalg.eigvalsh(q)) < -1e-12 * max(1.0, np.abs(q).max()):
        raise ParameterError(f"Q ({np.diag(q).tolist() if np.allclose(q, np.diag(np.diag(q))) else q.tolist()})"
                             " must be positive semidefinite (Q >= 0, eq. 49)")
    if r.size == 1:
        r = np.full(N, r[0])
    if r.size != N:
        raise ParameterError(f"R has length {r.size}, must be a scalar or have length N ({N})")
    if not np.all(np.isfinite(r)) or np.any(r <= 0.0):
        raise ParameterError(f"R ({r.tolist()}) must be > 0 (R > 0, eq. 49)")
    return q, r


class LinearMPC:
    """MPC of one error loop.

    Parameters
    ----------
    model : ErrorModel
        The discrete error model.
    P, N : int or str
        Prediction and control horizons, in steps or as ``"<seconds>s"``; ``P >= N >= 1``.
    Q : array_like
        Weights on ``[e, de/dt, int e]``: 3 numbers (a diagonal) or a 3x3 positive semidefinite matrix.
    R : float or array_like
        Input weight, a scalar or one per control step, > 0.

    Attributes
    ----------
    F, G : numpy.ndarray
        Prediction matrices of eq. (50), shapes (3P, 3) and (3P, N).
    H : numpy.ndarray
        ``G' Qbar G + Rbar`` (N, N).
    gain : numpy.ndarray
        ``-(G' Qbar G + Rbar)^-1 G' Qbar F`` (N, 3), eq. (51): ``E = gain @ e``.
    """

    def __init__(self, model: ErrorModel, P: int | str, N: int | str, Q: object, R: object) -> None:
        if not isinstance(model, ErrorModel):
            raise ParameterTypeError(f"model ({model!r}) must be an ErrorModel")
        self.model = model
        self.P, self.N = check_horizons(horizon_steps("P", P, model.Ts), horizon_steps("N", N, model.Ts))
        self.Q, self.R = _weights(Q, R, self.N)
        self.F, self.G = model.prediction(self.P, self.N)
        qbar = np.kron(np.eye(self.P), self.Q)
        self.H = self.G.T @ qbar @ self.G + np.diag(self.R)
        self._fq = self.G.T @ qbar @ self.F  # f = _fq @ e
        self.gain = -np.linalg.solve(self.H, self._fq)
        self._pos = np.arange(self.P) * model.nx + POSITION  # rows of Y that are positions
        self._qps: dict[Layout, ParametricQP] = {}
        self._loops: dict[tuple, ConstrainedMPC] = {}
        self._answers: dict[tuple, _Hot] = {}  # (bound types, solver) -> the hot path's answer

    # -- closed form --------------------------------------------------------------------------------
    def solve(self, e: object) -> np.ndarray:
        """Unconstrained optimum ``E = gain @ e``, eq. (51).

        Parameters
        ----------
        e : array_like, shape (3,)
            The error state ``[e, de/dt, int e]`` at time k.
        """
        return self.gain @ _state(e)

    @property
    def closed_loop_matrix(self) -> np.ndarray:
        """``A + B K`` with ``K`` the first row of the gain (receding horizon)."""
        return self.model.A + self.model.B @ self.gain[:1]

    @property
    def poles(self) -> np.ndarray:
        """Closed-loop poles of the receding-horizon controller on the discrete model."""
        return np.linalg.eigvals(self.closed_loop_matrix)

    def predict(self, e: object, E: object) -> np.ndarray:
        """Predicted error states ``e(k+1|k) ... e(k+P|k)`` as a (P, 3) array."""
        E = v.finite_vector("E", E, self.N)
        return (self.F @ _state(e) + self.G @ E).reshape(self.P, self.model.nx)

    # -- constrained (eq. 50) ------------------------------------------------------------------------
    def qp(self, layout: Layout) -> ParametricQP:
        """The QP of eq. (50) for a bound layout, built once and cached (see :class:`Layout`)."""
        if layout not in self._qps:
            self._qps[layout] = _constraint_qp(self, layout)
        return self._qps[layout]

    @property
    def constraint_qp(self) -> ParametricQP:
        """The QP with the lower output bound only (the §4.2 problem), parameter ``x = [e, lower]``."""
        return self.qp(Layout(lower=1))

    def backend(self, solver: str = "exact", settings: Mapping[str, Any] | None = None,
                layout: Layout | None = None) -> Backend:
        """The QP backend ``solver`` for a layout (default: lower bound only), built once and cached."""
        return self.constrained(layout or Layout(lower=1), solver, settings).backend

    def constrained(self, layout: Layout, solver: str = "exact", settings: Mapping[str, Any] | None = None,
                    rule: str = "horizon", deadline_s: float = math.inf) -> ConstrainedMPC:
        """The loop's eq. (50) for one bound layout with the §4.2 decision rule (cached)."""
        if not isinstance(solver, str):
            raise ParameterTypeError(f"solver ({solver!r}) must be a backend name (a string)")
        key = (layout, solver, tuple(sorted(settings.items())) if settings else (), rule, deadline_s)
        if key not in self._loops:
            self._loops[key] = ConstrainedMPC(self, layout, solver, settings, rule, deadline_s)
        return self._loops[key]

    def solve_constrained(self, e: object, lower: object = None, upper: object = None, u_min: object = None,
                          u_max: object = None, solver: str = "exact") -> QPResult:
        """Eq. (50): minimise eq. (49) subject to ``lower <= e(k+i|k)[position] <= upper`` (i = 1..P) and
        ``u_min <= E <= u_max``.

        Parameters
        ----------
        e : array_like, shape (3,)
            The error state ``[e, de/dt, int e]``.
        lower, upper : float or array_like of shape (P,), optional
            Output bounds (soft), e.g. ``lower = -epsilon`` for eq. (19). None: no bound.
        u_min, u_max : float or array_like of shape (N,), optional
            Input bounds (hard), relative accelerations. None: no bound.
        solver : str
            A backend name (:func:`gmt_mpc.qp.available`).

        Returns
        -------
        QPResult
            ``u`` is inside ``[u_min, u_max]``. ``status`` is ``"optimal"``, or ``"softened"`` when no input in
            the box meets the output bounds: then ``u`` minimises their total violation first, the cost
            second, and ``slack`` is the largest violation. Rows that no input enters (row 1 under Euler,
            since ``C B = 0``) are left out of the QP and count as violation. ``"failed"`` when the soft
            phase cannot settle: its linear program fails (bounds so large that HiGHS cannot scale them,
            ~1e20), or its cutting planes do not converge (none of a reviewer's 800 random instances, 98 %
            softened, at the four benchmark sizes, since the fix of the active-set method's stationarity
            test); ``u`` is then clipped into the box. An answer of another backend is
            validated and, if it fails, raises or is wrong, replaced by the exact solver's (``solver`` says
            who answered); its raw answer is ``mpc.constrained(layout, solver).backend.solve(x)``. This
            method never raises on an infeasible problem.
        """
        # The hot path, for bounds that are Python floats or None (a key met before). When they are the
        # last ones checked, the exact solver's previous set is tested at e as it is; else (or on a miss)
        # e a float64 array of shape (3,), everything finite and u_min <= u_max make the parameter here.
        # Anything else goes to the general path, which validates and says what is wrong.
        if type(e) is np.ndarray and type(solver) is str:
            hot = self._answers.get((type(lower), type(upper), type(u_min), type(u_max), solver))
            if hot is not None:
                bounds = (lower, upper, u_min, u_max)
                if tested := hot.last is not None and bounds == hot.bounds:  # floats or None: NaN is never equal
                    try:  # a NaN, an infinity or a wrong length is never a hit
                        found = hot.last(e, hot.tail)  # type: ignore[misc]
                    except TypeError:  # not a float64 vector: the compiled test has no signature for it
                        found, tested = None, False
                    if found is not None:
                        return found
                    if tested and e.shape == (3,):  # a miss at a float64 e: x from the kept tail, if e is finite
                        total = sum(e.tolist())
                        if total - total == 0.0:
                            return hot.answer(np.concatenate((e, hot.tail)), True)
                if e.dtype is _F64 and e.shape == (3,):
                    values = [*e.tolist(), *compress(bounds, hot.given)]
                    total = sum(values)
                    if total - total == 0.0 and (u_min is None or u_max is None or u_min <= u_max):  # type: ignore[operator]
                        x = np.array(values)
                        hot.bounds, hot.tail = bounds, x[3:]  # checked: the next call with them skips this
                        return hot.answer(x)
        layout, x = self._parameter(e, lower, upper, u_min, u_max)
        key = (type(lower), type(upper), type(u_min), type(u_max), solver)
        if type(solver) is str and set(key[:4]) <= _SCALAR and key not in self._answers:  # for the next call
            self._answers[key] = self._hot(tuple(k is float for k in key[:4]), solver)
        return self.constrained(layout, solver).policy.answer(x)

    def _hot(self, given: tuple[bool, ...], solver: str) -> _Hot:
        """The hot path's calls for bounds of the types ``given`` (float or None): the exact solver's own
        when nothing can replace its answer, else the fallback policy's."""
        policy = self.constrained(_layout(*map(int, given)), solver).policy
        if policy.answer == policy.backend.solve and isinstance(policy.backend, ExactSolver):
            return _Hot(given, policy.backend.solve_array, policy.backend.solve_last)
        return _Hot(given, policy.answer, None)

    def solve_with_fallback(self, e: object, lower: object = None, upper: object = None, u_min: object = None,
                            u_max: object = None, solver: str = "exact", rule: str = "horizon") -> QPResult:
        """The decision rule of §4.2: eq. (51) when it meets every bound, the QP of eq. (50) otherwise.

        Parameters
        ----------
        rule : {"horizon", "paper"}
            ``"horizon"`` (default): call the QP when the closed form breaks any bound over the horizon.
            ``"paper"``: as printed, only ``e(k+1|k)`` (and the first input) are checked. Under Euler
            ``e(k+1|k)`` does not depend on the input, so that QP is then always infeasible in its first row.

        Returns
        -------
        QPResult
            From the closed form (``solver == "closed-form"``, status ``"none"``) or from the QP.
        """
        layout, x = self._parameter(e, lower, upper, u_min, u_max)
        return self.constrained(layout, solver, rule=v.choice("rule", rule, RULES)).solve(x)

    def _parameter(self, e: object, lower: object, upper: object, u_min: object, u_max: object
                   ) -> tuple[Layout, np.ndarray]:
        """The layout and the QP parameter ``x = [e, bound values]``, validated."""
        layout, values = self.bounds(lower, upper, u_min, u_max)
        x = np.empty(3 + values.size)
        x[:3] = _state(e)
        x[3:] = values
        return layout, x

    def needs_qp(self, e: np.ndarray, lower: float, rule: str = "horizon") -> bool:
        """Whether the closed form breaks ``e(k+i|k)[position] > lower`` (§4.2, lower bound only)."""
        return self.constrained(Layout(lower=1), rule=rule).needs_qp(parameter(e, lower))

    def bounds(self, lower: object = None, upper: object = None, u_min: object = None, u_max: object = None
               ) -> tuple[Layout, np.ndarray]:
        """The layout and the stacked values of a set of bounds, validated (see :meth:`solve_constrained`)."""
        sizes: list[int] = []
        vals: list[float] = []
        for name, val, size in (("lower", lower, self.P), ("upper", upper, self.P), ("u_min", u_min, self.N),
                                ("u_max", u_max, self.N)):
            if val is None:
                sizes.append(0)
            elif type(val) is float or type(val) is int:  # the common case, without numpy
                sizes.append(1)
                vals.append(v.real(name, val))
            else:
                arr = _bound(name, val, size)
                sizes.append(arr.size)
                vals.extend(arr.tolist())
        if sizes[2] and sizes[3]:
            lo = vals[sum(sizes[:2]): sum(sizes[:3])]
            hi = vals[sum(sizes[:3]):]
            if any(a > b for a, b in zip(lo * (self.N if len(lo) == 1 else 1), hi * (self.N if len(hi) == 1 else 1),
                                         strict=True)):
                raise ParameterError(f"u_min ({lo}) must be <= u_max ({hi})")
        return _layout(*sizes), np.array(vals)

    def __repr__(self) -> str:
        return (f"LinearMPC({self.model!r}, P={self.P}, N={self.N}, Q={np.diag(self.Q).tolist()}, "
                f"R={self.R.tolist()})")


@dataclass(frozen=True)
class Layout:
    """Which bounds of eq. (50) a QP has, and how many values each takes.

    Each field is 0 (no bound), 1 (one value for every row) or the horizon (``P`` for the output bounds,
    ``N`` for the input bounds: one value per row). The QP's parameter is ``x = [e, lower, upper, u_min,
    u_max]`` with the values present, in that order; its rows are ``lower`` (P), ``upper`` (P), ``u_min``
    (N), ``u_max`` (N), the input rows hard.
    """

    lower: int = 0
    upper: int = 0
    u_min: int = 0
    u_max: int = 0


def parameter(e: np.ndarray, lower: float) -> np.ndarray:
    """The parameter ``[e, lower]`` of :attr:`LinearMPC.constraint_qp`."""
    x = np.empty(4)
    x[:3] = e
    x[3] = lower
    return x


@functools.cache
def _layout(*sizes: int) -> Layout:
    """One Layout object per shape (built once: the hot path hashes it)."""
    return Layout(*sizes)


_F64 = np.dtype(np.float64)
_SCALAR = frozenset({float, type(None)})


class _Hot:
    """The hot path of :meth:`LinearMPC.solve_constrained` for one type of each bound and one solver.

    ``answer(x)`` answers a parameter ``x = [e, values of the given bounds]`` formed and checked there;
    ``last(e, tail)``, the exact solver's :meth:`~gmt_mpc.qp.ExactSolver.solve_last` (None for other
    backends), answers without forming ``x`` when the previous call's set holds, with ``tail`` the values
    of ``bounds``, the last bounds checked. After its miss, ``answer`` is the exact solver's
    :meth:`~gmt_mpc.qp.ExactSolver.solve_array`, called with ``tested=True`` (the test is not repeated).
    """

    __slots__ = ("answer", "bounds", "given", "last", "tail")

    def __init__(self, given: tuple[bool, ...], answer: Callable[..., QPResult],
                 last: Callable[[np.ndarray, np.ndarray], QPResult | None] | None) -> None:
        self.given, self.answer, self.last = given, answer, last
        self.bounds: tuple[float | None, ...] | None = None
        self.tail = np.empty(0)


def _bound(name: str, value: object, size: int) -> np.ndarray:
    """A bound given as anything but None or a Python float/int: one value, or ``size`` values; finite."""
    if isinstance(value, bool) or (isinstance(value, list | tuple) and any(isinstance(b, bool) for b in value)) \
            or getattr(getattr(value, "dtype", None), "kind", "") == "b":
        raise ParameterTypeError(f"{name} ({value!r}) must be a number, {size} numbers or None")
    if np.ndim(value) == 0:
        try:
            number = float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError) as exc:
            raise ParameterTypeError(f"{name} ({value!r}) must be a number, {size} numbers or None") from exc
        return np.array([v.real(name, number)])  # its own error for NaN or an infinity
    return v.finite_vector(name, value, size)


def _constraint_qp(mpc: LinearMPC, layout: Layout) -> ParametricQP:
    """Rows ``A E <= B_q x`` of eq. (50) for ``layout``; ``f = F_q x``."""
    G_pos, F_pos = mpc.G[mpc._pos], mpc.F[mpc._pos]
    eye_n = np.eye(mpc.N)
    blocks = [  # (A rows, e -> b, sign of the bound's value in b, rows)
        ("lower", -G_pos, F_pos, -1.0, mpc.P), ("upper", G_pos, -F_pos, 1.0, mpc.P),
        ("u_min", -eye_n, np.zeros((mpc.N, 3)), -1.0, mpc.N), ("u_max", eye_n, np.zeros((mpc.N, 3)), 1.0, mpc.N),
    ]
    n_par = 3 + sum(getattr(layout, name) for name, *_ in blocks)
    a_rows, b_rows, hard, shift = [], [], [], []
    col, row = 3, 0
    for name, a, b_e, sign, rows in blocks:
        size = getattr(layout, name)
        if not size:
            continue
        b = np.zeros((rows, n_par))
        b[:, :3] = b_e
        b[:, col:col + size] = sign * (np.ones((rows, 1)) if size == 1 else np.eye(rows))
        if name.startswith("u_"):  # input bounds are hard
            hard.extend(range(row, row + rows))
        a_rows.append(a)
        b_rows.append(b)
        shift.extend([-1, *range(row, row + rows - 1)])  # step i's row becomes step i - 1's next time
        col, row = col + size, row + rows
    f_q = np.hstack([mpc._fq, np.zeros((mpc.N, n_par - 3))])
    a_all = np.vstack(a_rows) if a_rows else np.zeros((0, mpc.N))
    b_all = np.vstack(b_rows) if b_rows else np.zeros((0, n_par))
    return ParametricQP(H=mpc.H, A=a_all, F_q=f_q, B_q=b_all, hard=tuple(hard), shift=tuple(shift))


class ConstrainedMPC:
    """One loop's eq. (50) for a fixed bound layout: the §4.2 decision rule and the QP's fallback policy.

    Parameters
    ----------
    mpc : LinearMPC
    layout : Layout
    solver : str
        The backend; its answers are validated and, when they fail, replaced by the exact solver's
        (:class:`~gmt_mpc.qp.policy.Fallback`).
    settings : mapping, optional
        The backend's own options.
    rule : {"horizon", "paper"}
        See :meth:`LinearMPC.solve_with_fallback`.
    deadline_s : float
        An answer later than this counts as late and is replaced.
    """

    def __init__(self, mpc: LinearMPC, layout: Layout, solver: str = "exact",
                 settings: Mapping[str, Any] | None = None, rule: str = "horizon",
                 deadline_s: float = math.inf) -> None:
        self.mpc = mpc
        self.layout = layout
        self.qp = mpc.qp(layout)
        self.exact = ExactSolver(self.qp)
        self.backend = self.exact if solver == "exact" and not settings else make_backend(solver, self.qp, settings)
        self.policy = Fallback(self.qp, self.backend, self.exact, deadline_s * 1e6)
        # Closed form: E = K x with K = [gain, 0]; it meets row i iff (A K - B_q)_i x < 0.
        k = np.hstack([mpc.gain, np.zeros((mpc.N, self.qp.F_q.shape[1] - 3))])
        check = self.qp.A @ k - self.qp.B_q
        if rule == "paper":  # e(k+1|k) and the first input only
            first = [i for i, row in enumerate(_row_steps(mpc, layout)) if row == 0]
            check = check[first]
        self._check = check
        self._k = k

    def solve(self, x: np.ndarray) -> QPResult:
        """The closed form if it meets every checked bound, else the QP (through the fallback policy)."""
        if not self.needs_qp(x):
            return QPResult(u=self._k @ x, status=QPStatus.NONE, slack=0.0, active=(),
                            multipliers=np.zeros(self.qp.A.shape[0]), solver="closed-form",
                            dropped=self.qp.dropped)
        return self.policy.answer(x)

    def needs_qp(self, x: np.ndarray) -> bool:
        """Whether the closed form (eq. 51) breaks a checked bound for parameter ``x`` (§4.2)."""
        return bool(self._check.shape[0]) and float(np.max(self._check @ x)) >= 0.0

    def first_move(self, x: np.ndarray) -> tuple[float, QPStatus, float, float]:
        """``(e_a(k), outcome, slack, QP time in us)``: the closed loop's call (outcome NONE: no QP)."""
        if not self.needs_qp(x):
            return float(self._k[0] @ x), QPStatus.NONE, 0.0, 0.0
        res, outcome, us = self.policy.solve(x)
        return float(res.u[0]), outcome, res.slack, us


def _row_steps(mpc: LinearMPC, layout: Layout) -> list[int]:
    """The prediction (or control) step of each row of the layout's QP, from 0."""
    steps: list[int] = []
    for name, rows in (("lower", mpc.P), ("upper", mpc.P), ("u_min", mpc.N), ("u_max", mpc.N)):
        if getattr(layout, name):
            steps.extend(range(rows))
    return steps


def _state(e: object) -> np.ndarray:
    """The error state as a finite float vector of length 3."""
    try:
        x = np.asarray(e, dtype=float)
    except (TypeError, ValueError):
        x = np.empty(0)
    if x.shape != (3,):
        x = v.finite_vector("e", e, 3)
    s = sum(x.tolist())  # Python floats: an overflow gives inf without a numpy warning
    if s - s != 0.0 and not np.all(np.isfinite(x)):  # the sum is the cheap test on the hot path
        raise ParameterError(f"e ({x.tolist()}) must be finite")
    return x
