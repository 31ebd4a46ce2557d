"""The target's double integrator summed over a whole run at once: the definition that the block-by-block
sequences of ``gmt_mpc.sim.exogenous`` must equal bit for bit (tests/test_exogenous_blocks.py and others)."""

from __future__ import annotations

import numpy as np

from gmt_mpc.config import Scenario


def target_in_one_piece(sc: Scenario, n_c: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(t, accel, vel, pos)`` at the ``n_c + 1`` control steps: each segment's acceleration from the first
    step ``t >= start_s - 1e-12``, then ``v`` and ``p`` summed step by step from the scenario's start
    (``p += v h + a h^2 / 2``, ``v += a h``), in the plane (x, y)."""
    h = 1.0 / sc.rates.control_hz
    t = np.arange(n_c + 1) * h
    accel = np.zeros((t.size, 2))
    for seg in sc.target.segments:
        accel[t >= seg.start_s - 1e-12] = seg.accel_mps2
    p0, v0 = np.array(sc.target.position_m), np.array(sc.target.velocity_mps)
    vel = v0 + np.vstack([np.zeros(2), np.cumsum(accel[:-1] * h, axis=0)])
    pos = p0 + np.vstack([np.zeros(2), np.cumsum(vel[:-1] * h + 0.5 * accel[:-1] * h * h, axis=0)])
    return t, accel, vel, pos
