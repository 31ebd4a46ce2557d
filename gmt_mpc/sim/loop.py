"""The multi-rate closed loop (§5): guidance at ``rates.guidance_hz``, the compiled inner loop in between.

At each guidance step every vehicle measures (eq. 9-10), computes its altitude reference (eq. 20 for
``proposed``, eq. 29 for ``fixed-altitude``) through the reference filter, runs the translational MPC
(eq. 51, with the QP of eq. 50 for the altitude when the closed form breaks e_z >= -epsilon) and forms the
desired accelerations (eq. 52). The inner loop then runs one guidance period for all vehicles in one call.
The vehicles share the target, disturbance and sensor sequences.
"""

from __future__ import annotations

import math
import sys
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from .. import _validate as v_
from ..build import check, translational_mpc, z0_above_target_m
from ..config import Scenario
from ..errors import LemmaWarning, SimulationError
from ..guidance import ReferenceFilter
from ..models.quadrotor import DX, DY, DZ, PHI, STATE_NAMES, THETA, X, Y, Z
from ..mpc import LinearMPC, parameter
from ..qp import validate
from .exogenous import Exogenous, generate
from .inner import FILTER_ORDER, LOG_ROWS, ReferencePeriod, initial_state, period_function

#: Columns of the per-guidance-step log of each vehicle.
GUIDANCE_COLUMNS = ("t", "gamma", "lambda", "e_x", "e_y", "e_z", "de_x", "de_y", "de_z", "z_hat", "z_r_law",
                    "z_r", "z_0", "fallback", "qp_status", "slack", "qp_us", "a_x", "a_y", "a_z", "held")
#: ``qp_status`` codes: no QP; optimal; infeasible (slack); the backend raised; its answer failed
#: validation; it missed the guidance deadline. The last three fall back to the exact solver.
QP_NONE, QP_OPTIMAL, QP_INFEASIBLE, QP_FAILED, QP_INVALID, QP_LATE = 0, 1, 2, 3, 4, 5
#: Attitude beyond which the plant counts as diverged (the vehicle has flipped), rad.
DIVERGED_TILT = math.pi / 2
#: Distance from the target beyond which the plant counts as diverged, m.
DIVERGED_RANGE = 1e4


