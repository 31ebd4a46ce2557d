"""Feedback linearisation, attitude references and the attitude loop: eq. (37), (38), (54), (55).

With the corrections of docs/paper-notes.md:

* eq. (37): ``u_theta`` uses ``a2`` (printed ``a3``) and ``u_psi`` uses ``a3`` (printed ``a5``);
  ``c_i = b_i k1`` (never defined in the paper), with ``b3 = c_yaw / Izz``.
* eq. (38): ``u_z = sum(v_i)``, so ``u_z = m (g + a_z) / (k1 cos(phi) cos(theta))``.
* eq. (54): the denominator of ``u_z`` is ``cos(phi) cos(theta)`` (printed ``cos(phi) sin(theta)``); the
  references use the thrust magnitude ``k1 u_z / m = |a_des + g e_z|``, which is what eq. (54) gives once
  the attitude has reached its reference (eq. 54 with the current attitude is circular).
"""

from __future__ import annotations

import casadi as ca

from .models.quadrotor import DPHI, DPSI, DTHETA, MIXING_INV, PHI, PSI, THETA, QuadrotorParams
from .mpc import LinearMPC


class FeedbackLinearisation:
    """The maps of eq. (37), (38) and (54) as CasADi Functions for one vehicle.

    Attributes
    ----------
    attitude_inputs : casadi.Function
        ``(a_eta[3], rates[3]) -> [u_phi, u_theta, u_psi]``, eq. (37); ``rates = [dphi, dtheta, dpsi]``.
    thrust : casadi.Function
        ``(a_z, phi, theta) -> u_z``, eq. (38).
    attitude_reference : casadi.Function
        ``(a_des[3] = [a_x, a_y, a_z], psi) -> [phi_r, theta_r, u_z]``, eq. (54), with ``phi_r`` and
        ``theta_r`` clipped to the attitude limits.
    motors : casadi.Function
        ``u[4] = [u_phi, u_theta, u_psi, u_z] -> v[4] = T^-1 u`` (unclipped).
    """

    def __init__(self, params: QuadrotorParams) -> None:
        m, g, k1 = params.m, params.g, params.k1
        a1, a2, a3 = params.a
        c1, c2, c3 = params.c
        a_eta, rates = ca.SX.sym("a_eta", 3), ca.SX.sym("rates", 3)
        p, q, r = rates[0], rates[1], rates[2]
        self.attitude_inputs = ca.Function(
            "fl_attitude", [a_eta, rates],
            [ca.vertcat((a_eta[0] - a1 * q * r) / c1, (a_eta[1] - a2 * p * r) / c2,
                        (a_eta[2] - a3 * p * q) / c3)], ["a_eta", "rates"], ["u_rot"])
        a_z, phi, theta = ca.SX.sym("a_z"), ca.SX.sym("phi"), ca.SX.sym("theta")
        self.thrust = ca.Function("fl_thrust", [a_z, phi, theta],
                                  [m * (g + a_z) / (k1 * ca.cos(phi) * ca.cos(theta))],
                                  ["a_z", "phi", "theta"], ["u_z"])
        a_des, psi = ca.SX.sym("a_des", 3), ca.SX.sym("psi")
        ax, ay = a_des[0], a_des[1]
        f = ca.sqrt(ax**2 + ay**2 + (a_des[2] + g) ** 2)  # k1 u_z / m
        s_phi = (ax * ca.sin(psi) - ay * ca.cos(psi)) / f
        s_theta = (ax * ca.cos(psi) + ay * ca.sin(psi)) / ca.sqrt(f**2 - (ax * ca.sin(psi) - ay * ca.cos(psi)) ** 2)
        lim_phi, lim_theta, _ = params.attitude_limits
        phi_r = ca.fmin(ca.fmax(ca.asin(ca.fmin(ca.fmax(s_phi, -1), 1)), -lim_phi), lim_phi)
        theta_r = ca.fmin(ca.fmax(ca.asin(ca.fmin(ca.fmax(s_theta, -1), 1)), -lim_theta), lim_theta)
        self.attitude_reference = ca.Function("fl_reference", [a_des, psi], [ca.vertcat(phi_r, theta_r, m * f / k1)],
                                              ["a_des", "psi"], ["ref"])
        u = ca.SX.sym("u", 4)
        self.motors = ca.Function("mixing_inverse", [u], [ca.mtimes(ca.DM(MIXING_INV), u)], ["u"], ["v"])


def attitude_step(params: QuadrotorParams, mpc: LinearMPC) -> ca.Function:
    """One period of the rotational loop as a CasADi Function: eq. (55), (37), (38) and the mixing inverse.

    ``(x[12], integral[3], eta_r[3], deta_r[3], ddeta_r[3], a_z) -> (v_raw[4], integral_next[3])``

    Each angle's error state ``[eta - eta_r, deta - deta_r, int (eta - eta_r)]`` gets the first move of
    the rotational MPC (eq. 51), ``a_eta = ddeta_r + E*`` (eq. 55); eq. (37) turns it into ``u_phi, u_theta,
    u_psi``, eq. (38) gives ``u_z`` from ``a_z`` and the current attitude, and ``T^-1`` the motor voltages
    (not yet clipped to [0, 1]). The integral is advanced by ``Ts (eta - eta_r)``.
    """
    fl = FeedbackLinearisation(params)
    k = mpc.gain[0]
    ts = mpc.model.Ts
    x = ca.SX.sym("x", 12)
    integral, eta_r, deta_r, ddeta_r = (ca.SX.sym(n, 3) for n in ("integral", "eta_r", "deta_r", "ddeta_r"))
    a_z = ca.SX.sym("a_z")
    angles = ca.vertcat(x[PHI], x[THETA], x[PSI])
    rates = ca.vertcat(x[DPHI], x[DTHETA], x[DPSI])
    e = angles - eta_r
    a_eta = ddeta_r + k[0] * e + k[1] * (rates - deta_r) + k[2] * integral  # eq. (55)
    u = ca.vertcat(fl.attitude_inputs(a_eta, rates), fl.thrust(a_z, x[PHI], x[THETA]))
    return ca.Function("attitude_step", [x, integral, eta_r, deta_r, ddeta_r, a_z],
                       [fl.motors(u), integral + ts * e],
                       ["x", "integral", "eta_r", "deta_r", "ddeta_r", "a_z"], ["v_raw", "integral_next"])
