"""The multi-rate closed loop (§5): guidance at ``rates.guidance_hz``, the compiled inner loop in between.

At each guidance step every vehicle measures (eq. 9-10), computes its altitude reference (eq. 20 for
``proposed``, eq. 29 for ``fixed-altitude``) through the reference filter, runs the translational MPCs
(eq. 51, or the QP of eq. 50 when the closed form breaks a bound: §4.2's rule, generalised) and forms the
desired accelerations (eq. 52). The inner loop then runs one guidance period for all vehicles in one call.
The vehicles share the target, disturbance and sensor sequences.
"""

from __future__ import annotations

import math
import sys
import time
import warnings
from typing import Any

import casadi as ca
import numpy as np

from .. import _validate as v_
from .. import guidance
from ..build import as_scenario, check, translational_mpc, z0_above_target_m
from ..config import Scenario
from ..errors import LemmaWarning, SimulationError
from ..guidance import ReferenceFilter
from ..models.quadrotor import DX, DY, DZ, PHI, PSI, THETA, X, Y, Z
from ..mpc import ConstrainedMPC, Layout, LinearMPC
from ..qp.problem import QPStatus
from .exogenous import generate
from .inner import FILTER_ORDER, ReferencePeriod, initial_state, period_function
from .record import CONTROL_COLUMNS, GUIDANCE_COLUMNS, SimResult, VehicleLog, guidance_row, status_code

__all__ = ["GUIDANCE_COLUMNS", "SimResult", "VehicleLog", "simulate", "translational_mpc"]

#: Attitude beyond which the plant counts as diverged (the vehicle has flipped), rad.
DIVERGED_TILT = math.pi / 2
#: Distance from the target beyond which the plant counts as diverged, m.
DIVERGED_RANGE = 1e4
#: Relative margin within which a tilt command at the limit counts as not saturated (anti-windup).
SATURATION_TOL = 1e-9


