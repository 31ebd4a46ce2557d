"""Everything outside the vehicles, drawn once per run and shared by every vehicle.

The target's trajectory (eq. 8 on the terrain), the disturbances (§5), the measurement errors (eq. 10) and
the acceleration-estimate errors (eq. 53) are computed up front from the scenario and one seeded
``numpy.random.Generator``, so both vehicles see identical sequences.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from ..build import terrain
from ..config import Channel, Scenario, Sensors, TerrainConfig
from ..models.target import TargetModel
from . import jit

#: Control steps per block of the control-rate sequences (about 5.5 minutes at 100 Hz).
BLOCK_STEPS = 32768


@dataclass(frozen=True)
class Rows:
    """The control-rate sequences of steps ``k0 .. k1`` (``t``, ``target``, ``target_accel``: ``k1 - k0 + 1``
    rows, the end included) and ``k0 .. k1 - 1`` (``w``)."""

    k0: int
    t: np.ndarray
    target: np.ndarray
    target_accel: np.ndarray
    w: np.ndarray


@dataclass(frozen=True)
class Exogenous:
    """Sequences on the control grid (``n_c`` steps) and the guidance grid (``n_g`` steps).

    The guidance-rate sequences are arrays; the control-rate ones are computed block by block
    (:meth:`rows`, :data:`BLOCK_STEPS`), so that a long run holds one block at a time. The attributes
    ``t``, ``target``, ``target_accel`` and ``w`` give a whole sequence (built on first use), equal bit
    for bit to the blocks.

    Attributes
    ----------
    t : (n_c + 1,) control-step times, s
    target : (n_c + 1, 6) true target state ``[z, dz, x, dx, y, dy]``
    target_accel : (n_c + 1, 3) true target acceleration ``[a_x, a_y, a_z]``
    w : (n_c, 6) disturbances ``[w_z, w_x, w_y, w_phi, w_theta, w_psi]`` held over each control step
    uav_error, mt_error : (n_g, 3) position measurement errors ``(x, y, z)``, m; NaN where the fix is missing
    accel_error : (n_g, 3) target acceleration estimate errors ``(x, y, z)``, m/s^2
    """

    n_c: int  #: control steps
    uav_error: np.ndarray
    mt_error: np.ndarray
    accel_error: np.ndarray
    _source: _ControlSource

    def rows(self, k0: int, k1: int) -> Rows:
        """The control-rate sequences of steps ``k0 .. k1`` (``0 <= k0 <= k1 <= n_c``)."""
        first, last = k0 // BLOCK_STEPS, min(k1 // BLOCK_STEPS, self._source.blocks - 1)
        parts = [self._source.block(b) for b in range(first, last + 1)]
        base = first * BLOCK_STEPS

        def cut(name: str, end: int) -> np.ndarray:
            arrays = [getattr(p, name)[: (BLOCK_STEPS if i < len(parts) - 1 else None)] for i, p in enumerate(parts)]
            whole = arrays[0] if len(arrays) == 1 else np.concatenate(arrays)
            return whole[k0 - base:end - base]

        return Rows(k0, cut("t", k1 + 1), cut("target", k1 + 1), cut("target_accel", k1 + 1), cut("w", k1))

    def target_at(self, steps: np.ndarray) -> np.ndarray:
        """The true target state at the control steps ``steps`` (sorted), block by block."""
        steps = np.asarray(steps, dtype=int)
        out = np.empty((steps.size, 6))
        if not steps.size:  # a run stopped before its first period
            return out
        blocks = steps // BLOCK_STEPS
        edges = [0, *(np.flatnonzero(np.diff(blocks)) + 1).tolist(), steps.size]  # runs of one block
        for a, b in itertools.pairwise(edges):
            block = self._source.block(min(int(blocks[a]), self._source.blocks - 1))
            out[a:b] = block.target[steps[a:b] - block.k0]
        return out

    def t_at(self, steps: np.ndarray) -> np.ndarray:
        """The times of control steps ``steps`` (``t[steps]`` without the whole sequence), s."""
        return np.asarray(steps) * self._source.h

    @functools.cached_property
    def _all(self) -> Rows:
        return self.rows(0, self.n_c)

    @property
    def t(self) -> np.ndarray:
        """Control-step times, ``(n_c + 1,)``, s."""
        return np.arange(self.n_c + 1) * self._source.h

    @property
    def target(self) -> np.ndarray:
        """True target state ``[z, dz, x, dx, y, dy]``, ``(n_c + 1, 6)``."""
        return self._all.target

    @property
    def target_accel(self) -> np.ndarray:
        """True target acceleration ``[a_x, a_y, a_z]``, ``(n_c + 1, 3)``."""
        return self._all.target_accel

    @property
    def w(self) -> np.ndarray:
        """Disturbances held over each control step, ``(n_c, 6)``."""
        return self._all.w


#: Rows of the target map per call (fixed, so that one compiled map serves every duration).
TARGET_ROWS = 4096


@functools.lru_cache(maxsize=8)
def _target_map(terrain_config: TerrainConfig, size: int) -> ca.Function:
    """The target's full state (eq. 8 on the terrain) mapped over ``size`` rows, built (and compiled, where
    a C compiler is present: :mod:`gmt_mpc.sim.jit`) once per terrain."""
    mapped = TargetModel(terrain(replace(Scenario(), terrain=terrain_config))).full_state.map(size)
    return jit.compiled(mapped)[0][0]


def _columns(mapped: ca.Function, *rows: np.ndarray) -> list[np.ndarray]:
    """``mapped`` (a map over ``size`` rows) on every row of the inputs, ``size`` rows per call.

    Each chunk of rows is C-contiguous, which is the column-major matrix the map reads, so the inputs and
    outputs are bound to numpy memory without conversions.
    """
    n = rows[0].shape[0]
    size = mapped.size2_in(0)
    outs = [np.empty((n, mapped.size1_out(i))) for i in range(mapped.n_out())]
    buf, evaluate = mapped.buffer()
    for start in range(0, n, size):
        stop = min(start + size, n)
        args = [np.ascontiguousarray(r[start:stop]) for r in rows]
        res = [o[start:stop] for o in outs]
        if stop - start < size:  # the last chunk: padded with its last row
            args = [np.vstack([a, np.repeat(a[-1:], size - a.shape[0], axis=0)]) for a in args]
            res = [np.empty((size, o.shape[1])) for o in outs]
        for i, a in enumerate(args):
            buf.set_arg(i, memoryview(a.reshape(-1)))
        for i, o in enumerate(res):
            buf.set_res(i, memoryview(o.reshape(-1)))
        evaluate()
        for o, r in zip(outs, res, strict=True):
            if r.base is not o:
                o[start:stop] = r[: stop - start]
    return outs


def _channel(ch: Channel, t: np.ndarray) -> np.ndarray:
    wave = np.sin if ch.wave == "sin" else np.cos
    return ch.amplitude * (t >= ch.start_s) * wave(ch.omega_rad_s * t)


def _errors(rng: np.random.Generator, mode: str, bound: tuple[float, ...], n: int) -> np.ndarray:
    b = np.asarray(bound, dtype=float)
    if mode == "uniform":
        return rng.uniform(-b, b, size=(n, b.size))
    if mode == "bias":
        return np.tile(rng.uniform(-b, b), (n, 1))
    return np.zeros((n, b.size))


def _accel_errors(rng: np.random.Generator, sensors: Sensors, t_g: np.ndarray) -> np.ndarray:
    d = np.asarray(sensors.accel_error_mps2, dtype=float)
    mode = sensors.accel_error_mode
    if mode == "bias":
        return np.tile(d, (t_g.size, 1))
    if mode == "uniform":
        return rng.uniform(-np.abs(d), np.abs(d), size=(t_g.size, 3))
    if mode == "sine":
        return np.sin(2 * np.pi * t_g / sensors.accel_error_period_s)[:, None] * d
    return np.zeros((t_g.size, 3))


class _ControlSource:
    """The control-rate sequences of a scenario, block by block, each block computed when asked for (the
    last two are kept). The target's double integrator is summed in order from the start, so the block-wise
    sums are the whole-run ones bit for bit; the sums at each block's start are found once, up front."""

    def __init__(self, scenario: Scenario, n_c: int) -> None:
        self.h = 1.0 / scenario.rates.control_hz
        self.n_c = n_c
        self.blocks = n_c // BLOCK_STEPS + 1  # the last one holds step n_c (the target's final row)
        tgt = scenario.target
        self.starts = np.array([seg.start_s - 1e-12 for seg in tgt.segments])
        self.table = [tuple(tgt.accel_scale * a for a in seg.accel_mps2) for seg in tgt.segments]
        self.pos0 = np.array([tgt.position_m[0], tgt.position_m[1]], dtype=float)
        self.vel0 = np.array([tgt.velocity_mps[0], tgt.velocity_mps[1]], dtype=float)
        self.terrain = scenario.terrain
        self.disturbance = scenario.disturbance
        self.sums: list[tuple[np.ndarray, np.ndarray]] = [(np.zeros(2), np.zeros(2))]
        self._cache: dict[int, Rows] = {}
        for b in range(self.blocks - 1):  # the running sums at each block's start
            self.sums.append(self._planar(b)[3])

    def _accel(self, t: np.ndarray) -> np.ndarray:
        """The target's commanded acceleration at times ``t``: the last segment started, by bisection (the
        starts are in order, ``TargetConfig.validate``; of equal starts the last wins), zero before the first."""
        return np.vstack([np.zeros(2), *self.table])[np.searchsorted(self.starts, t, side="right")]

    def _planar(self, b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
        """Times, ``[x, dx, y, dy]`` and accelerations of block ``b``'s rows, and the sums at the next block."""
        h = self.h
        k0 = b * BLOCK_STEPS
        k1 = min(k0 + BLOCK_STEPS, self.n_c)
        t = np.arange(k0, k1 + 1) * h
        accel = self._accel(t)
        s_vel, s_pos = self.sums[b]
        # Exact double integrator, acceleration sampled at the start of each control step.
        sv = np.cumsum(np.vstack([s_vel, accel[:-1] * h]), axis=0)
        vel = self.vel0 + sv
        sp = np.cumsum(np.vstack([s_pos, vel[:-1] * h + 0.5 * accel[:-1] * h * h]), axis=0)
        planar = np.empty((t.size, 4))
        planar[:, [0, 2]], planar[:, [1, 3]] = self.pos0 + sp, vel
        last = min(BLOCK_STEPS, sv.shape[0] - 1)
        nxt = (sv[last].copy(), sp[last].copy())  # copies: a view would keep the block's sums alive
        return t, planar, accel, nxt

    def block(self, b: int) -> Rows:
        """Block ``b``: steps ``b * BLOCK_STEPS`` to the next block's first (included)."""
        if b not in self._cache:
            t, planar, accel, _ = self._planar(b)
            target, az = _columns(_target_map(self.terrain, TARGET_ROWS), planar, accel)
            tc = t[:-1]
            w = np.zeros((tc.size, 6))  # disturbances, held over each control step
            for i, k in enumerate(("z", "x", "y", "phi", "theta", "psi")):
                if getattr(self.disturbance, k).amplitude != 0.0:
                    w[:, i] = _channel(getattr(self.disturbance, k), tc)
            w[:, :3] *= self.disturbance.translational_scale
            if len(self._cache) >= 2:
                self._cache.pop(next(iter(self._cache)))
            rows = Rows(b * BLOCK_STEPS, t, target, np.column_stack([accel, az.ravel()]), w)
            for a in (rows.t, rows.target, rows.target_accel, rows.w):
                a.flags.writeable = False  # shared by the runs that reuse this source
            self._cache[b] = rows
        return self._cache[b]


def generate(scenario: Scenario) -> Exogenous:
    """Draw the run's exogenous sequences (deterministic for a given scenario and seed)."""
    rates = scenario.rates
    h = 1.0 / rates.control_hz
    n_c = round(scenario.duration_s * rates.control_hz)
    n_g = -(-n_c // rates.steps_per_guidance)
    # Sensors, drawn in a fixed order from one generator.
    rng = np.random.default_rng(scenario.seed)
    s = scenario.sensors
    t_g = np.arange(n_g) * rates.steps_per_guidance * h
    uav_error = _errors(rng, s.mode, s.uav_error_m, n_g)
    mt_error = _errors(rng, s.mode, s.mt_error_m, n_g)
    accel_error = _accel_errors(rng, s, t_g)
    if s.dropout_probability > 0.0:  # a missing fix: no position measurement of either vehicle
        lost = rng.random(n_g) < s.dropout_probability
        uav_error[lost] = np.nan
        mt_error[lost] = np.nan
    return Exogenous(n_c=n_c, uav_error=uav_error, mt_error=mt_error, accel_error=accel_error,
                     _source=_control_source(scenario, n_c))


#: The last control-rate source built in this process, by what it depends on (see :func:`_control_source`).
_SOURCES: dict[str, _ControlSource] = {}


def _control_source(scenario: Scenario, n_c: int) -> _ControlSource:
    """The target and disturbance sequences of ``n_c`` control steps, reused while they are the same: they
    depend on the target, terrain, disturbance and control rate, not on the seed, so the runs of a sweep's
    grid point share their blocks (read-only). One source is kept: at most two blocks in memory."""
    key = repr((scenario.rates.control_hz, scenario.target, scenario.terrain, scenario.disturbance, n_c))
    if key not in _SOURCES:
        _SOURCES.clear()
        _SOURCES[key] = _ControlSource(scenario, n_c)
    return _SOURCES[key]
