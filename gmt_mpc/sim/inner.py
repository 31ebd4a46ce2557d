"""The inner loop, compiled: one guidance period of attitude control and plant, as one CasADi Function.

Per control step (``T_eta``): the attitude references pass through the reference filter (pole
``rotational.alpha``), the rotational MPC and feedback linearisation give the motor voltages
(:func:`~gmt_mpc.control.attitude_step`), the voltages are clipped to [0, 1] (eq. 3), the plant advances by
RK4 with the disturbance held, and the true camera footprint is checked. The attitude references come
from eq. (54) once per guidance period. One SX graph for the whole period lets CasADi evaluate it in one
call, which is what makes the closed loop fast.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..build import rotational_mpc
from ..config import Scenario
from ..control import FeedbackLinearisation, attitude_step
from ..guidance import ReferenceFilter
from ..models.quadrotor import PSI, QuadrotorParams, rk4_step
from .camera import footprint
from .record import CONTROL_COLUMNS

#: Order of the attitude reference filter (3: d2eta_r without feed-through of the raw reference).
FILTER_ORDER = 3


def state_size() -> int:
    """Size of the inner controller state: 3 integrals + 3 filters of FILTER_ORDER stages."""
    return 3 + 3 * FILTER_ORDER


def period_function(scenario: Scenario, params: QuadrotorParams) -> ca.Function:
    """One guidance period of the inner loop.

    ``(x[12], s[state_size()], cmd[4] = [a_x, a_y, a_z, psi_r], W[6, n], TP[3, n]) -> (x_end, s_end, LOG[23, n])``

    with ``n`` control steps per guidance period, ``W`` the disturbances and ``TP`` the true target
    positions ``[x_mt, y_mt, z_mt]`` at each control step. ``LOG`` rows are
    :data:`~gmt_mpc.sim.record.CONTROL_COLUMNS`, logged at
    the start of each step (the state) and over it (the voltages).
    """
    rates = scenario.rates
    n = rates.steps_per_guidance
    h = 1.0 / rates.control_hz
    step_att = attitude_step(params, rotational_mpc(scenario))
    plant = rk4_step(params, h / rates.plant_substeps)
    view = footprint(scenario.camera)
    fl = FeedbackLinearisation(params)
    flt = ReferenceFilter(scenario.rotational.alpha, h, order=FILTER_ORDER)
    ad, bd = ca.DM(flt.Ad), ca.DM(flt.Bd)

    x0 = ca.SX.sym("x", 12)
    s0 = ca.SX.sym("s", state_size())
    cmd = ca.SX.sym("cmd", 4)
    w_seq = ca.SX.sym("W", 6, n)
    tp_seq = ca.SX.sym("TP", 3, n)
    ref = fl.attitude_reference(cmd[:3], x0[PSI])  # eq. (54) at the start of the period
    raw = ca.vertcat(ref[0], ref[1], cmd[3])
    x, integral = x0, s0[:3]
    filters = [s0[3 + FILTER_ORDER * i: 3 + FILTER_ORDER * (i + 1)] for i in range(3)]
    logs = []
    for k in range(n):
        outs = [flt.derivatives(ca.vertsplit(filters[i]), raw[i]) for i in range(3)]
        eta_r, deta_r, ddeta_r = (ca.vertcat(*(o[j] for o in outs)) for j in range(3))
        v_raw, integral = step_att(x, integral, eta_r, deta_r, ddeta_r, cmd[2])
        v = ca.fmin(ca.fmax(v_raw, 0), 1)
        saturated = ca.logic_or(ca.mmax(v_raw) > 1, ca.mmin(v_raw) < 0)
        logs.append(ca.vertcat(x, v_raw, saturated, view(x, tp_seq[:, k]), eta_r))
        for _ in range(rates.plant_substeps):
            x = plant(x, v, w_seq[:, k])
        filters = [ca.mtimes(ad, filters[i]) + bd * raw[i] for i in range(3)]
    s_end = ca.vertcat(integral, *filters)
    return ca.Function("inner_period", [x0, s0, cmd, w_seq, tp_seq], [x, s_end, ca.horzcat(*logs)],
                       ["x", "s", "cmd", "W", "TP"], ["x_end", "s_end", "log"])


class ReferencePeriod:
    """The same period as :func:`period_function`, evaluated step by step from Python.

    Each control step calls :func:`~gmt_mpc.control.attitude_step`, the footprint and the RK4 plant as
    separate CasADi Functions and runs the reference filters in numpy. It is the uncompiled baseline of
    the closed-loop benchmark and an independent check of the compiled graph.
    """

    def __init__(self, scenario: Scenario, params: QuadrotorParams) -> None:
        rates = scenario.rates
        h = 1.0 / rates.control_hz
        self.n, self.substeps = rates.steps_per_guidance, rates.plant_substeps
        self.step_att = attitude_step(params, rotational_mpc(scenario))
        self.plant = rk4_step(params, h / rates.plant_substeps)
        self.view = footprint(scenario.camera)
        self.fl = FeedbackLinearisation(params)
        self.flt = ReferenceFilter(scenario.rotational.alpha, h, order=FILTER_ORDER)

    def __call__(self, x: np.ndarray, s: np.ndarray, cmd: np.ndarray, W: np.ndarray, TP: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x_end, s_end, log)`` as :func:`period_function` (``W``: (6, n), ``TP``: (3, n))."""
        ref = np.array(self.fl.attitude_reference(cmd[:3], x[PSI])).ravel()
        raw = np.array([ref[0], ref[1], cmd[3]])
        integral = s[:3].copy()
        filters = s[3:].reshape(3, FILTER_ORDER).copy()
        log = np.zeros((len(CONTROL_COLUMNS), self.n))
        for k in range(self.n):
            outs = [self.flt.derivatives(filters[i], raw[i]) for i in range(3)]
            eta_r, deta_r, ddeta_r = (np.array([o[j] for o in outs]) for j in range(3))
            v_raw, integral = (np.array(o).ravel() for o in self.step_att(x, integral, eta_r, deta_r, ddeta_r,
                                                                          cmd[2]))
            saturated = float(v_raw.max() > 1 or v_raw.min() < 0)
            log[:, k] = np.concatenate([x, v_raw, [saturated], np.array(self.view(x, TP[:, k])).ravel(), eta_r])
            for _ in range(self.substeps):
                x = np.array(self.plant(x, np.clip(v_raw, 0.0, 1.0), W[:, k])).ravel()
            filters = filters @ self.flt.Ad.T + np.outer(raw, self.flt.Bd)
        return x, np.concatenate([integral, filters.ravel()]), log


def initial_state(eta_ref: tuple[float, float, float]) -> list[float]:
    """Inner controller state at rest: zero integrals, each filter resting at its reference."""
    return [0.0, 0.0, 0.0, *(r for r in eta_ref for _ in range(FILTER_ORDER))]
