"""The optimal-control problem of the ``nmpc-fov`` vehicle: eq. (6) with thrust and tilt as inputs.

Relative coordinates: ``r = p - p_mt`` (measured positions, eq. 10), ``v = dp - dp_mt`` (velocities, as the
linear loops use them) and the integrals ``i`` of the errors ``e = r - [0, 0, h_pref]``. Over each
guidance period the input ``u = [f, phi, theta]`` (specific thrust, m/s^2, roll and pitch, rad) is held and
the yaw ``psi`` is the measured one, so the translational acceleration of eq. (6),

    a(u) = f [c_phi s_theta c_psi + s_phi s_psi,  c_phi s_theta s_psi - s_phi c_psi,  c_phi c_theta] - [0, 0, g],

is constant over the period; the target is predicted with the constant estimate ``a_mt_hat`` (eq. 53). The
relative acceleration ``e_a = a(u) - a_mt_hat`` is then integrated exactly (zero-order hold, the
``"exact"`` discretisation of eq. 46-48):

    r+ = r + Ts v + Ts^2/2 e_a,   v+ = v + Ts e_a,   i+ = i + Ts e + Ts^2/2 v + Ts^3/6 e_a.

Cost over ``k + 1 ... k + P`` (P = N, the control horizon is the whole horizon): per axis the weights ``Q``
on ``[e, de, int e]`` (x, y: the footprint centre is the point under the vehicle, Assumption 1) and ``Q_z``
(the altitude preference: ``h_pref`` above the target, low), plus ``R |e_a|^2`` (input effort, as in eq. 49)
and the exact L1 penalty ``rho * sum(s)`` on the slacks of the footprint constraint

    |x_b| <= (z - z_mt) tan(fov_x / 2) - margin_x + s_x,   |y_b| <= ... + s_y,   s >= 0,

with ``x_b, y_b`` the target offset in the body-yawed camera frame (sim/camera.py) and the margin from the
error bounds (:func:`footprint_margins`). The inputs are bounded (hard): ``f`` within the collective range,
``|phi|, |theta|`` within the tilt fraction of the attitude limits (:class:`InputLimits`).

Because the cost and the constraints depend on ``u`` only through ``e_a`` and the map ``u -> a`` is one to
one (``f > 0``, ``|phi|, |theta| < pi/2``), the problem without active constraints is the linear MPC of
eq. (51) with ``N = P`` on each axis, exactly: tests/test_nmpc.py checks that agreement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..config import Scenario
from ..guidance import ErrorBounds

#: Added to the Gauss-Newton Hessian's diagonal (the slacks enter the cost linearly), relative to 1.
REGULARISATION = 1e-8
#: Parameter vector layout: r (x, y, z), v (x, y, z), i (x, y, z), a_mt_hat (x, y, z), psi, h_pref.
N_PARAM = 14


@dataclass(frozen=True)
class InputLimits:
    """Hard input bounds: specific thrust (m/s^2) and tilt (rad)."""

    f_min: float
    f_max: float
    phi_max: float
    theta_max: float

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> InputLimits:
        """The vehicle's limits: ``collective_range`` of ``4 k1 / m``, ``tilt_fraction`` of ``tan(limit)``.

        The linear loops bound ``|a_x| <= tilt_fraction * g tan(limit)``; at hover the same is
        ``tan(theta) <= tilt_fraction * tan(limit)``, which is the bound here.
        """
        q, tr = scenario.quadrotor, scenario.translational
        full = 4.0 * q.k1 / q.m
        lim = [math.atan(tr.tilt_fraction * math.tan(min(a, 1.5))) for a in q.attitude_limits[:2]]
        return cls(tr.collective_range[0] * full, tr.collective_range[1] * full, lim[0], lim[1])

    def lower(self) -> list[float]:
        return [self.f_min, -self.phi_max, -self.theta_max]

    def upper(self) -> list[float]:
        return [self.f_max, self.phi_max, self.theta_max]


def footprint_margins(bounds: ErrorBounds, tan_half: tuple[float, float], extra: float = 0.0) -> tuple[float, float]:
    """Margins of the footprint constraint, m, from the error bounds of eq. (10).

    The measured lateral offset is off by at most ``Delta_x = d_x^uav + d_x^mt`` (likewise y) and the
    measured height by at most ``Delta_z = d_z^uav + d_z^mt``, so ``|x_b| + Delta_x <= (h - Delta_z) tan``
    keeps the true target inside: ``margin_x = Delta_x + Delta_z tan(fov_x / 2)`` (+ ``extra``). The
    camera yaws with the body: with the yaw, x and y mix, so both use ``Delta_xy = max(Delta_x, Delta_y)``.
    """
    d_xy, d_z = bounds.delta_xy, bounds.delta_z
    return d_xy + d_z * tan_half[0] + extra, d_xy + d_z * tan_half[1] + extra


def acceleration(u: ca.SX, psi: ca.SX, g: float) -> ca.SX:
    """Eq. (6): the translational acceleration ``[a_x, a_y, a_z]`` of thrust ``u[0]`` and tilt ``u[1:3]``."""
    f, phi, theta = u[0], u[1], u[2]
    cphi, sphi, cth, sth = ca.cos(phi), ca.sin(phi), ca.cos(theta), ca.sin(theta)
    c, s = ca.cos(psi), ca.sin(psi)
    return f * ca.vertcat(cphi * sth * c + sphi * s, cphi * sth * s - sphi * c, cphi * cth) - ca.vertcat(0, 0, g)


def inputs_for(a: np.ndarray, psi: float, g: float) -> np.ndarray:
    """The inverse of :func:`acceleration`: ``[f, phi, theta]`` giving acceleration ``a`` (eq. 54's map)."""
    ax, ay, az = (float(v) for v in a)
    f = math.sqrt(ax * ax + ay * ay + (az + g) ** 2)
    c, s = math.cos(psi), math.sin(psi)
    phi = math.asin(max(-1.0, min(1.0, (ax * s - ay * c) / f)))
    theta = math.atan2(ax * c + ay * s, az + g)
    return np.array([f, phi, theta])


class FovOCP:
    """The NLP of the module docstring, built once (CasADi SX).

    Parameters
    ----------
    Ts : float
        Guidance period, s.
    P : int
        Horizon in steps.
    Q, Q_z : sequence of 3 float
        Weights on ``[e, de, int e]`` of the x-y axes and of the altitude.
    R : float
        Weight on ``|e_a|^2``.
    tan_half : (float, float)
        ``tan(fov / 2)`` along the body x and y axes.
    margins : (float, float)
        Footprint margins, m (:func:`footprint_margins`).
    limits : InputLimits
    g : float
    rho : float
        L1 penalty on the slacks; exact (the hard answer when one exists) above the hard problem's
        largest multiplier (docs/paper-notes.md, eq. 50's soft policy).

    Attributes
    ----------
    nlp : dict
        ``x`` (``[u_0 ... u_{P-1}, s_1 ... s_P]``: 3P inputs then 2P slacks), ``p``, ``f``, ``g`` (4P rows <= 0).
    residual : casadi.SX
        The weighted residuals whose squared norm is the cost without the penalty (for Gauss-Newton).
    predict : casadi.Function
        ``(x, p) -> (r[3, P], footprint slack-free margins[2, P], e_a[3, P])``.
    """

    def __init__(self, Ts: float, P: int, Q: tuple[float, float, float], Q_z: tuple[float, float, float], R: float,
                 tan_half: tuple[float, float], margins: tuple[float, float], limits: InputLimits, g: float,
                 rho: float) -> None:
        self.Ts, self.P, self.limits, self.g = Ts, P, limits, g
        self.tan_half, self.margins = tan_half, margins
        U, S, p = ca.SX.sym("U", 3, P), ca.SX.sym("S", 2, P), ca.SX.sym("p", N_PARAM)
        a_mt, psi = p[9:12], p[12]
        z = ca.vertcat(p[0:9], p[13])  # the affine part: r, v, i, h_pref
        # The dynamics are linear in the relative accelerations: residuals and positions are affine maps
        # of (z, e_a), taken from the recursion once (as numbers).
        res_z, res_e, pos_z, pos_e = _linear_maps(Ts, P, Q, Q_z, R)
        EA = ca.vertcat(*(acceleration(U[:, k], psi, g) - a_mt for k in range(P)))
        self.x = ca.vertcat(ca.vec(U), ca.vec(S))
        self.residual = ca.mtimes(ca.DM(res_z), z) + ca.mtimes(ca.DM(res_e), EA)
        r = ca.reshape(ca.mtimes(ca.DM(pos_z), z) + ca.mtimes(ca.DM(pos_e), EA), 3, P)
        c, s = ca.cos(psi), ca.sin(psi)
        xb, yb = c * r[0, :] + s * r[1, :], -s * r[0, :] + c * r[1, :]
        room = ca.vertcat(r[2, :] * tan_half[0] - margins[0], r[2, :] * tan_half[1] - margins[1])
        rows = ca.vertcat(xb - room[0, :] - S[0, :], -xb - room[0, :] - S[0, :],
                          yb - room[1, :] - S[1, :], -yb - room[1, :] - S[1, :])
        cost = ca.sumsqr(self.residual) + rho * ca.sum1(ca.vec(S))
        self.nlp = {"x": self.x, "p": p, "f": cost, "g": ca.vec(rows)}
        margin = room - ca.vertcat(ca.fabs(xb), ca.fabs(yb))
        self.predict = ca.Function("nmpc_predict", [self.x, p], [r, margin, ca.reshape(EA, 3, P)],
                                   ["x", "p"], ["r", "margin", "e_a"])
        self._gn = (EA, 2.0 * res_e.T @ res_e)
        self.lbx = np.concatenate([np.tile(limits.lower(), P), np.zeros(2 * P)])
        self.ubx = np.concatenate([np.tile(limits.upper(), P), np.full(2 * P, np.inf)])
        self.ubg = np.zeros(4 * P)
        self.hover = np.array([g, 0.0, 0.0])

    @property
    def nx(self) -> int:
        return int(self.x.shape[0])

    def gauss_newton(self) -> ca.Function:
        """The Gauss-Newton Hessian of the cost, ``lam_f D' (2 M'M) D`` with ``M`` the (constant) Jacobian of
        the residuals in the relative accelerations and ``D`` the (block-diagonal) Jacobian of those in the
        inputs; the penalty is linear. It is positive semidefinite, so every SQP subproblem is a convex QP
        that any conic plugin solves."""
        EA, mm = self._gn
        d = ca.jacobian(EA, self.x)
        lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", self.nlp["g"].shape[0])
        h = lam_f * ca.mtimes([d.T, ca.DM(mm), d]) + REGULARISATION * ca.SX.eye(self.nx)  # the slacks have none
        return ca.Function("nlp_hess_l", [self.x, self.nlp["p"], lam_f, lam_g], [h],
                           ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])

    def guess(self, plan: np.ndarray) -> np.ndarray:
        """A primal start from a (P, 3) input plan, slacks zero."""
        return np.concatenate([plan.reshape(-1), np.zeros(2 * self.P)])


