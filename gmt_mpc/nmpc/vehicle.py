"""The ``nmpc-fov`` vehicle: the nonlinear MPC of :mod:`gmt_mpc.nmpc.ocp` as the translational controller.

It measures as the paper's vehicles do (eq. 9-10, with the same hold of a missing fix), solves the OCP from
the measured relative state, the integrals of its errors and the target-acceleration estimate (eq. 53), and
returns the desired accelerations of its first input (eq. 6); the inner loop turns them back into the same
thrust and tilt (eq. 54). It flies on the same exogenous sequences and the same inner attitude loop as the
other vehicles (:func:`gmt_mpc.sim.loop.make_vehicle`).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .. import guidance
from ..config import Scenario
from ..guidance import ErrorBounds
from ..models.quadrotor import DX, DY, DZ, PSI, X, Y, Z
from ..mpc import LinearMPC
from ..qp.problem import QPStatus
from ..sim.record import guidance_row, status_code
from ..sim.vehicle import VehicleGuidance
from .ocp import FovOCP, InputLimits, acceleration, footprint_margins, inputs_of
from .solver import NMPCSolver


def build_ocp(scenario: Scenario) -> FovOCP:
    """The OCP of the scenario's ``[nmpc]`` table, camera, error bounds and input limits."""
    from .._validate import horizon_steps

    nm, g = scenario.nmpc, scenario.guidance
    Ts = 1.0 / scenario.rates.guidance_hz
    tan_half = tuple(math.tan(math.radians(a) / 2) for a in scenario.camera.fov_deg)
    margins = footprint_margins(ErrorBounds(g.bound_uav_m, g.bound_mt_m), tan_half, nm.margin_m)
    return FovOCP(Ts, horizon_steps("nmpc.horizon", nm.horizon, Ts), nm.Q, nm.Q_z, nm.R, tan_half, margins,
                  InputLimits.from_scenario(scenario), scenario.quadrotor.g, nm.slack_penalty)


def preferred_height(scenario: Scenario, z0_above: float) -> float:
    """``nmpc.height_m``, with ``"z0"`` read as the guidance's ``z_0 - z_mt_hat``."""
    h = scenario.nmpc.height_m
    return z0_above if h == "z0" else float(h)


