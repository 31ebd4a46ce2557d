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
import numpy as np

from .models.error_dynamics import ErrorModel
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
        self.params = params
        m, g, k1 = params.m, params.g, params.thrust_gain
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


class AttitudeController:
    """The rotational loop: MPC on each angle's error model (eq. 45-51) and eq. (55), then eq. (37).

    Holds the integral states ``int (eta - eta_r)``. Call :meth:`step` once per control period.

    Parameters
    ----------
    params : QuadrotorParams
    mpc : LinearMPC
        MPC of the rotational error model (shared by the three angles, as in Table 2).
    """

    def __init__(self, params: QuadrotorParams, mpc: LinearMPC) -> None:
        self.fl = FeedbackLinearisation(params)
        self.mpc = mpc
        self.Ts = mpc.model.Ts
        self._k = mpc.gain[0]  # first move of eq. (51), applied to each angle
        self.integral = np.zeros(3)

    @classmethod
    def from_tuning(cls, params: QuadrotorParams, Ts: float, P: int | str, N: int | str, Q: object, R: object,
                    discretization: str = "exact") -> AttitudeController:
        """Build the MPC from a tuning (Table 2 columns) and wrap it."""
        return cls(params, LinearMPC(ErrorModel(Ts, discretization), P, N, Q, R))

    def step(self, x: np.ndarray, eta_ref: np.ndarray, deta_ref: np.ndarray, a_ref: np.ndarray,
             u_z: float) -> np.ndarray:
        """Motor voltages (unclipped) for state ``x`` and attitude references.

        Parameters
        ----------
        x : numpy.ndarray, shape (12,)
            Measured state.
        eta_ref, deta_ref, a_ref : numpy.ndarray, shape (3,)
            Reference angles, rates and angular accelerations ``[phi_r, theta_r, psi_r]`` (eq. 42).
        u_z : float
            Total thrust input from eq. (38).
        """
        angles = x[[PHI, THETA, PSI]]
        rates = x[[DPHI, DTHETA, DPSI]]
        e = angles - eta_ref
        de = rates - deta_ref
        a_des = a_ref + self._k[0] * e + self._k[1] * de + self._k[2] * self.integral  # eq. (55)
        self.integral = self.integral + self.Ts * e
        u_rot = np.asarray(self.fl.attitude_inputs(a_des, rates)).ravel()
        return np.asarray(self.fl.motors(np.append(u_rot, u_z))).ravel()
