"""Closed-loop sequences of eq. (50) instances: what the exact solver meets in MPC, step after step.

One error loop (eq. 43-48) closed by its own constrained MPC, kicked at random so that the output and
input bounds of eq. (50) take turns being active. Consecutive instances are close, as in the closed loop
(the warm start's case); shuffled, they are independent draws (the walk's case).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..models.error_dynamics import ErrorModel
from ..mpc import LinearMPC

#: The bounds of the benchmark's eq. (50): position error in [-2, 3] m, relative acceleration in [-4, 4] m/s^2.
BOUNDS = {"lower": -2.0, "upper": 3.0, "u_min": -4.0, "u_max": 4.0}

#: The horizons ``(P, N)`` of the benchmark (issue 11): the paper's, and three larger ones.
SIZES = ((3, 2), (10, 3), (20, 10), (30, 20))


@dataclass(frozen=True)
class Trajectory:
    """``states[k]`` is the error state ``[e, de/dt, int e]`` at step k; ``mpc`` the loop's controller."""

    mpc: LinearMPC
    states: np.ndarray


def trajectory(P: int, N: int, steps: int = 500, seed: int = 0, Ts: float = 0.1) -> Trajectory:
    """A closed loop of ``steps`` guidance steps under :data:`BOUNDS`, with a velocity kick every 20 steps.

    The weights are the paper's altitude loop (Table 2: Q = diag(500, 500, 1000), R = 1); the first state
    falls fast towards the lower bound.
    """
    mpc = LinearMPC(ErrorModel(Ts, "exact"), P=P, N=N, Q=[500.0, 500.0, 1000.0], R=1.0)
    rng = np.random.default_rng(seed)
    a, b = mpc.model.A, mpc.model.B[:, 0]
    e = np.array([-1.5, -3.0, 0.0])
    states = np.empty((steps, 3))
    for k in range(steps):
        states[k] = e
        u = mpc.solve_constrained(e, **BOUNDS).u[0]
        e = a @ e + b * u
        if k % 20 == 19:
            e[1] += rng.choice([-1.0, 1.0]) * rng.uniform(1.0, 3.0)
    return Trajectory(mpc, states)
