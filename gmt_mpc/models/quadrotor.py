"""Quadrotor model, eq. (1)-(7): 12 states, four motors, symbolic in CasADi.

State (paper order, ξ then η): ``[z, dz, x, dx, y, dy, phi, dphi, theta, dtheta, psi, dpsi]``.
Input: normalised motor voltages ``v_i`` in [0, 1], thrust ``T_i = k1 v_i`` (eq. 3).
Disturbance: ``[w_z, w_x, w_y, w_phi, w_theta, w_psi]`` as accelerations (m/s^2 and rad/s^2).

Corrections to the paper (docs/paper-notes.md): the total thrust is ``k1 * sum(v_i)`` (eq. 7 divides by m
twice); the yaw moment carries a drag-to-thrust coefficient ``c_yaw`` that eq. (1) omits; the rotor
gyroscopic term (``J_r``) is not in eq. (1) and is left out.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .. import _validate as v
from .params import QuadrotorParams

#: Indices of the state vector.
Z, DZ, X, DX, Y, DY, PHI, DPHI, THETA, DTHETA, PSI, DPSI = range(12)
STATE_NAMES = ("z", "dz", "x", "dx", "y", "dy", "phi", "dphi", "theta", "dtheta", "psi", "dpsi")

#: Mixing matrix of §2: ``[u_phi, u_theta, u_psi, u_z] = T v``.
MIXING = np.array([[-1.0, 0.0, 1.0, 0.0],
                   [0.0, -1.0, 0.0, 1.0],
                   [-1.0, 1.0, -1.0, 1.0],
                   [1.0, 1.0, 1.0, 1.0]])
MIXING_INV = np.linalg.inv(MIXING)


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
