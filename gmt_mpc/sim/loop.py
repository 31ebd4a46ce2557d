"""The multi-rate closed loop (§5): guidance at ``rates.guidance_hz``, the inner loop in between.

At each guidance step every vehicle measures (eq. 9-10), computes its altitude reference (eq. 20 for
``proposed``, eq. 29 for ``fixed-altitude``) through the reference filter, runs the translational MPCs
(eq. 51, or the QP of eq. 50 when the closed form breaks a bound: §4.2's rule, generalised) and forms the
desired accelerations (eq. 52); the inner loop then runs one guidance period. The vehicles share the
target, disturbance and sensor sequences. Three engines run the same definitions
(:func:`~gmt_mpc.sim.vehicle.guidance_law`, :func:`~gmt_mpc.sim.inner.period_function`):

* ``"compiled"``: a whole guidance period of a vehicle is one compiled CasADi Function, each vehicle its
  own, run in chunks (on threads at once with a compiled library: :mod:`gmt_mpc.sim.compiled`); the exact
  QP solver only.
* ``"python"``: guidance in Python (any QP backend of the registry, timed per call), the inner loop one
  compiled CasADi call per period for all vehicles.
* ``"stepwise"``: as ``"python"``, with the inner loop evaluated step by step from Python
  (:class:`~gmt_mpc.sim.inner.ReferencePeriod`): a slow, independent check of the inner-loop graph.
"""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .. import _validate as v_
from .. import memory
from ..build import as_scenario, check, translational_mpc
from ..choices import ENGINES
from ..config import Scenario
from ..errors import LemmaWarning, ParameterError, SimulationError
from ..models.quadrotor import PHI, PSI, THETA, X, Y, Z
from ..mpc import LinearMPC
from ..stops import held_whole, stopped_by_signal, stops_received
from . import compiled
from .exogenous import Exogenous, generate
from .inner import FILTER_ORDER, ReferencePeriod, initial_state, period_function
from .record import CONTROL_COLUMNS, GUIDANCE_COLUMNS, RunLogs, SimResult, VehicleLog
from .vehicle import VehicleGuidance, diverged

__all__ = ["ENGINES", "GUIDANCE_COLUMNS", "SimResult", "VehicleGuidance", "VehicleLog", "choose_engine", "log_stride",
           "simulate", "translational_mpc"]

def choose_engine(scenario: Scenario, engine: str | None = None) -> str:
    """The engine that runs ``scenario``: ``engine`` if given (checked), else the fastest that supports it.

    ``"compiled"`` supports the exact QP solver (without settings) and the vehicles ``proposed`` and
    ``fixed-altitude``; every other scenario runs on ``"python"``.
    """
    if engine is None or engine == "auto":
        return "compiled" if compiled.supports(scenario) else "python"
    name = v_.choice("engine", engine, (*ENGINES, "auto"))
    if name == "compiled" and not compiled.supports(scenario):
        tr = scenario.translational
        raise ParameterError(f"engine ('compiled') needs translational.qp_solver = 'exact' without qp_settings and "
                             f"the vehicles proposed, fixed-altitude (got {tr.qp_solver!r}, "
                             f"{dict(tr.qp_settings)}, {list(scenario.vehicles)}); use engine 'python'")
    return name