class VehicleGuidance:
    """Guidance and translational control of one vehicle (its integral states and reference filter).

    Parameters
    ----------
    scenario : Scenario
    adjust : bool
        True for the proposed law (eq. 20), False for the fixed-altitude baseline (eq. 29).
    mpc : LinearMPC
        The translational MPC.
    """

    def __init__(self, scenario: Scenario, adjust: bool, mpc: LinearMPC) -> None:
        tr = scenario.translational
        self.adjust = adjust
        self.mpc = mpc
        self.k = tuple(float(c) for c in mpc.gain[0])
        self.Ts = 1.0 / scenario.rates.guidance_hz
        self.eps = scenario.guidance.epsilon_m
        self.z0_above = z0_above_target_m(scenario)  # z_0 = z_mt_hat + this (Lemma 1 or Table 3)
        self.rule = tr.fallback_rule
        self.backend = mpc.backend(tr.qp_solver, tr.qp_settings)
        self.exact = mpc.backend("exact")
        self.trusted = tr.qp_solver == "exact"  # exact by construction; every other answer is validated
        self.deadline_us = 1e6 / scenario.rates.guidance_hz
        self.alpha = tr.alpha
        self.filter: ReferenceFilter | None = None
        self.ix = self.iy = self.iz = 0.0
        self.qp_calls: list[np.ndarray] = []  #: the parameter x = [e_z state, lower] of every QP call
        self._fix: tuple[float, ...] | None = None  # the last valid position fix (z, x, y, z_mt, x_mt, y_mt)
        self.g = scenario.quadrotor.g
        lim = scenario.quadrotor.attitude_limits
        self.tan_phi, self.tan_theta = math.tan(min(lim[0], 1.5)), math.tan(min(lim[1], 1.5))

    def step(self, t: float, x: np.ndarray, target: np.ndarray, a_mt: np.ndarray, nu: np.ndarray,
             nm: np.ndarray, da: np.ndarray, row: np.ndarray) -> tuple[float, float, float]:
        """Desired accelerations ``(a_x, a_y, a_z)`` (eq. 52); fills ``row`` (GUIDANCE_COLUMNS).

        A missing or non-finite position fix is replaced by the last valid one (before the first, by the
        exact initial positions) and flagged in the ``held`` column.
        """
        fix = (x[Z] + nu[2], x[X] + nu[0], x[Y] + nu[1], target[0] + nm[2], target[2] + nm[0], target[4] + nm[1])
        held = 0.0
        if all(map(math.isfinite, fix)):
            self._fix = fix
        else:
            held = 1.0
            if self._fix is None:
                self._fix = (x[Z], x[X], x[Y], target[0], target[2], target[4])
            fix = self._fix
        z_hat, x_hat, y_hat, zm_hat, xm_hat, ym_hat = fix
        e_x, e_y = x_hat - xm_hat, y_hat - ym_hat  # eq. (9)
        de_x, de_y = x[DX] - target[3], x[DY] - target[5]
        z_0 = zm_hat + self.z0_above
        big, small = max(abs(e_x), abs(e_y)), min(abs(e_x), abs(e_y))
        z_r_law = 2.0 * big + z_0  # eq. (20)
        law = z_r_law if self.adjust else z_0  # eq. (29) for the baseline
        if self.filter is None:
            self.filter = ReferenceFilter(self.alpha, self.Ts, initial=law)
        z_r, dz_r, ddz_r = self.filter.update(law)
        e_z, de_z = z_hat - z_r, x[DZ] - dz_r
        k0, k1, k2 = self.k
        u_x = k0 * e_x + k1 * de_x + k2 * self.ix  # eq. (51), first move
        u_y = k0 * e_y + k1 * de_y + k2 * self.iy
        ez_state = np.array([e_z, de_z, self.iz])
        # Eq. (19) is about the law's z_r (eq. 20), the MPC tracks the filtered one: in the MPC's error
        # coordinates, z_hat - z_r_law >= -epsilon reads e_z >= -epsilon + (z_r_law - z_r).
        lower = -self.eps + (law - z_r)
        fallback, status, slack, qp_us = 0.0, QP_NONE, 0.0, 0.0
        if self.mpc.needs_qp(ez_state, lower, self.rule):
            fallback = 1.0
            u_z, status, slack, qp_us = self._constrained(ez_state, lower)
        else:
            u_z = k0 * e_z + k1 * de_z + k2 * self.iz
        a_x, a_y = a_mt[0] + da[0] + u_x, a_mt[1] + da[1] + u_y  # eq. (52), (53)
        a_z = ddz_r + u_z
        # Anti-windup (the paper is silent): an axis whose command asks for more tilt than the attitude
        # limit allows does not integrate, so a saturated burst does not wind the integral up.
        lift = max(self.g + a_z, 1e-6)
        if abs(a_x) <= self.tan_theta * lift:
            self.ix += self.Ts * e_x
        if abs(a_y) <= self.tan_phi * lift:
            self.iy += self.Ts * e_y
        self.iz += self.Ts * e_z
        gamma = z_hat - z_r_law + self.eps  # Lemma 3 with eq. (20)'s z_r
        lam = z_hat - z_0 + self.eps - 2.0 * small  # Lemma 4 with z_r = z_0
        row[:] = (t, gamma, lam, e_x, e_y, e_z, de_x, de_y, de_z, z_hat, z_r_law, z_r, z_0, fallback, status,
                  slack, qp_us, a_x, a_y, a_z, held)
        return a_x, a_y, a_z

    def _constrained(self, ez_state: np.ndarray, lower: float) -> tuple[float, int, float, float]:
        """First move of the QP (eq. 50), its status code, slack and solve time in microseconds.

        A backend that raises, whose answer fails :func:`~gmt_mpc.qp.validate`, or that takes longer than
        the guidance period is replaced by the exact solver for this step, and the status says which.
        """
        x = parameter(ez_state, lower)
        self.qp_calls.append(x)
        t0 = time.perf_counter_ns()
        try:
            res = self.backend.solve(x)
        except Exception:  # any backend error is reported, never a crash of the run
            res = None
        qp_us = (time.perf_counter_ns() - t0) / 1e3
        if res is None:
            status = QP_FAILED
        elif qp_us > self.deadline_us:
            status = QP_LATE
        elif not self.trusted and not validate(res, self.mpc.constraint_qp.instance(x)).validated:
            status = QP_INVALID
        else:
            return float(res.u[0]), QP_OPTIMAL if res.status == "optimal" else QP_INFEASIBLE, res.slack, qp_us
        res = self.exact.solve(x)
        return float(res.u[0]), status, res.slack, qp_us


@dataclass
class VehicleLog:
    """The logs of one vehicle: control rate (LOG_ROWS) and guidance rate (GUIDANCE_COLUMNS)."""

    control: np.ndarray
    guidance: np.ndarray


