"""QP data and the result record shared by every backend.

The fallback problem of eq. (50) is written in the form

    minimise 1/2 E^T H E + f^T E   subject to   A E <= b,

with ``f = F_q x`` and ``b = B_q x`` linear in a parameter vector ``x`` (for the MPC, ``x = [e(k), lower]``).
``H`` and ``A`` do not depend on the parameter, which lets a backend set up once and solve many times.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Rows of ``A`` whose largest entry is below this (relative to ``max |A|``) have no input in them.
ZERO_ROW_TOL = 1e-12


@dataclass(frozen=True)
class QPData:
    """One QP instance: minimise ``1/2 u'Hu + f'u`` subject to ``A u <= b``."""

    H: np.ndarray
    f: np.ndarray
    A: np.ndarray
    b: np.ndarray


@dataclass(frozen=True)
class ParametricQP:
    """A family of QPs with fixed ``H``, ``A`` and ``f = F_q x``, ``b = B_q x``.

    Attributes
    ----------
    dropped : tuple of int
        Rows of ``A`` with no input in them (all entries ~0). They cannot be changed by the input, so
        backends leave them out; a violated one is reported as slack (see :class:`QPResult`).
    """

    H: np.ndarray
    A: np.ndarray
    F_q: np.ndarray
    B_q: np.ndarray
    dropped: tuple[int, ...] = field(init=False)

    def __post_init__(self) -> None:
        scale = max(float(np.max(np.abs(self.A), initial=0.0)), 1.0)
        zero = np.max(np.abs(self.A), axis=1, initial=0.0) <= ZERO_ROW_TOL * scale
        object.__setattr__(self, "dropped", tuple(int(i) for i in np.flatnonzero(zero)))

    @property
    def kept(self) -> tuple[int, ...]:
        """Rows that hold at least one input."""
        return tuple(i for i in range(self.A.shape[0]) if i not in self.dropped)

    def instance(self, x: np.ndarray) -> QPData:
        """The QP for parameter ``x``."""
        return QPData(self.H, self.F_q @ x, self.A, self.B_q @ x)


@dataclass(frozen=True)
class QPResult:
    """What a backend returns.

    Attributes
    ----------
    u : numpy.ndarray
        The input sequence ``E`` (length N).
    status : str
        ``"optimal"``: every constraint holds. ``"infeasible"``: some constraint cannot hold; ``u`` is
        the optimum of the problem without the rows that cannot hold (for rows with no input in them this
        is exactly the exact-penalty solution, since their violation does not depend on ``u``).
    slack : float
        Largest violation ``max(A u - b)`` over all rows, 0 when feasible.
    active : tuple of int
        Rows of ``A`` that hold with equality at ``u`` (the active set used by the solver).
    multipliers : numpy.ndarray
        Lagrange multipliers, one per row of ``A`` (0 for inactive and dropped rows).
    solver : str
        Name of the backend (or ``"closed-form"`` for eq. (51)).
    dropped : tuple of int
        Rows left out because no input enters them.
    """

    u: np.ndarray
    status: str
    slack: float
    active: tuple[int, ...]
    multipliers: np.ndarray
    solver: str
    dropped: tuple[int, ...] = ()

    def residuals(self, qp: QPData) -> dict[str, float]:
        """KKT residuals of ``u`` and ``multipliers`` for ``qp``, over the rows that were not dropped.

        Returns
        -------
        dict
            ``stationarity`` (max abs of ``H u + f + A' lambda``), ``primal`` (max violation of
            ``A u <= b``, 0 if none), ``dual`` (most negative multiplier, as a positive number) and
            ``complementarity`` (max abs of ``lambda_i (A u - b)_i``).
        """
        keep = np.ones(qp.A.shape[0], dtype=bool)
        keep[list(self.dropped)] = False
        a, b, lam = qp.A[keep], qp.b[keep], self.multipliers[keep]
        g = a @ self.u - b
        return {
            "stationarity": float(np.max(np.abs(qp.H @ self.u + qp.f + a.T @ lam), initial=0.0)),
            "primal": float(max(np.max(g, initial=0.0), 0.0)),
            "dual": float(max(-np.min(lam, initial=0.0), 0.0)),
            "complementarity": float(np.max(np.abs(lam * g), initial=0.0)),
        }