def simulate(scenario: Scenario | str | Path, progress: bool | None = None, engine: str | None = None,
             log_rate_hz: float | None = None, stream: str | Path | None = None) -> SimResult:
    """Run the scenario's closed loop for every vehicle in ``scenario.vehicles``.

    Parameters
    ----------
    scenario : Scenario, or str or path
        The scenario, or a bundled scenario's name or a TOML file (loaded by :func:`gmt_mpc.build.load`).
    progress : bool, optional
        Show a progress bar; default: when stderr is a terminal.
    engine : {"compiled", "python", "stepwise", "auto"}, optional
        See the module docstring; default (None, "auto"): :func:`choose_engine`. The engines agree to
        1e-9 (tests/test_engines.py).
    log_rate_hz : float, optional
        Keep the control-rate log at this rate (a whole fraction of ``rates.control_hz``; default: every
        control step). The summary's control-rate figures (retention, first loss, saturation, motor range)
        are then over the kept steps.
    stream : path, optional
        A folder where the full-rate logs are written as the run goes, in chunks
        (``control.<vehicle>.npy``, ``guidance.<vehicle>.npy``, columns as
        :data:`~gmt_mpc.sim.record.CONTROL_COLUMNS` and :data:`GUIDANCE_COLUMNS`); the files are valid
        after an interruption or a divergence, up to the last period done. With ``stream`` or
        ``log_rate_hz``, memory no longer grows with the full-rate log.

    Returns
    -------
    SimResult
        A diverged run stops at the divergence and an interrupted one (Ctrl-C) at the interruption; both
        keep their logs up to there.
    """
    scenario = as_scenario(scenario)
    with warnings.catch_warnings():  # load_scenario has warned already
        warnings.simplefilter("ignore", LemmaWarning)
        check(scenario, reuse=True, logs=None)
    stride = log_stride(scenario, log_rate_hz)
    memory.check(scenario, memory.Logs(stride, stream is not None))  # the logs as this run keeps them
    name = choose_engine(scenario, engine)
    compiled.threads()  # a bad $GMT_MPC_THREADS is an error for every engine, before anything is built
    eng = compiled.engine(scenario) if name == "compiled" else None  # before any file: Ctrl-C here loses nothing
    exo = generate(scenario)
    names = list(scenario.vehicles)
    n_c = exo.n_c
    n_g = exo.uav_error.shape[0]
    n = scenario.rates.steps_per_guidance
    h = 1.0 / scenario.rates.control_hz  # exo.t[k] is k * h
    logs = RunLogs(names, n, n_c, n_g, stride, None if stream is None else Path(stream),
                   slack=compiled.CHUNK if name == "compiled" else 1)
    x0 = np.array([*scenario.initial.xi, *scenario.initial.eta], dtype=float)
    result = SimResult(scenario, exo, {}, 0, 0.0, engine=name, log_stride=logs.stride)
    if logs.stride > 1:
        result.notes.append(f"the control-rate figures are over 1 in {logs.stride} control steps "
                            f"({scenario.rates.control_hz / logs.stride:g} Hz, --log-rate), not every step"
                            + ("; the full-rate series is in control.<vehicle>.npy" if stream is not None else ""))
    qp_calls: list[list[np.ndarray]] = [[] for _ in names]
    outcome = compiled.Outcome()
    if eng is not None:
        widths = [k.z_loop.qp.B_q.shape[1] for k in eng.guid]
        result.compiled_c = eng.binary is not None
    else:
        mpc = translational_mpc(scenario)
        guid = [make_vehicle(scenario, v, mpc) for v in names]
        widths = [k.z_loop.qp.B_q.shape[1] for k in guid]
    bar = _progress_bar(n_g, progress)
    t_start = time.perf_counter()
    since = stops_received()
    try:
        if eng is not None:
            compiled.run(eng, exo, x0, logs, qp_calls, outcome, bar)
        else:
            _run_python(scenario, guid, name, exo, x0, logs, outcome, bar)
    except BaseException as exc:  # a stop, or an error a library made of it (DM.__array__: a SystemError)
        if not stopped_by_signal(exc, since):
            raise
        result.interrupted = True
        done = min(outcome.periods * n, n_c)
        result.notes.append(f"interrupted at t = {done * h:.2f} s; logs kept up to there")
    finally:  # the last window and the files' ends are written whole, and a stop then is kept (held_whole)
        (result.sim_wall_s, (result.vehicles, result.streamed)), late = held_whole(
            lambda: _close(logs, bar, outcome.periods, t_start))
        if late and not result.interrupted:  # the logs are complete up to where the run got
            result.interrupted = True
            result.notes.append(f"interrupted at t = {min(outcome.periods * n, n_c) * h:.2f} s, as the logs "
                                f"were closed; logs kept up to there")
    if name != "compiled":
        qp_calls = [k.qp_calls for k in guid]
    done = min(outcome.periods * n, n_c)
    if outcome.diverged:
        bad = [names[v] for v in outcome.diverged]
        result.diverged_at_s = float(done * h)
        result.diverged_vehicle = bad[0]
        result.notes.append(f"{', '.join(bad)} diverged at t = {done * h:.2f} s; the run stopped there")
    result.steps = done
    result.python_qp_steps = outcome.python_qp_steps
    result.qp_calls = {v: np.array(qp_calls[i]).reshape(-1, widths[i]) for i, v in enumerate(names)}
    return result


