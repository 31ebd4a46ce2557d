"""Instance sets of the fallback QP (eq. 50): every QP call of closed-loop runs, and seeded random states.

An instance is the QP's parameter ``x = [e, lower, upper, u_min, u_max]`` with the bounds its layout has
(the altitude error state and the bounds of eq. 50); a set keeps the MPC and the bound layout whose QP it
parametrises.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..build import load, translational_mpc
from ..models.error_dynamics import ErrorModel
from ..mpc import ConstrainedMPC, Layout, LinearMPC
from ..sim.loop import simulate

#: Overrides that start 1 m up (gamma(0) < 0), so that the altitude QP is needed from the first steps.
LOW_START = ("initial.xi=[1.0,0.0,0.5,0.0,0.5,0.0]", "initial.allow_below_eq19=true")


@dataclass(frozen=True)
class InstanceSet:
    """QPs of one MPC: its constraint QP for a bound layout and the parameters x to solve it for."""

    label: str
    mpc: LinearMPC
    xs: np.ndarray  # (n, parameters): [e, lower] or [e, lower, u_min, u_max]
    source: str  # "recorded" or "random"
    layout: Layout = field(default_factory=lambda: Layout(lower=1))

    @property
    def family(self) -> str:
        """The set's kind without its model and sizes, e.g. ``"random bounded"`` or ``"recorded constrained"``."""
        return self.label.split(" (")[0] if self.source == "random" else f"recorded {self.label.split(' (')[0]}"

    @property
    def layout_name(self) -> str:
        """The bounds of eq. (50) the set's QP has, e.g. ``"lower+upper+u_min+u_max"``."""
        return "+".join(k for k in ("lower", "upper", "u_min", "u_max") if getattr(self.layout, k))

    @property
    def loop(self) -> ConstrainedMPC:
        """The MPC's constrained problem for this set's bound layout."""
        return self.mpc.constrained(self.layout)


def _mpc(disc: str, P: int, N: int, Q: Sequence[float], R: float) -> LinearMPC:
    return LinearMPC(ErrorModel(0.1, disc), P, N, Q, R)


def recorded(seeds: Sequence[int]) -> list[InstanceSet]:
    """Every QP call of closed-loop runs of the bundled scenarios, started at z = 1 m."""
    out = []
    for name in ("paper-nominal", "paper-accel-error", "terrain", "paper-literal", "constrained"):
        xs = []
        sc = None
        for seed in seeds:
            sc = load(name, [f"seed={seed}", *(LOW_START if name != "constrained" else ()), "duration_s=30"])
            res = simulate(sc, progress=False)
            xs += [calls for calls in res.qp_calls.values() if calls.size]
        if xs and sc is not None:
            mpc = translational_mpc(sc)
            bounded = Layout(lower=1, u_min=1, u_max=1) if sc.translational.input_bounds else Layout(lower=1)
            out.append(InstanceSet(f"{name} ({mpc.model.discretization}, P={mpc.P}, N={mpc.N})", mpc,
                                   np.vstack(xs), "recorded", bounded))
    return out


def random_states(loop: ConstrainedMPC, n: int, rng: np.random.Generator, layout: Layout) -> np.ndarray:
    """``n`` seeded random parameters of ``loop``'s QP, half of them with the closed form breaking a bound.

    ``e`` is drawn in [-2, 0.5] x [-3, 1] x [-1, 1]; ``lower`` in [-3, -1] m, ``upper`` in [1, 3] m, the input
    bounds 3 to 12 m/s^2 each way (so that some instances are softened), each where the layout has it.
    """
    active: list[np.ndarray] = []
    inactive: list[np.ndarray] = []
    while len(active) < n // 2 or len(inactive) < n - n // 2:
        e = [rng.uniform(-2.0, 0.5), rng.uniform(-3.0, 1.0), rng.uniform(-1.0, 1.0)]
        upper = [rng.uniform(1.0, 3.0)] if layout.upper else []
        box = [-rng.uniform(3.0, 12.0), rng.uniform(3.0, 12.0)] if layout.u_max else []
        x = np.array([*e, -rng.uniform(1.0, 3.0), *upper, *box])
        bucket = active if loop.needs_qp(x) else inactive
        if len(bucket) < (n // 2 if bucket is active else n - n // 2):
            bucket.append(x)
    return np.array(active + inactive)


#: The random sets' bound layouts (eq. 50) and their names.
RANDOM_LAYOUTS = (("random", Layout(lower=1)), ("random bounded", Layout(lower=1, u_min=1, u_max=1)),
                  ("random two-sided", Layout(lower=1, upper=1, u_min=1, u_max=1)))


def random_sets(n: int, seed: int) -> list[InstanceSet]:
    """Seeded random error states (:func:`random_states`), half of them with the closed form breaking a bound.

    For each discretisation and (P, N): the lower bound ``e_z >= lower`` alone; with input bounds
    ``u_min <= E <= u_max``; and with both output bounds and the input bounds.
    """
    rng = np.random.default_rng(seed)
    out = []
    for disc in ("euler", "exact"):
        for P, N, Q, R in ((3, 2, (500.0, 500.0, 1000.0), 1.0), (10, 3, (30.0, 10.0, 30.0), 1.0)):
            mpc = _mpc(disc, P, N, Q, R)
            for kind, layout in RANDOM_LAYOUTS:
                xs = random_states(mpc.constrained(layout), n, rng, layout)
                out.append(InstanceSet(f"{kind} ({disc}, P={P}, N={N})", mpc, xs, "random", layout))
    return out