class NMPCVehicle(VehicleGuidance):
    """Guidance of the ``nmpc-fov`` vehicle, with :class:`~gmt_mpc.sim.loop.VehicleGuidance`'s interface.

    ``qp_calls`` stays empty (it calls no eq.-50 QP). The integrals of the errors are advanced as the
    linear loops advance theirs (``Ts * e``); the NMPC's commands are within the tilt limits, so no
    anti-windup is needed.
    """

    def __init__(self, scenario: Scenario, mpc: LinearMPC) -> None:
        super().__init__(scenario, False, mpc)
        from .._validate import horizon_steps

        self.ocp = build_ocp(scenario)
        self.mpc = mpc
        nm = scenario.nmpc
        self.z_integral = nm.Q_z[2] > 0
        safe = self.linear_move if nm.safe_input == "linear-mpc" else None  # None: the solver's hover input
        self.solver = NMPCSolver(self.ocp, nm.solver, nm.settings, nm.deadline_fraction * self.Ts, nm.max_iter,
                                 nm.tolerance, nm.jit, nm.fallback,
                                 horizon_steps("nmpc.plan_max_age", nm.plan_max_age, self.Ts), safe)
        self.h_pref = preferred_height(scenario, self.z0_above)
        self._fix: tuple[float, ...] | None = None
        u, psi = ca.SX.sym("u", 3), ca.SX.sym("psi")
        self._accel = ca.Function("nmpc_accel", [u, psi], [acceleration(u, psi, self.g)])

    def linear_move(self, p: np.ndarray) -> np.ndarray:
        """The safe input ``"linear-mpc"``: per axis the linear MPC's first move (eq. 51) on the measured errors
        ``[e, de, int e]`` of the NMPC's parameter ``p``, plus ``a_mt_hat`` (eq. 52-53), as thrust and tilt
        (eq. 54's map) moved into the input set (:meth:`InputLimits.clip`). The altitude integral is left out
        when the NMPC does not weigh it (``nmpc.Q_z[2] = 0``, the default): nothing holds it down while the
        NMPC flies (the constraint keeps the vehicle above its preference), so it holds the NMPC's history,
        not the present error."""
        e = (p[0], p[1], p[2] - p[13])
        i = (p[6], p[7], p[8] if self.z_integral else 0.0)
        e_a = [float(self.mpc.solve([e[k], p[3 + k], i[k]])[0]) for k in range(3)]
        c, s = math.cos(p[12]), math.sin(p[12])
        a = np.add(e_a, p[9:12])
        return inputs_of(self.ocp.limits.clip(np.array([c * a[0] + s * a[1], -s * a[0] + c * a[1], a[2] + self.g])))

    def _measure(self, x: np.ndarray, target: np.ndarray, nu: np.ndarray, nm: np.ndarray
                 ) -> tuple[tuple[float, ...], bool]:
        """Eq. (10)'s fix ``(z, x, y, z_mt, x_mt, y_mt)``, or the last valid one when it is missing (``held``;
        before the first fix, the truth), as :func:`~gmt_mpc.sim.vehicle.guidance_law` does."""
        fix = (x[Z] + nu[2], x[X] + nu[0], x[Y] + nu[1], target[Z] + nm[2], target[X] + nm[0], target[Y] + nm[1])
        if all(map(math.isfinite, fix)):
            self._fix = fix
            return fix, False
        if self._fix is None:
            self._fix = (x[Z], x[X], x[Y], target[Z], target[X], target[Y])
        return self._fix, True

    def step(self, t: float, x: np.ndarray, target: np.ndarray, a_mt: np.ndarray, nu: np.ndarray,
             nm: np.ndarray, da: np.ndarray, row: np.ndarray) -> tuple[float, float, float]:
        """Desired accelerations ``(a_x, a_y, a_z)`` of the NMPC's first input (eq. 6); fills the log ``row``."""
        (z_hat, x_hat, y_hat, zm_hat, xm_hat, ym_hat), held = self._measure(x, target, nu, nm)
        r = (x_hat - xm_hat, y_hat - ym_hat, z_hat - zm_hat)  # eq. (9)
        v = (x[DX] - target[DX], x[DY] - target[DY], x[DZ] - target[DZ])
        a_hat = (a_mt[0] + da[0], a_mt[1] + da[1], a_mt[2] + da[2])  # eq. (53)
        p = np.array([*r, *v, self.ix, self.iy, self.iz, *a_hat, x[PSI], self.h_pref])
        move = self.solver.step(p)
        a_x, a_y, a_z = (float(c) for c in np.array(self._accel(move.u, x[PSI])).ravel())
        e_x, e_y, e_z = r[0], r[1], r[2] - self.h_pref
        for i, e in enumerate((e_x, e_y, e_z)):  # the integrals, in the state's first three entries
            self.state[i] += self.Ts * e
        z_0 = zm_hat + self.z0_above
        z_r_law = guidance.z_reference(e_x, e_y, z_0)  # eq. (20), for gamma: the same criterion as Quad1's
        none = status_code(QPStatus.NONE)
        nan = math.nan
        guidance_row(row, t=t, gamma=guidance.gamma(z_hat - z_r_law, self.eps),
                     **{"lambda": guidance.lam(z_hat - z_0, e_x, e_y, self.eps)},
                     e_x=e_x, e_y=e_y, e_z=e_z, de_x=v[0], de_y=v[1], de_z=v[2], z_hat=z_hat, z_r_law=z_r_law,
                     z_r=zm_hat + self.h_pref, z_0=z_0, fallback=0.0, qp_status=none,
                     slack=float(np.max(self.solver.slack, initial=0.0)), qp_us=nan, a_x=a_x, a_y=a_y, a_z=a_z,
                     held=float(held), qp_status_x=none, qp_status_y=none, u_min_z=nan, u_max_z=nan, u_min_x=nan,
                     u_max_x=nan, u_min_y=nan, u_max_y=nan, nlp_us=move.solve_us, nlp_iter=float(move.iterations),
                     nlp_status=float(move.outcome))
        return a_x, a_y, a_z
