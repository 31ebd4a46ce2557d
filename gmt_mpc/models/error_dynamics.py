"""Augmented error dynamics of one axis, eq. (43)-(48).

Each of the six loops (z, x, y translational; phi, theta, psi rotational) reduces, after feedback
linearisation, to the same third-order model with the error state ``[e, de/dt, integral of e]`` and the
relative acceleration ``e_a`` as input (eq. 44, 45):

    de/dt = A e + B e_a,   A = [[0,1,0],[0,0,0],[1,0,0]],   B = [0,1,0]^T.

The continuous model is written as a CasADi expression; the discrete ``A``, ``B`` (eq. 46-48) and the
prediction matrices of eq. (50) are derived from it, never typed by hand.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .. import _validate as v
from ..choices import DISCRETIZATIONS
from ..errors import ParameterError

#: Indices in the error state ``[e, de/dt, int e]``.
POSITION, RATE, INTEGRAL = 0, 1, 2


def continuous_error_dynamics() -> ca.Function:
    """The continuous augmented error model, eq. (44)/(45), as a CasADi Function.

    Returns
    -------
    casadi.Function
        ``f(e[3], e_a) -> de/dt[3]`` with ``de/dt = [e_dot, e_a, e]``. The disturbance term ``B w`` of
        eq. (44) is left out: it is unknown to the controller (§4.2).
    """
    e = ca.SX.sym("e", 3)
    e_a = ca.SX.sym("e_a")
    rhs = ca.vertcat(e[RATE], e_a, e[POSITION])
    return ca.Function("error_dynamics", [e, e_a], [rhs], ["e", "e_a"], ["de"])


def _linearise(f: ca.Function) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of ``f`` with respect to state and input (exact: ``f`` is linear)."""
    e = ca.SX.sym("e", f.size1_in(0))
    u = ca.SX.sym("u", f.size1_in(1))
    rhs = f(e, u)
    jac = ca.Function("linearise", [e, u], [ca.jacobian(rhs, e), ca.jacobian(rhs, u)])
    a, b = jac(np.zeros(e.shape[0]), np.zeros(u.shape[0]))
    return np.array(a), np.array(b)


def _expm_nilpotent(m: np.ndarray) -> np.ndarray:
    """exp(m) by its Taylor series, which terminates because ``m`` is nilpotent.

    The augmented matrix ``[[A, B], [0, 0]]`` of a chain of integrators is nilpotent, so the series is
    exact after at most ``n`` terms. Raises if ``m`` is not nilpotent (the series would be truncated).
    """
    n = m.shape[0]
    out = np.eye(n)
    term = np.eye(n)
    for k in range(1, n + 1):
        term = term @ m / k
        out = out + term
    if np.any(term @ m != 0.0):
        raise ValueError("matrix is not nilpotent; the terminating series does not apply")
    return out


class ErrorModel:
    """Discrete augmented error model of one loop, eq. (46)-(48).

    Parameters
    ----------
    Ts : float
        Sampling period in seconds (``T_xi`` = 0.1 s for the guidance loop, ``T_eta`` = 0.01 s for the
        attitude loop, Table 2).
    discretization : {"euler", "exact"}
        ``"euler"``: forward Euler, as printed in eq. (46)-(47): ``A = I + Ts A_c``, ``B = Ts B_c``. Note
        that then ``C B = 0``: the next position error does not depend on the input.
        ``"exact"``: zero-order hold on the input, ``[A B; 0 I] = expm([A_c B_c; 0 0] Ts)``.

    Attributes
    ----------
    A : numpy.ndarray, shape (3, 3)
    B : numpy.ndarray, shape (3, 1)
    A_c, B_c : numpy.ndarray
        The continuous matrices of eq. (44), taken from the CasADi model.
    """

    def __init__(self, Ts: float, discretization: str = "euler") -> None:
        self.Ts = v.positive("Ts", Ts)
        self.discretization = v.choice("discretization", discretization, DISCRETIZATIONS)
        self.continuous = continuous_error_dynamics()
        self.A_c, self.B_c = _linearise(self.continuous)
        n, m = self.B_c.shape
        if self.discretization == "euler":
            self.A = np.eye(n) + self.Ts * self.A_c
            self.B = self.Ts * self.B_c
        else:
            aug = np.zeros((n + m, n + m))
            aug[:n, :n] = self.A_c
            aug[:n, n:] = self.B_c
            phi = _expm_nilpotent(aug * self.Ts)
            self.A = phi[:n, :n]
            self.B = phi[:n, n:]
        self.step = ca.Function(
            "error_step", [(e := ca.SX.sym("e", n)), (u := ca.SX.sym("u", m))],
            [ca.mtimes(ca.DM(self.A), e) + ca.mtimes(ca.DM(self.B), u)], ["e", "e_a"], ["e_next"],
        )

    @property
    def nx(self) -> int:
        """Size of the error state (3)."""
        return self.A.shape[0]

    def prediction(self, P: int, N: int) -> tuple[np.ndarray, np.ndarray]:
        """Prediction matrices of eq. (50): ``Y = F e(k) + G E``.

        ``Y`` stacks the full predicted error states ``e(k+1|k) ... e(k+P|k)`` (each ``[e, de, int e]``),
        and ``E = [e_a(k) ... e_a(k+N-1)]``; inputs after ``k+N-1`` are zero. F and G are the Jacobians of
        ``P`` steps of the CasADi discrete model, so they are exactly ``F = [A; A^2; ...; A^P]`` and
        ``G[i, j] = A^(i-j) B`` for ``j <= i < P``, ``j < N``.

        Parameters
        ----------
        P, N : int
            Prediction and control horizons in steps, ``P >= N >= 1``.

        Returns
        -------
        F : numpy.ndarray, shape (3P, 3)
        G : numpy.ndarray, shape (3P, N)
        """
        P, N = check_horizons(P, N)
        e0 = ca.SX.sym("e0", self.nx)
        inputs = ca.SX.sym("E", N)
        e, ys = e0, []
        for i in range(P):
            e = self.step(e, inputs[i] if i < N else 0)
            ys.append(e)
        y = ca.vertcat(*ys)
        jac = ca.Function("FG", [e0, inputs], [ca.jacobian(y, e0), ca.jacobian(y, inputs)])
        f, g = jac(np.zeros(self.nx), np.zeros(N))
        return np.array(f), np.array(g)

    def __repr__(self) -> str:
        return f"ErrorModel(Ts={self.Ts}, discretization={self.discretization!r})"


def check_horizons(P: object, N: object) -> tuple[int, int]:
    """Validate horizons in steps: ``N >= 1`` and ``P >= N``."""
    n = v.integer("N", N, minimum=1)
    p = v.integer("P", P, minimum=1)
    if n > p:
        raise ParameterError(f"N ({n}) must be <= P ({p})")
    return p, n