@dataclass
class SimResult:
    """A closed-loop run. Logs are truncated to what was computed."""

    scenario: Scenario
    exo: Exogenous
    vehicles: dict[str, VehicleLog]
    steps: int  #: control steps computed
    sim_wall_s: float
    diverged_at_s: float | None = None
    diverged_vehicle: str | None = None
    interrupted: bool = False
    notes: list[str] = field(default_factory=list)
    qp_calls: dict[str, np.ndarray] = field(default_factory=dict)  #: per vehicle, the x of every QP call

    @property
    def t(self) -> np.ndarray:
        """Control-step times of the logged steps, s."""
        return self.exo.t[: self.steps]

    def guidance_frame(self, vehicle: str = "proposed") -> Any:
        """One vehicle's guidance-rate log as a pandas DataFrame (columns: GUIDANCE_COLUMNS)."""
        import pandas as pd

        return pd.DataFrame(self.vehicles[vehicle].guidance, columns=list(GUIDANCE_COLUMNS))

    def control_frame(self, vehicle: str = "proposed") -> Any:
        """One vehicle's control-rate log as a DataFrame: time, state (by name), commands, camera."""
        import pandas as pd

        names = [*STATE_NAMES, *LOG_ROWS[12:]]
        frame = pd.DataFrame(self.vehicles[vehicle].control, columns=names)
        frame.insert(0, "t", self.t)
        return frame


def _diverged(x: np.ndarray, target: np.ndarray) -> bool:
    if not np.all(np.isfinite(x)):
        return True
    if abs(x[PHI]) > DIVERGED_TILT or abs(x[THETA]) > DIVERGED_TILT:
        return True
    return max(abs(x[X] - target[2]), abs(x[Y] - target[4]), abs(x[Z] - target[0])) > DIVERGED_RANGE


ENGINES = ("compiled", "reference")


