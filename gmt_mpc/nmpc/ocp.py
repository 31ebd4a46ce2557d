"""The optimal-control problem of the ``nmpc-fov`` vehicle: eq. (6) with thrust and tilt as inputs, lifted to
the thrust vector.

Relative coordinates: ``r = p - p_mt`` (measured positions, eq. 10), ``v = dp - dp_mt`` (velocities, as the
linear loops use them) and the integrals ``i`` of the errors ``e = r - [0, 0, h_pref]``. Over each
guidance period the input ``u = [f, phi, theta]`` (specific thrust, m/s^2, roll and pitch, rad) is held and
the yaw ``psi`` is the measured one, so the translational acceleration of eq. (6),

    a(u) = f [c_phi s_theta c_psi + s_phi s_psi,  c_phi s_theta s_psi - s_phi c_psi,  c_phi c_theta] - [0, 0, g],

is constant over the period; the target is predicted with the constant estimate ``a_mt_hat`` (eq. 53). The
relative acceleration ``e_a = a(u) - a_mt_hat`` is then integrated exactly (zero-order hold, the
``"exact"`` discretisation of eq. 46-48):

    r+ = r + Ts v + Ts^2/2 e_a,   v+ = v + Ts e_a,   i+ = i + Ts e + Ts^2/2 v + Ts^3/6 e_a.

**Lifting.** The decision variables are not ``u`` but the thrust vector in the yaw frame,
``w = R_z(psi)' (a + [0, 0, g]) = f [c_phi s_theta, -s_phi, c_phi c_theta]``, one per step (``u`` from ``w``:
:func:`inputs_of`). The whole problem is solved in the yaw frame (the x-y cost is isotropic and the model
the same on each axis, so rotating the state and the target's acceleration by ``-psi`` changes nothing): the
dynamics are then linear in ``w``, the cost is quadratic in ``w`` and the footprint rows are linear in ``w``.

**The input set.** The vehicle's limits in terms of ``w`` (``tan theta = w_x / w_z``, ``tan phi = -w_y /
sqrt(w_x^2 + w_z^2)``, ``f = |w|``):

    |w_x| <= tan(theta_max) w_z,   |w_y| <= tan(phi_max) sqrt(w_x^2 + w_z^2),   f_min <= w_z,   |w| <= f_max,

exactly the Euler box of ``u`` but for the low thrust bound, taken on ``w_z = f cos(phi) cos(theta)``
instead of ``f`` (conservative, and convex; the low end of the range is not used in flight). The pitch
rows are linear, the thrust row convex, the roll rows mildly concave (the curvature of
``sqrt(w_x^2 + w_z^2)`` in ``w_x`` is ``1 / w_z``, about 0.1 per m/s^2 at hover). All act on one step's
``w``: what multiple shooting buys in general (the nonlinearity not propagated through the horizon, the
Lagrangian's curvature stage-wise) without state variables, because the dynamics are linear in ``w``. The
SQPs' Hessian is the cost's plus the thrust rows' curvature ``lambda_k (I - w_k w_k' / |w_k|^2) / |w_k|``
(positive semidefinite), without the roll rows' (negative): every subproblem is a convex QP, and one SQP
step is the exact solution whenever the thrust and roll rows are inactive. (A tilt cone ``|w_y| <=
tan(phi_max) w_z`` would make the whole OCP convex; it gives up a factor ``cos(theta)`` of roll authority
while the vehicle also pitches, and in the closed loop on ``paper-accel-error`` that small loss made the NMPC
oscillate between 3 and 11 m after 110 s, 0.92 retention instead of 1.00: docs/nmpc.md.)

Cost over ``k + 1 ... k + P`` (P = N, the control horizon is the whole horizon): per axis the weights ``Q``
on ``[e, de, int e]`` (x, y: the footprint centre is the point under the vehicle, Assumption 1) and ``Q_z``
(the altitude preference: ``h_pref`` above the target, low), plus ``R |e_a|^2`` (input effort, as in eq. 49)
and the exact L1 penalty ``rho * sum(s) + SLACK_CURVATURE / 2 * sum(s^2)`` on the slacks of the footprint
constraint

    |x_b| <= (z - z_mt) tan(fov_x / 2) - margin_x + s_x,   |y_b| <= ... + s_y,   s >= 0,

with ``x_b, y_b`` the target offset in the body-yawed camera frame (sim/camera.py) and the margin from the
error bounds (:func:`footprint_margins`).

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

#: Curvature of the slack penalty: it makes every QP's Hessian positive definite and leaves the penalty
#: exact (``s^2`` has zero slope at ``s = 0``); where a slack is used, it moves the effective weight from
#: ``rho`` to ``rho + 1e-4 s``.
SLACK_CURVATURE = 1e-4
#: Parameter vector layout: r (x, y, z), v (x, y, z), i (x, y, z), a_mt_hat (x, y, z), psi, h_pref.
N_PARAM = 14
#: Constraint rows per step: 4 footprint, 2 pitch (linear), 2 roll (nonlinear, concave), 1 thrust (convex);
#: stage-major.
ROWS = 9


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

    def clip(self, w: np.ndarray) -> np.ndarray:
        """A yaw-frame thrust vector moved into the input set of the module docstring: ``w_z`` into
        ``[f_min, f_max]``, then ``w_x`` and ``w_y`` into their tilt rows at that ``w_z``, then pulled back
        radially onto ``|w| <= f_max`` (which keeps the tilt rows and ``w_z >= f_min``, as in the real-time
        iteration). Clipping ``[f, phi, theta]`` instead would turn a command below free fall (``w_z < 0``)
        into full thrust at the tilt limit."""
        wx, wy, wz = (float(v) for v in w)
        wz = min(max(wz, self.f_min), self.f_max)
        wx = float(np.clip(wx, -math.tan(self.theta_max) * wz, math.tan(self.theta_max) * wz))
        lim_y = math.tan(self.phi_max) * math.hypot(wx, wz)
        out = np.array([wx, float(np.clip(wy, -lim_y, lim_y)), wz])
        return out * min(1.0, self.f_max / float(np.linalg.norm(out)))

    def thrust_box(self) -> tuple[list[float], list[float]]:
        """Simple bounds on ``w``: ``w_z`` within ``[f_min, f_max]``, and the (redundant) widest ``w_x, w_y``."""
        sx, sy = math.sin(self.theta_max), math.sin(self.phi_max)
        return [-sx * self.f_max, -sy * self.f_max, self.f_min], [sx * self.f_max, sy * self.f_max, self.f_max]


def footprint_margins(bounds: ErrorBounds, tan_half: tuple[float, float], extra: float = 0.0) -> tuple[float, float]:
    """Margins of the footprint constraint, m, from the error bounds of eq. (10).

    The measured lateral offset is off by at most ``Delta_x = d_x^uav + d_x^mt`` (likewise y) and the
    measured height by at most ``Delta_z = d_z^uav + d_z^mt``, so ``|x_b| + Delta_x <= (h - Delta_z) tan``
    keeps the true target inside: ``margin_x = Delta_x + Delta_z tan(fov_x / 2)`` (+ ``extra``). The
    camera yaws with the body, and the errors are a box in world axes: in the camera's axes at yaw psi the
    worst lateral error is ``|cos psi| Delta_x + |sin psi| Delta_y``, at most ``hypot(Delta_x, Delta_y)``,
    which both rows use (``max(Delta_x, Delta_y)``, used before round five's review, fell short by up to
    0.06 m at 30-60 degrees with Table 3's bounds).
    """
    d_xy = math.hypot(bounds.uav[0] + bounds.mt[0], bounds.uav[1] + bounds.mt[1])
    d_z = bounds.delta_z
    return d_xy + d_z * tan_half[0] + extra, d_xy + d_z * tan_half[1] + extra


def acceleration(u: ca.SX, psi: ca.SX, g: float) -> ca.SX:
    """Eq. (6): the translational acceleration ``[a_x, a_y, a_z]`` of thrust ``u[0]`` and tilt ``u[1:3]``."""
    f, phi, theta = u[0], u[1], u[2]
    cphi, sphi, cth, sth = ca.cos(phi), ca.sin(phi), ca.cos(theta), ca.sin(theta)
    c, s = ca.cos(psi), ca.sin(psi)
    return f * ca.vertcat(cphi * sth * c + sphi * s, cphi * sth * s - sphi * c, cphi * cth) - ca.vertcat(0, 0, g)


def inputs_for(a: np.ndarray, psi: float, g: float) -> np.ndarray:
    """The inverse of :func:`acceleration`: ``[f, phi, theta]`` giving acceleration ``a`` (eq. 54's map)."""
    c, s = math.cos(psi), math.sin(psi)
    ax, ay, az = (float(v) for v in a)
    return inputs_of(np.array([c * ax + s * ay, -s * ax + c * ay, az + g]))


def inputs_of(w: np.ndarray) -> np.ndarray:
    """``[f, phi, theta]`` of a yaw-frame thrust vector ``w = f [c_phi s_theta, -s_phi, c_phi c_theta]``."""
    wx, wy, wz = (float(v) for v in w)
    return np.array([math.sqrt(wx * wx + wy * wy + wz * wz), math.atan2(-wy, math.hypot(wx, wz)),
                     math.atan2(wx, wz)])


def yawed(v: ca.SX, c: ca.SX, s: ca.SX) -> ca.SX:
    """``R_z(psi)' v`` of a 3-vector (world to yaw frame), with ``c, s = cos psi, sin psi``."""
    return ca.vertcat(c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2])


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
        ``x`` (``[w_0 ... w_{P-1}, s_1 ... s_P]``: 3P yaw-frame thrust vectors then 2P slacks), ``p``, ``f``,
        ``g`` (:data:`ROWS` rows <= 0 per step, stage-major).
    qp_data : casadi.Function
        ``(x0, p, lam_g) -> (h, g, a, uba)``: the QP of one SQP step at ``x0`` (multipliers ``lam_g``) in
        absolute variables, ``min 1/2 x'hx + g'x  s.t.  a x <= uba`` (the rows linearised at ``x0``: exact but
        for the roll and thrust rows).
    hess_lag : casadi.Function
        The same Hessian in CasADi's ``hess_lag`` form, for ``sqpmethod``.
    predict : casadi.Function
        ``(x, p) -> (r[3, P], footprint slack-free margins[2, P], e_a[3, P])``, ``r`` and ``e_a`` in the world.
    """

    def __init__(self, Ts: float, P: int, Q: tuple[float, float, float], Q_z: tuple[float, float, float], R: float,
                 tan_half: tuple[float, float], margins: tuple[float, float], limits: InputLimits, g: float,
                 rho: float) -> None:
        self.Ts, self.P, self.limits, self.g = Ts, P, limits, g
        self.tan_half, self.margins = tan_half, margins
        W, S, p = ca.SX.sym("W", 3, P), ca.SX.sym("S", 2, P), ca.SX.sym("p", N_PARAM)
        c, s = ca.cos(p[12]), ca.sin(p[12])
        z = ca.vertcat(yawed(p[0:3], c, s), yawed(p[3:6], c, s), yawed(p[6:9], c, s), p[13])  # yaw frame
        # The dynamics are linear in the relative accelerations: residuals and positions are affine maps
        # of (z, e_a), taken from the recursion once (as numbers).
        res_z, res_e, pos_z, pos_e = _linear_maps(Ts, P, Q, Q_z, R)
        EA = ca.vec(W - ca.repmat(ca.vertcat(0, 0, g) + yawed(p[9:12], c, s), 1, P))
        self.x = ca.vertcat(ca.vec(W), ca.vec(S))
        residual = ca.mtimes(ca.DM(res_z), z) + ca.mtimes(ca.DM(res_e), EA)
        r = ca.reshape(ca.mtimes(ca.DM(pos_z), z) + ca.mtimes(ca.DM(pos_e), EA), 3, P)  # r_b: yaw frame
        room = ca.vertcat(r[2, :] * tan_half[0] - margins[0], r[2, :] * tan_half[1] - margins[1])
        t_phi, t_theta = math.tan(limits.phi_max), math.tan(limits.theta_max)
        norm = ca.sqrt(ca.sum1(W ** 2))
        n_xz = ca.sqrt(W[0, :] ** 2 + W[2, :] ** 2)  # f cos(phi)
        rows = ca.vertcat(r[0, :] - room[0, :] - S[0, :], -r[0, :] - room[0, :] - S[0, :],
                          r[1, :] - room[1, :] - S[1, :], -r[1, :] - room[1, :] - S[1, :],
                          W[0, :] - t_theta * W[2, :], -W[0, :] - t_theta * W[2, :],
                          W[1, :] - t_phi * n_xz, -W[1, :] - t_phi * n_xz, norm - limits.f_max)
        cost = ca.sumsqr(residual) + rho * ca.sum1(ca.vec(S)) + SLACK_CURVATURE / 2 * ca.sumsqr(S)
        g_rows = ca.vec(rows)
        self.nlp = {"x": self.x, "p": p, "f": cost, "g": g_rows}
        cost_hessian = ca.DM(ca.blockcat([[ca.DM(2.0 * res_e.T @ res_e), ca.DM(3 * P, 2 * P)],
                                          [ca.DM(2 * P, 3 * P), SLACK_CURVATURE * ca.DM.eye(2 * P)]]))
        lam, lam_f = ca.SX.sym("lam_g", ROWS * P), ca.SX.sym("lam_f")
        # The Hessian of the SQPs: the cost's plus the thrust rows' curvature (convex; the multipliers clipped
        # at 0), without the roll rows' (concave): positive definite, every QP convex.
        lam_thrust = ca.fmax(ca.reshape(lam, ROWS, P)[ROWS - 1, :], 0)
        rows_hessian = ca.hessian(ca.dot(ca.vec(lam_thrust), ca.vec(norm)), self.x)[0]
        hess = ca.SX(cost_hessian) + rows_hessian
        jac = ca.jacobian(g_rows, self.x)
        grad = ca.jacobian(cost, self.x).T
        self.hess_lag = ca.Function("nlp_hess_l", [self.x, p, lam_f, lam],
                                    [lam_f * ca.SX(cost_hessian) + rows_hessian],
                                    ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
        self.qp_data = ca.Function("nmpc_qp", [self.x, p, lam],
                                   [hess, grad - ca.mtimes(hess, self.x), jac, ca.mtimes(jac, self.x) - g_rows],
                                   ["x0", "p", "lam_g"], ["h", "g", "a", "uba"])
        margin = room - ca.vertcat(ca.fabs(r[0, :]), ca.fabs(r[1, :]))
        back = ca.horzcat(*(yawed(r[:, k], c, -s) for k in range(P)))  # to the world frame
        ea = ca.reshape(EA, 3, P)
        ea_world = ca.horzcat(*(yawed(ea[:, k], c, -s) for k in range(P)))
        self.predict = ca.Function("nmpc_predict", [self.x, p], [back, margin, ea_world],
                                   ["x", "p"], ["r", "margin", "e_a"])
        lo, hi = limits.thrust_box()
        self.lbx = np.concatenate([np.tile(lo, P), np.zeros(2 * P)])
        self.ubx = np.concatenate([np.tile(hi, P), np.full(2 * P, np.inf)])
        self.ubg = np.zeros(ROWS * P)
        self.hover = np.array([0.0, 0.0, g])

    @property
    def nx(self) -> int:
        return int(self.x.shape[0])

    def guess(self, plan: np.ndarray) -> np.ndarray:
        """A primal start from a (P, 3) plan of yaw-frame thrust vectors, slacks zero."""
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