def _close(logs: RunLogs, bar: Any, periods: int, t_start: float) -> tuple[float, tuple[dict[str, VehicleLog],
                                                                                   dict[str, Path]]]:
    """The end of a run (safe to call again when a stop came before it began): its wall time in s, the progress
    bar closed, the first ``periods`` made final and ``logs.close()``'s logs and streamed files."""
    wall = time.perf_counter() - t_start
    if bar is not None:
        bar.close()
    logs.done(periods)
    return wall, logs.close()


def make_vehicle(scenario: Scenario, kind: str, mpc: LinearMPC) -> VehicleGuidance:
    """The guidance of one vehicle kind of ``scenario.vehicles`` on the Python engines: eq. (20), eq. (29),
    or the nonlinear MPC of :mod:`gmt_mpc.nmpc` (an object with the same ``step``, ``qp_calls``, ``z_loop``)."""
    if kind == "nmpc-fov":
        from ..nmpc.vehicle import NMPCVehicle

        return NMPCVehicle(scenario, mpc)
    return VehicleGuidance(scenario, kind == "proposed", mpc)


def log_stride(scenario: Scenario, log_rate_hz: float | None) -> int:
    """Control steps per kept row of the control-rate log (``rates.control_hz / log_rate_hz``, whole)."""
    if log_rate_hz is None:
        return 1
    rate = v_.positive("log_rate_hz", log_rate_hz)
    ratio = scenario.rates.control_hz / rate
    if ratio > scenario.duration_s * scenario.rates.control_hz:  # first: a rate near 0 makes ratio inf (no round)
        raise ParameterError(f"log_rate_hz ({log_rate_hz}) must be at least 1 / duration_s "
                             f"({1.0 / scenario.duration_s:g} Hz): a slower rate keeps no row after the first")
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        examples = ", ".join(f"{scenario.rates.control_hz / k:g}" for k in (1, 2, 4, 5, 10))
        raise ParameterError(f"log_rate_hz ({log_rate_hz}) must be rates.control_hz ({scenario.rates.control_hz}) "
                             f"divided by a whole number (e.g. {examples} Hz)")
    return round(ratio)


def _run_python(scenario: Scenario, guid: list[VehicleGuidance], engine: str, exo: Exogenous, x0: np.ndarray,
                logs: RunLogs, outcome: compiled.Outcome, bar: Any) -> None:
    """The Python engines: guidance step by step in Python, the inner loop per period."""
    nv = len(guid)
    n = scenario.rates.steps_per_guidance
    n_c = exo.n_c
    n_g = exo.uav_error.shape[0]
    if engine == "python":
        period = period_function(scenario, scenario.quadrotor)
        io: _PeriodBuffers | _ReferenceBuffers = _PeriodBuffers(period.map(nv) if nv > 1 else period, nv, n)
    else:
        io = _ReferenceBuffers(ReferencePeriod(scenario, scenario.quadrotor), nv, n)
    io.x[:] = x0
    io.s[:] = initial_state((x0[PHI], x0[THETA], x0[PSI]))
    window = 1024  # periods of control-rate sequences at a time
    rows = exo.rows(0, 0)
    for j in range(n_g):
        k0 = j * n
        k1 = min(k0 + n, n_c)
        if k1 > rows.k0 + rows.w.shape[0]:
            rows = exo.rows(k0, min(k0 + window * n, n_c))
        a, b = k0 - rows.k0, k1 - rows.k0
        t = rows.t[a]
        glog = logs.guidance(j, 1)
        for v in range(nv):
            io.cmd[v, :3] = guid[v].step(t, io.x[v], rows.target[a], rows.target_accel[a], exo.uav_error[j],
                                         exo.mt_error[j], exo.accel_error[j], glog[v, 0])
        io.w[:] = _pad(rows.w[a:b], n)
        io.tp[:] = _pad(rows.target[a:b][:, [X, Y, Z]], n)
        io.evaluate()
        logs.control(j, 1)[:, : k1 - k0] = io.log[:, : k1 - k0]
        outcome.periods = j + 1
        logs.done(j + 1)
        if bar is not None and j % 25 == 0:
            bar.update(min(25, n_g - bar.n))
        end = rows.target[b]
        bad = [v for v in range(nv) if diverged(io.x[v], end[X], end[Y], end[Z])]
        if bad:
            outcome.diverged = bad
            return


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
