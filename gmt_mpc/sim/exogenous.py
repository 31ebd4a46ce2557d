"""Everything outside the vehicles, drawn once per run and shared by every vehicle.

The target's trajectory (eq. 8 on the terrain), the disturbances (§5), the measurement errors (eq. 10) and
the acceleration-estimate errors (eq. 53) are computed up front from the scenario and one seeded
``numpy.random.Generator``, so both vehicles see identical sequences.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from ..build import terrain
from ..config import Channel, Scenario, Sensors, TerrainConfig
from ..models.target import TargetModel
from . import jit


@dataclass(frozen=True)
class Exogenous:
    """Sequences on the control grid (``n_c`` steps) and the guidance grid (``n_g`` steps).

    Attributes
    ----------
    t : (n_c + 1,) control-step times, s
    target : (n_c + 1, 6) true target state ``[z, dz, x, dx, y, dy]``
    target_accel : (n_c + 1, 3) true target acceleration ``[a_x, a_y, a_z]``
    w : (n_c, 6) disturbances ``[w_z, w_x, w_y, w_phi, w_theta, w_psi]`` held over each control step
    uav_error, mt_error : (n_g, 3) position measurement errors ``(x, y, z)``, m; NaN where the fix is missing
    accel_error : (n_g, 3) target acceleration estimate errors ``(x, y, z)``, m/s^2
    """

    t: np.ndarray
    target: np.ndarray
    target_accel: np.ndarray
    w: np.ndarray
    uav_error: np.ndarray
    mt_error: np.ndarray
    accel_error: np.ndarray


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


def generate(scenario: Scenario) -> Exogenous:
    """Draw the run's exogenous sequences (deterministic for a given scenario and seed)."""
    rates = scenario.rates
    h = 1.0 / rates.control_hz
    n_c = round(scenario.duration_s * rates.control_hz)
    n_g = -(-n_c // rates.steps_per_guidance)
    t = np.arange(n_c + 1) * h
    # Target: exact double integrator, acceleration sampled at the start of each control step.
    tgt = scenario.target
    accel = np.zeros((n_c + 1, 2))
    starts = np.array([seg.start_s - 1e-12 for seg in tgt.segments])
    if starts.size and np.all(np.diff(starts) >= 0):  # the usual case: each step's segment by bisection
        table = np.vstack([np.zeros(2), [seg.accel_mps2 for seg in tgt.segments]])
        accel[:] = table[np.searchsorted(starts, t, side="right")]
    else:  # later segments win where they overlap
        for seg in tgt.segments:
            accel[t >= seg.start_s - 1e-12] = seg.accel_mps2
    planar = np.zeros((n_c + 1, 4))
    planar[0] = [tgt.position_m[0], tgt.velocity_mps[0], tgt.position_m[1], tgt.velocity_mps[1]]
    vel = planar[0, [1, 3]] + np.vstack([np.zeros(2), np.cumsum(accel[:-1] * h, axis=0)])
    pos = planar[0, [0, 2]] + np.vstack([np.zeros(2), np.cumsum(vel[:-1] * h + 0.5 * accel[:-1] * h * h, axis=0)])
    planar[:, [0, 2]], planar[:, [1, 3]] = pos, vel
    target, az = _columns(_target_map(scenario.terrain, TARGET_ROWS), planar, accel)
    target_accel = np.column_stack([accel, az.ravel()])
    # Disturbances, held over each control step.
    d = scenario.disturbance
    tc = t[:-1]
    w = np.zeros((tc.size, 6))
    for i, k in enumerate(("z", "x", "y", "phi", "theta", "psi")):
        if getattr(d, k).amplitude != 0.0:
            w[:, i] = _channel(getattr(d, k), tc)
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
    return Exogenous(t=t, target=target, target_accel=target_accel, w=w, uav_error=uav_error,
                     mt_error=mt_error, accel_error=accel_error)