def _linear_maps(Ts: float, P: int, Q: tuple[float, float, float], Q_z: tuple[float, float, float],
                 R: float) -> tuple[np.ndarray, ...]:
    """The exact recursion of the module docstring, P steps, with the relative accelerations ``e_a`` as
    symbols: the weighted residuals and the positions as affine maps ``A z + B e_a`` of
    ``z = [r, v, i, h_pref]`` and ``e_a`` (stacked per step), returned as numbers ``(A_res, B_res, A_pos, B_pos)``."""
    z, EA = ca.SX.sym("z", 10), ca.SX.sym("e_a", 3 * P)
    r, v, i, off = z[0:3], z[3:6], z[6:9], ca.vertcat(0, 0, z[9])
    w_xy, w_z = np.sqrt(np.asarray(Q, float)), np.sqrt(np.asarray(Q_z, float))
    res, pos = [], []
    for k in range(P):
        e_a = EA[3 * k: 3 * k + 3]
        i = i + Ts * (r - off) + Ts**2 / 2 * v + Ts**3 / 6 * e_a
        r = r + Ts * v + Ts**2 / 2 * e_a
        v = v + Ts * e_a
        e = r - off
        for ax, w in ((0, w_xy), (1, w_xy), (2, w_z)):
            res += [w[0] * e[ax], w[1] * v[ax], w[2] * i[ax]]
        res.append(math.sqrt(R) * e_a)
        pos.append(r)
    out = []
    for y in (ca.vertcat(*res), ca.vertcat(*pos)):
        jac = ca.Function("affine", [z, EA], [ca.jacobian(y, z), ca.jacobian(y, EA)])
        out += [np.array(m) for m in jac(np.zeros(10), np.zeros(3 * P))]
    return tuple(out)
