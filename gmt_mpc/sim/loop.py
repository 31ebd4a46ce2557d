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
from ..build import check, translational_mpc
from ..config import Scenario
from ..errors import LemmaWarning, SimulationError
from ..models.quadrotor import PHI, PSI, THETA, X, Y, Z
from .exogenous import generate
from .inner import FILTER_ORDER, ReferencePeriod, initial_state, period_function
from .record import CONTROL_COLUMNS, GUIDANCE_COLUMNS, SimResult, VehicleLog
from .vehicle import VehicleGuidance

__all__ = ["GUIDANCE_COLUMNS", "SimResult", "VehicleLog", "simulate", "translational_mpc"]

#: Attitude beyond which the plant counts as diverged (the vehicle has flipped), rad.
DIVERGED_TILT = math.pi / 2
#: Distance from the target beyond which the plant counts as diverged, m.
DIVERGED_RANGE = 1e4


def _diverged(x: np.ndarray, target: np.ndarray) -> bool:
    if not np.all(np.isfinite(x)):
        return True
    if abs(x[PHI]) > DIVERGED_TILT or abs(x[THETA]) > DIVERGED_TILT:
        return True
    return max(abs(x[X] - target[X]), abs(x[Y] - target[Y]), abs(x[Z] - target[Z])) > DIVERGED_RANGE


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
