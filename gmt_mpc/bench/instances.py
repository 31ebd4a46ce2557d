"""Instance sets of the fallback QP (eq. 50): every QP call of closed-loop runs, and seeded random states.

An instance is the QP's parameter ``x = [e, lower]`` (the altitude error state and the bound); a set
keeps the MPC whose constraint QP it parametrises.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..build import load, translational_mpc
from ..models.error_dynamics import ErrorModel
from ..mpc import LinearMPC
from ..sim.loop import simulate

#: Overrides that start 1 m up (gamma(0) < 0), so that the altitude QP is needed from the first steps.
LOW_START = ("initial.xi=[1.0,0.0,0.5,0.0,0.5,0.0]", "initial.allow_below_eq19=true")


@dataclass(frozen=True)
class InstanceSet:
    """QPs of one MPC: its constraint QP and the parameters x = [e, lower] to solve it for."""

    label: str
    mpc: LinearMPC
    xs: np.ndarray  # (n, 4)
    source: str  # "recorded" or "random"


def _mpc(disc: str, P: int, N: int, Q: Sequence[float], R: float) -> LinearMPC:
    return LinearMPC(ErrorModel(0.1, disc), P, N, Q, R)


def recorded(seeds: Sequence[int]) -> list[InstanceSet]:
    """Every QP call of closed-loop runs of the bundled scenarios, started at z = 1 m."""
    out = []
    for name in ("paper-nominal", "paper-accel-error", "terrain", "paper-literal"):
        xs = []
        sc = None
        for seed in seeds:
            sc = load(name, [f"seed={seed}", *LOW_START, "duration_s=30"])
            res = simulate(sc, progress=False)
            xs += [calls for calls in res.qp_calls.values() if calls.size]
        if xs and sc is not None:
            mpc = translational_mpc(sc)
            out.append(InstanceSet(f"{name} ({mpc.model.discretization}, P={mpc.P}, N={mpc.N})", mpc,
                                   np.vstack(xs), "recorded"))
    return out


def random_sets(n: int, seed: int) -> list[InstanceSet]:
    """Seeded random error states, half of them with the closed form breaking e_z >= -epsilon."""
    rng = np.random.default_rng(seed)
    out = []
    for disc in ("euler", "exact"):
        for P, N, Q, R in ((3, 2, (500.0, 500.0, 1000.0), 1.0), (10, 3, (30.0, 10.0, 30.0), 1.0)):
            mpc = _mpc(disc, P, N, Q, R)
            active, inactive = [], []
            while len(active) < n // 2 or len(inactive) < n - n // 2:
                e = np.array([rng.uniform(-2.0, 0.5), rng.uniform(-3.0, 1.0), rng.uniform(-1.0, 1.0)])
                lower = -rng.uniform(1.0, 3.0)
                x = np.append(e, lower)
                bucket = active if mpc.needs_qp(e, lower) else inactive
                if len(bucket) < (n // 2 if bucket is active else n - n // 2):
                    bucket.append(x)
            out.append(InstanceSet(f"random ({disc}, P={P}, N={N})", mpc, np.array(active + inactive), "random"))
    return out
