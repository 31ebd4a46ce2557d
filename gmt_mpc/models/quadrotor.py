"""Quadrotor model, eq. (1)-(7): 12 states, four motors, symbolic in CasADi.

State (paper order, ξ then η): ``[z, dz, x, dx, y, dy, phi, dphi, theta, dtheta, psi, dpsi]``.
Input: normalised motor voltages ``v_i`` in [0, 1], thrust ``T_i = k1 v_i`` (eq. 3).
Disturbance: ``[w_z, w_x, w_y, w_phi, w_theta, w_psi]`` as accelerations (m/s^2 and rad/s^2).

Corrections to the paper (docs/paper-notes.md): the total thrust is ``k1 * sum(v_i)`` (eq. 7 divides by m
twice); the yaw moment carries a drag-to-thrust coefficient ``c_yaw`` that eq. (1) omits; the rotor
gyroscopic term (``J_r``) is not in eq. (1) and is left out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .. import _validate as v
from ..errors import FieldError

#: Indices of the state vector.
Z, DZ, X, DX, Y, DY, PHI, DPHI, THETA, DTHETA, PSI, DPSI = range(12)
STATE_NAMES = ("z", "dz", "x", "dx", "y", "dy", "phi", "dphi", "theta", "dtheta", "psi", "dpsi")

#: Mixing matrix of §2: ``[u_phi, u_theta, u_psi, u_z] = T v``.
MIXING = np.array([[-1.0, 0.0, 1.0, 0.0],
                   [0.0, -1.0, 0.0, 1.0],
                   [-1.0, 1.0, -1.0, 1.0],
                   [1.0, 1.0, 1.0, 1.0]])
MIXING_INV = np.linalg.inv(MIXING)


_RECORD = "QuadrotorParams"


def _rule(field: str, ok: bool, rule: str) -> None:
    """Raise a :class:`~gmt_mpc.errors.FieldError` of ``QuadrotorParams.<field>`` unless ``ok``."""
    if not ok:
        raise FieldError(_RECORD, field, rule)


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical parameters, SI units.

    The inertias and arm length are the paper's (§5). The paper gives no mass, motor constant, yaw
    coefficient or PWM timing; the defaults are an OS4-class vehicle (docs/paper-notes.md):

    Attributes
    ----------
    Ixx, Iyy, Izz : float
        Moments of inertia, kg m^2 (0.0069, 0.0069, 0.0137).
    J_r : float
        Rotor inertia, kg m^2 (5.51e-5); not used by eq. (1).
    l : float
        Arm length, m (0.27).
    m : float
        Mass, kg (0.65, chosen).
    g : float
        Gravity, m/s^2.
    k1 : float
        Thrust per unit voltage, N (eq. 3): 3.18825 = m g / 2 for the default mass, so that the vehicle
        hovers at ``v_i = 0.5`` (set it with ``m``: the hover voltage is ``m g / (4 k1)``).
    c_yaw : float
        Yaw moment per newton of thrust, m (0.024 = d/b of the OS4 simulator).
    h0, h1, T_pwm : float
        Duty-cycle constants of eq. (4), s: 1 ms, 1 ms, 20 ms (a 1-2 ms pulse every 20 ms).
    attitude_limits : tuple of float
        Bounds on ``|phi|, |theta|, |psi|``, rad (pi/4, pi/4, pi).
    """

    Ixx: float = 0.0069
    Iyy: float = 0.0069
    Izz: float = 0.0137
    J_r: float = 5.51e-5
    l: float = 0.27
    m: float = 0.65
    g: float = 9.81
    k1: float = 0.65 * 9.81 / 2
    c_yaw: float = 0.024
    h0: float = 1e-3
    h1: float = 1e-3
    T_pwm: float = 20e-3
    attitude_limits: tuple[float, float, float] = (math.pi / 4, math.pi / 4, math.pi)

    def __post_init__(self) -> None:
        for name in ("Ixx", "Iyy", "Izz", "l", "m", "g", "k1", "c_yaw", "T_pwm", "J_r", "h0", "h1"):
            value = getattr(self, name)
            if name in ("J_r", "h0", "h1"):
                _rule(name, v.real(f"{_RECORD}.{name}", value) >= 0, f"({value!r}) must be >= 0")
            else:
                _rule(name, v.real(f"{_RECORD}.{name}", value) > 0, f"({value!r}) must be > 0")
        _rule("k1", 4.0 * self.k1 > self.m * self.g,
              f"({self.k1}) must exceed m g / 4 ({self.m * self.g / 4}) so that the motors can lift the vehicle")
        _rule("attitude_limits", len(self.attitude_limits) == 3, "must have 3 values (phi, theta, psi)")
        for name, lim in zip(("phi", "theta", "psi"), self.attitude_limits, strict=True):
            _rule(f"attitude_limits.{name}", v.real(f"{_RECORD}.attitude_limits.{name}", lim) > 0,
                  f"({lim!r}) must be > 0")

    # Coefficients of eq. (1), with the paper's names.
    @property
    def a(self) -> tuple[float, float, float]:
        """``a1 = (Iyy-Izz)/Ixx, a2 = (Izz-Ixx)/Iyy, a3 = (Ixx-Iyy)/Izz``."""
        return ((self.Iyy - self.Izz) / self.Ixx, (self.Izz - self.Ixx) / self.Iyy,
                (self.Ixx - self.Iyy) / self.Izz)

    @property
    def b(self) -> tuple[float, float, float]:
        """``b1 = l/Ixx, b2 = l/Iyy, b3 = c_yaw/Izz`` (b3 carries the yaw coefficient)."""
        return self.l / self.Ixx, self.l / self.Iyy, self.c_yaw / self.Izz

    @property
    def c(self) -> tuple[float, float, float]:
        """``c_i = b_i k1``, the gains of eq. (37) (undefined in the paper)."""
        k1 = self.k1
        return tuple(bi * k1 for bi in self.b)  # type: ignore[return-value]

    @property
    def hover_voltage(self) -> float:
        """``v_i`` that hovers: ``m g / (4 k1)``."""
        return self.m * self.g / (4.0 * self.k1)


