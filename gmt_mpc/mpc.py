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

from collections.abc import Mapping
from typing import Any

import numpy as np

from . import _validate as v
from ._validate import horizon_steps
from .choices import RULES
from .errors import ParameterError, ParameterTypeError
from .models.error_dynamics import POSITION, ErrorModel, check_horizons
from .qp import ParametricQP, QPResult, make_backend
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
        # Constraint rows e(k+i|k)[POSITION] >= lower, i = 1..P, as A E <= b with b = B_q [e; lower].
        pos = np.arange(self.P) * model.nx + POSITION
        self.constraint_qp = ParametricQP(
            H=self.H,
            A=-self.G[pos],
            F_q=np.hstack([self._fq, np.zeros((self.N, 1))]),
            B_q=np.hstack([self.F[pos], -np.ones((self.P, 1))]),
        )
        self._first_pos = self.F[POSITION] + self.G[POSITION] @ self.gain  # e(k+1|k)[pos] under eq. 51
        self._pos_closed = self.F[pos] + self.G[pos] @ self.gain  # e(k+i|k)[pos] under eq. 51
        self._backends: dict[tuple, Backend] = {}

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

    # -- constrained ----------------------------------------------------------------------------------
    def backend(self, solver: str = "exact", settings: Mapping[str, Any] | None = None) -> Backend:
        """The QP backend ``solver`` for this MPC, built once per (name, settings) and cached."""
        key = (solver, tuple(sorted((settings or {}).items())))
        if key not in self._backends:
            self._backends[key] = make_backend(solver, self.constraint_qp, settings)
        return self._backends[key]

    def solve_constrained(self, e: object, lower: float, solver: str = "exact") -> QPResult:
        """Eq. (50) with ``e(k+i|k)[position] >= lower`` for ``i = 1..P`` (``lower = -epsilon``).

        Rows that no input enters (row 1 under Euler, since ``C B = 0``) are left out of the QP; if one
        of them is violated the result has ``status == "infeasible"`` and a positive ``slack``. This
        method never raises on an infeasible problem.
        """
        return self.backend(solver).solve(parameter(_state(e), v.real("lower", lower)))

    def solve_with_fallback(self, e: object, lower: float, solver: str = "exact",
                            rule: str = "horizon") -> QPResult:
        """The decision rule of §4.2: eq. (51) first, the QP of eq. (50) only if it breaks the bound.

        Parameters
        ----------
        rule : {"horizon", "paper"}
            ``"paper"``: call the QP when ``e(k+1|k) + epsilon <= 0`` under the closed form, as printed.
            Under Euler ``e(k+1|k)`` does not depend on the input, so that QP is then always infeasible in
            its first row. ``"horizon"`` (default): call the QP when any of ``e(k+i|k)``, ``i = 1..P``,
            breaks the bound.
        """
        x = _state(e)
        lower = v.real("lower", lower)
        if not self.needs_qp(x, lower, v.choice("rule", rule, RULES)):
            return QPResult(u=self.gain @ x, status="optimal", slack=0.0, active=(), multipliers=np.zeros(self.P),
                            solver="closed-form", dropped=self.constraint_qp.dropped)
        return self.backend(solver).solve(parameter(x, lower))

    def needs_qp(self, e: np.ndarray, lower: float, rule: str = "horizon") -> bool:
        """Whether the closed form breaks ``e(k+i|k)[position] > lower`` (§4.2; see :meth:`solve_with_fallback`).

        ``e`` must already be a validated float vector of length 3 (this is the closed loop's hot path).
        """
        if rule == "paper":
            return not float(self._first_pos @ e) > lower
        return not float(np.min(self._pos_closed @ e)) > lower

    def __repr__(self) -> str:
        return (f"LinearMPC({self.model!r}, P={self.P}, N={self.N}, Q={np.diag(self.Q).tolist()}, "
                f"R={self.R.tolist()})")


def parameter(e: np.ndarray, lower: float) -> np.ndarray:
    """The QP parameter ``[e, lower]``."""
    x = np.empty(4)
    x[:3] = e
    x[3] = lower
    return x


def _state(e: object) -> np.ndarray:
    """The error state as a finite float vector of length 3."""
    x = np.asarray(e, dtype=float)
    if x.shape != (3,):
        x = v.finite_vector("e", e, 3)
    s = float(x.sum())
    if s - s != 0.0:  # NaN or inf somewhere (cheaper than np.isfinite on the hot path)
        raise ParameterError(f"e ({x.tolist()}) must be finite")
    return x