def simulate(scenario: Scenario, progress: bool | None = None, engine: str = "compiled") -> SimResult:
    """Run the scenario's closed loop for every vehicle in ``scenario.vehicles``.

    Parameters
    ----------
    progress : bool, optional
        Show a progress bar; default: when stderr is a terminal.
    engine : {"compiled", "reference"}
        How the inner loop runs: one compiled CasADi call per guidance period for all vehicles (default),
        or :class:`~gmt_mpc.sim.inner.ReferencePeriod`, step by step from Python (a baseline and a check).

    Returns
    -------
    SimResult
        A diverged run stops at the divergence and an interrupted one (Ctrl-C) at the interruption; both
        keep their logs up to there.
    """
    with warnings.catch_warnings():  # load_scenario has warned already
        warnings.simplefilter("ignore", LemmaWarning)
        check(scenario)
    exo = generate(scenario)
    params = scenario.quadrotor
    names = list(scenario.vehicles)
    nv = len(names)
    mpc = translational_mpc(scenario)
    guid = [VehicleGuidance(scenario, name == "proposed", mpc) for name in names]
    n = scenario.rates.steps_per_guidance
    n_c = exo.w.shape[0]
    n_g = exo.uav_error.shape[0]
    ctrl = np.full((nv, n_c, len(LOG_ROWS)), np.nan)
    glog = np.full((nv, n_g, len(GUIDANCE_COLUMNS)), np.nan)
    x0 = np.array([*scenario.initial.xi, *scenario.initial.eta], dtype=float)
    if v_.choice("engine", engine, ENGINES) == "compiled":
        period = period_function(scenario, params)
        io: _PeriodBuffers | _ReferenceBuffers = _PeriodBuffers(period.map(nv) if nv > 1 else period, nv, n)
    else:
        io = _ReferenceBuffers(ReferencePeriod(scenario, params), nv, n)
    io.x[:] = x0
    io.s[:] = initial_state((x0[PHI], x0[THETA], x0[10]))
    result = SimResult(scenario, exo, {}, 0, 0.0)
    bar = _progress_bar(n_g, progress)
    t_start = time.perf_counter()
    done = 0
    try:
        for j in range(n_g):
            k0 = j * n
            k1 = min(k0 + n, n_c)
            t = exo.t[k0]
            for v in range(nv):
                io.cmd[v, :3] = guid[v].step(t, io.x[v], exo.target[k0], exo.target_accel[k0], exo.uav_error[j],
                                             exo.mt_error[j], exo.accel_error[j], glog[v, j])
            io.w[:] = _pad(exo.w[k0:k1], n)
            io.tp[:] = _pad(exo.target[k0:k1][:, [2, 4, 0]], n)
            io.evaluate()
            ctrl[:, k0:k1] = io.log[:, : k1 - k0]
            done = k1
            if bar is not None and j % 25 == 0:
                bar.update(min(25, n_g - bar.n))
            bad = [names[v] for v in range(nv) if _diverged(io.x[v], exo.target[k1])]
            if bad:
                result.diverged_at_s = float(exo.t[k1])
                result.diverged_vehicle = bad[0]
                result.notes.append(f"{', '.join(bad)} diverged at t = {exo.t[k1]:.2f} s; the run stopped there")
                break
    except KeyboardInterrupt:
        result.interrupted = True
        result.notes.append(f"interrupted at t = {exo.t[done]:.2f} s; logs kept up to there")
    finally:
        result.sim_wall_s = time.perf_counter() - t_start
        if bar is not None:
            bar.close()
    n_gd = -(-done // n)
    result.steps = done
    result.vehicles = {name: VehicleLog(ctrl[v, :done], glog[v, :n_gd]) for v, name in enumerate(names)}
    result.qp_calls = {name: np.array(guid[v].qp_calls).reshape(-1, 4) for v, name in enumerate(names)}
    return result


class _PeriodBuffers:
    """Inputs and outputs of the compiled period for ``nv`` vehicles, bound once to a CasADi FunctionBuffer.

    Each array's C-ordered memory is the column-major nonzeros CasADi reads and writes, so one period is
    one call without conversions. The state is updated in place: ``x`` and ``s`` are both an input and
    (copied from) an output.
    """

    def __init__(self, fn: ca.Function, nv: int, n: int) -> None:
        ns = fn.size1_in(1)
        self.x, self.s, self.cmd = np.zeros((nv, 12)), np.zeros((nv, ns)), np.zeros((nv, 4))
        self._w, self._tp = np.zeros((nv, n, 6)), np.zeros((nv, n, 3))
        self._x_end, self._s_end = np.zeros((nv, 12)), np.zeros((nv, ns))
        self.log = np.zeros((nv, n, fn.size1_out(2)))
        self._buf, self._eval = fn.buffer()
        for i, a in enumerate((self.x, self.s, self.cmd, self._w, self._tp)):
            self._buf.set_arg(i, memoryview(a.reshape(-1)))
        for i, a in enumerate((self._x_end, self._s_end, self.log)):
            self._buf.set_res(i, memoryview(a.reshape(-1)))

    @property
    def w(self) -> np.ndarray:
        """Disturbances of the period, ``(n, 6)``, the same for every vehicle (broadcast on assignment)."""
        return self._w

    @property
    def tp(self) -> np.ndarray:
        """True target positions ``(n, 3)``, the same for every vehicle."""
        return self._tp

    def evaluate(self) -> None:
        """One period for every vehicle; ``x`` and ``s`` become the states at its end."""
        self._eval()
        if self._buf.ret() != 0:
            raise SimulationError(f"the compiled inner loop failed to evaluate (CasADi code {self._buf.ret()})")
        self.x[:] = self._x_end
        self.s[:] = self._s_end


class _ReferenceBuffers:
    """The interface of :class:`_PeriodBuffers` over :class:`~gmt_mpc.sim.inner.ReferencePeriod`."""

    def __init__(self, period: ReferencePeriod, nv: int, n: int) -> None:
        self.period = period
        self.x, self.s, self.cmd = np.zeros((nv, 12)), np.zeros((nv, 3 + 3 * FILTER_ORDER)), np.zeros((nv, 4))
        self.w, self.tp = np.zeros((n, 6)), np.zeros((n, 3))
        self.log = np.zeros((nv, n, len(LOG_ROWS)))

    def evaluate(self) -> None:
        for v in range(self.x.shape[0]):
            x, s, log = self.period(self.x[v], self.s[v], self.cmd[v], self.w.T, self.tp.T)
            self.x[v], self.s[v], self.log[v] = x, s, log.T


def _pad(a: np.ndarray, n: int) -> np.ndarray:
    """``a`` with its last row repeated to ``n`` rows (the last guidance period may be short)."""
    if a.shape[0] == n:
        return a
    return np.vstack([a, np.repeat(a[-1:], n - a.shape[0], axis=0)])


def _progress_bar(total: int, progress: bool | None) -> Any:
    if progress is None:
        progress = sys.stderr.isatty()
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="simulating", unit=" guidance steps", leave=False, file=sys.stderr)