def dynamics(params: QuadrotorParams) -> ca.Function:
    """The nonlinear model, eq. (1)-(2) with eq. (3): ``f(x[12], v[4], w[6]) -> dx/dt[12]``."""
    x = ca.SX.sym("x", 12)
    vv = ca.SX.sym("v", 4)
    w = ca.SX.sym("w", 6)
    k1 = params.k1
    t1, t2, t3, t4 = (k1 * vv[i] for i in range(4))
    a1, a2, a3 = params.a
    b1, b2, b3 = params.b
    phi, theta, psi = x[PHI], x[THETA], x[PSI]
    thrust = (t1 + t2 + t3 + t4) / params.m  # specific thrust, m/s^2
    cphi, sphi = ca.cos(phi), ca.sin(phi)
    ctheta, stheta = ca.cos(theta), ca.sin(theta)
    cpsi, spsi = ca.cos(psi), ca.sin(psi)
    rhs = ca.vertcat(
        x[DZ], -params.g + cphi * ctheta * thrust + w[0],
        x[DX], (cphi * stheta * cpsi + sphi * spsi) * thrust + w[1],
        x[DY], (cphi * stheta * spsi - sphi * cpsi) * thrust + w[2],
        x[DPHI], a1 * x[DTHETA] * x[DPSI] + b1 * (t3 - t1) + w[3],
        x[DTHETA], a2 * x[DPHI] * x[DPSI] + b2 * (t4 - t2) + w[4],
        x[DPSI], a3 * x[DTHETA] * x[DPHI] + b3 * (t4 + t2 - t3 - t1) + w[5],
    )
    return ca.Function("quadrotor", [x, vv, w], [rhs], ["x", "v", "w"], ["dx"])


def rk4_step(params: QuadrotorParams, h: float) -> ca.Function:
    """One classical Runge-Kutta step of length ``h`` s with ``v`` and ``w`` held: ``x(k+1) = F(x, v, w)``."""
    h = v.positive("h", h)
    f = dynamics(params)
    x = ca.SX.sym("x", 12)
    vv = ca.SX.sym("v", 4)
    w = ca.SX.sym("w", 6)
    k_1 = f(x, vv, w)
    k_2 = f(x + h / 2 * k_1, vv, w)
    k_3 = f(x + h / 2 * k_2, vv, w)
    k_4 = f(x + h * k_3, vv, w)
    return ca.Function("quadrotor_rk4", [x, vv, w], [x + h / 6 * (k_1 + 2 * k_2 + 2 * k_3 + k_4)],
                       ["x", "v", "w"], ["x_next"])


def duty_cycle(voltage: np.ndarray, params: QuadrotorParams) -> np.ndarray:
    """PWM duty cycle ``D_i = (h0 v_i + h1) / T_pwm``, eq. (4)."""
    return (params.h0 * np.asarray(voltage, dtype=float) + params.h1) / params.T_pwm