class VehicleGuidance:
    """Guidance and translational control of one vehicle (its integral states and reference filter).

    Parameters
    ----------
    scenario : Scenario
    adjust : bool
        True for the proposed law (eq. 20), False for the fixed-altitude baseline (eq. 29).
    mpc : LinearMPC
        The translational MPC (the same for the three axes).

    Notes
    -----
    The loops' bounds (docs/paper-notes.md, "Input bounds"): the altitude loop's output bound is
    eq. (19), ``e_z >= -epsilon`` for eq. (20)'s z_r; with ``translational.input_bounds`` its relative
    acceleration ``e_a`` is kept where the collective thrust stays in ``collective_range`` (given the x-y
    commands of the same step, since eq. 54 uses the thrust magnitude), and the x-y loops' where the tilt
    stays within ``tilt_fraction * g tan(limit)``; the feed-forward terms of eq. (52) are subtracted.
    """

    def __init__(self, scenario: Scenario, adjust: bool, mpc: LinearMPC) -> None:
        tr = scenario.translational
        self.adjust = adjust
        self.Ts = 1.0 / scenario.rates.guidance_hz
        self.eps = scenario.guidance.epsilon_m
        self.z0_above = z0_above_target_m(scenario)  # z_0 = z_mt_hat + this (Lemma 1 or Table 3)
        self.alpha = tr.alpha
        self.filter: ReferenceFilter | None = None
        self.ix = self.iy = self.iz = 0.0
        self.qp_calls: list[np.ndarray] = []  #: the parameter x of every altitude QP call
        self._fix: tuple[float, ...] | None = None  # the last valid position fix (z, x, y, z_mt, x_mt, y_mt)
        q = scenario.quadrotor
        self.g = q.g
        lim = q.attitude_limits
        self.tan_phi, self.tan_theta = math.tan(min(lim[0], 1.5)), math.tan(min(lim[1], 1.5))
        self.bounded = tr.input_bounds
        full = 4.0 * q.k1 / q.m  # the largest thrust acceleration, m/s^2
        self.thrust_min, self.thrust_max = (c * full for c in tr.collective_range)
        self.a_x_max = tr.tilt_fraction * q.g * self.tan_theta
        self.a_y_max = tr.tilt_fraction * q.g * self.tan_phi
        deadline = 1.0 / scenario.rates.guidance_hz
        inputs = 1 if self.bounded else 0
        self.z_loop: ConstrainedMPC = mpc.constrained(Layout(lower=1, u_min=inputs, u_max=inputs), tr.qp_solver,
                                                      tr.qp_settings, tr.fallback_rule, deadline)
        self.xy_loop: ConstrainedMPC = mpc.constrained(Layout(u_min=inputs, u_max=inputs), tr.qp_solver,
                                                       tr.qp_settings, tr.fallback_rule, deadline)

    def _measure(self, x: np.ndarray, target: np.ndarray, nu: np.ndarray, nm: np.ndarray
                 ) -> tuple[tuple[float, ...], bool]:
        """The position fix (eq. 10), or the last valid one when it is missing (flagged ``held``).

        The target state has the translational layout of the quadrotor's (``Z, DZ, X, DX, Y, DY``).
        """
        fix = (x[Z] + nu[2], x[X] + nu[0], x[Y] + nu[1], target[Z] + nm[2], target[X] + nm[0], target[Y] + nm[1])
        if all(map(math.isfinite, fix)):
            self._fix = fix
            return fix, False
        if self._fix is None:  # before the first fix: the exact initial positions
            self._fix = (x[Z], x[X], x[Y], target[Z], target[X], target[Y])
        return self._fix, True

    def _axis(self, e: float, de: float, integral: float, feed: float, a_max: float
              ) -> tuple[float, QPStatus, float, float]:
        """One x-y loop: ``(e_a, outcome, u_min, u_max)`` with ``|feed + e_a| <= a_max`` when bounded."""
        if not self.bounded:
            u, status, _, _ = self.xy_loop.first_move(np.array([e, de, integral]))
            return u, status, math.nan, math.nan
        lo, hi = -a_max - feed, a_max - feed
        u, status, _, _ = self.xy_loop.first_move(np.array([e, de, integral, lo, hi]))
        return u, status, lo, hi

    def step(self, t: float, x: np.ndarray, target: np.ndarray, a_mt: np.ndarray, nu: np.ndarray,
             nm: np.ndarray, da: np.ndarray, row: np.ndarray) -> tuple[float, float, float]:
        """Desired accelerations ``(a_x, a_y, a_z)`` (eq. 52); fills the guidance-log ``row``."""
        (z_hat, x_hat, y_hat, zm_hat, xm_hat, ym_hat), held = self._measure(x, target, nu, nm)
        e_x, e_y = x_hat - xm_hat, y_hat - ym_hat  # eq. (9)
        de_x, de_y = x[DX] - target[DX], x[DY] - target[DY]
        z_0 = zm_hat + self.z0_above
        z_r_law = guidance.z_reference(e_x, e_y, z_0)  # eq. (20)
        law = guidance.z_reference(e_x, e_y, z_0, adjust=self.adjust)  # eq. (29) for the baseline
        if self.filter is None:
            self.filter = ReferenceFilter(self.alpha, self.Ts, initial=law)
        z_r, dz_r, ddz_r = self.filter.update(law)
        e_z, de_z = z_hat - z_r, x[DZ] - dz_r
        feed_x, feed_y = a_mt[0] + da[0], a_mt[1] + da[1]  # eq. (52), (53)
        u_x, st_x, lo_x, hi_x = self._axis(e_x, de_x, self.ix, feed_x, self.a_x_max)
        u_y, st_y, lo_y, hi_y = self._axis(e_y, de_y, self.iy, feed_y, self.a_y_max)
        a_x, a_y = feed_x + u_x, feed_y + u_y
        # Eq. (19) is about the law's z_r (eq. 20), the MPC tracks the filtered one: in the MPC's error
        # coordinates, z_hat - z_r_law >= -epsilon reads e_z >= -epsilon + (z_r_law - z_r).
        lower = -self.eps + (law - z_r)
        if self.bounded:
            # The thrust magnitude |a + g e_z| of eq. (54) within the collective range, and enough lift
            # for this step's x-y commands within the tilt limits (tan(theta) = a_x / (g + a_z)): the x-y
            # loops come first, since losing them loses the target.
            lateral = a_x * a_x + a_y * a_y
            hi = math.sqrt(max(self.thrust_max**2 - lateral, 0.0)) - self.g
            lo = max(math.sqrt(max(self.thrust_min**2 - lateral, 0.0)),
                     abs(a_x) / self.tan_theta, abs(a_y) / self.tan_phi) - self.g
            lo_z, hi_z = min(lo, hi) - ddz_r, hi - ddz_r
            xz = np.array([e_z, de_z, self.iz, lower, lo_z, hi_z])
        else:
            lo_z = hi_z = math.nan
            xz = np.array([e_z, de_z, self.iz, lower])
        u_z, st_z, slack, qp_us = self.z_loop.first_move(xz)
        if st_z != QPStatus.NONE:
            self.qp_calls.append(xz)
        a_z = ddz_r + u_z
        # Anti-windup (the paper is silent): an axis whose command asks for more tilt than the attitude
        # limit allows does not integrate, so a saturated burst does not wind the integral up. A command at
        # the limit itself is not saturated (the altitude bound's lift floor puts it exactly there; without
        # the tolerance, rounding would decide).
        lift = max(self.g + a_z, 1e-6) * (1.0 + SATURATION_TOL)
        if abs(a_x) <= self.tan_theta * lift:
            self.ix += self.Ts * e_x
        if abs(a_y) <= self.tan_phi * lift:
            self.iy += self.Ts * e_y
        self.iz += self.Ts * e_z
        guidance_row(row, t=t, gamma=guidance.gamma(z_hat - z_r_law, self.eps),  # Lemma 3 with eq. (20)'s z_r
                     # Lemma 4 with z_r = z_0
                     **{"lambda": guidance.lam(z_hat - z_0, e_x, e_y, self.eps)},
                     e_x=e_x, e_y=e_y, e_z=e_z, de_x=de_x, de_y=de_y, de_z=de_z, z_hat=z_hat, z_r_law=z_r_law,
                     z_r=z_r, z_0=z_0, fallback=float(st_z != QPStatus.NONE), qp_status=status_code(st_z),
                     slack=slack, qp_us=qp_us, a_x=a_x, a_y=a_y, a_z=a_z, held=float(held),
                     qp_status_x=status_code(st_x), qp_status_y=status_code(st_y), u_min_z=lo_z, u_max_z=hi_z,
                     u_min_x=lo_x, u_max_x=hi_x, u_min_y=lo_y, u_max_y=hi_y)
        return a_x, a_y, a_z


def _diverged(x: np.ndarray, target: np.ndarray) -> bool:
    if not np.all(np.isfinite(x)):
        return True
    if abs(x[PHI]) > DIVERGED_TILT or abs(x[THETA]) > DIVERGED_TILT:
        return True
    return max(abs(x[X] - target[X]), abs(x[Y] - target[Y]), abs(x[Z] - target[Z])) > DIVERGED_RANGE


ENGINES = ("compiled", "reference")


def simulate(scenario: Scenario | str, progress: bool | None = None, engine: str = "compiled") -> SimResult:
    """Run the scenario's closed loop for every vehicle in ``scenario.vehicles``.

    Parameters
    ----------
    scenario : Scenario, or str or path
        The scenario, or a bundled scenario's name or a TOML file (loaded by :func:`gmt_mpc.build.load`).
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
    scenario = as_scenario(scenario)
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
    ctrl = np.full((nv, n_c, len(CONTROL_COLUMNS)), np.nan)
    glog = np.full((nv, n_g, len(GUIDANCE_COLUMNS)), np.nan)
    x0 = np.array([*scenario.initial.xi, *scenario.initial.eta], dtype=float)
    if v_.choice("engine", engine, ENGINES) == "compiled":
        period = period_function(scenario, params)
        io: _PeriodBuffers | _ReferenceBuffers = _PeriodBuffers(period.map(nv) if nv > 1 else period, nv, n)
    else:
        io = _ReferenceBuffers(ReferencePeriod(scenario, params), nv, n)
    io.x[:] = x0
    io.s[:] = initial_state((x0[PHI], x0[THETA], x0[PSI]))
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
            io.tp[:] = _pad(exo.target[k0:k1][:, [X, Y, Z]], n)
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
    result.qp_calls = {name: np.array(guid[v].qp_calls).reshape(-1, guid[v].z_loop.qp.B_q.shape[1])
                       for v, name in enumerate(names)}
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
        self.log = np.zeros((nv, n, len(CONTROL_COLUMNS)))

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
