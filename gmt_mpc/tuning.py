"""Why a tuning works or not: closed-loop poles of each loop and the separation of the cascade."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .build import rotational_mpc, translational_mpc
from .config import Scenario
from .mpc import LinearMPC


@dataclass(frozen=True)
class LoopPoles:
    """Closed-loop poles of one loop's receding-horizon MPC on its error model.

    Attributes
    ----------
    z : numpy.ndarray
        Discrete poles (eigenvalues of ``A + B K``).
    s : numpy.ndarray
        Their continuous equivalents ``ln(z) / Ts``, rad/s.
    gain : numpy.ndarray
        The first move of eq. (51), ``K = [k_e, k_de, k_int]``.
    filter_rad_s : float
        Pole of the reference filter stages, ``-ln(alpha) / Ts``.
    """

    z: np.ndarray
    s: np.ndarray
    gain: np.ndarray
    filter_rad_s: float

    @property
    def stable(self) -> bool:
        return bool(np.all(np.abs(self.z) < 1.0))

    @property
    def dominant_rad_s(self) -> float:
        """|s| of the slowest pole that is not the integral mode (the pole nearest 0 is left out)."""
        mags = np.sort(np.abs(self.s))
        return float(mags[1])

    @property
    def fastest_rad_s(self) -> float:
        return float(np.max(np.abs(self.s)))


def loop_poles(mpc: LinearMPC, alpha: float) -> LoopPoles:
    """The :class:`LoopPoles` of ``mpc`` with reference-filter pole ``alpha``."""
    z = mpc.poles
    ts = mpc.model.Ts
    s = np.log(z.astype(complex)) / ts
    return LoopPoles(z=z, s=s, gain=mpc.gain[0].copy(), filter_rad_s=-math.log(alpha) / ts)


def report(scenario: Scenario) -> dict[str, LoopPoles | float]:
    """Poles of the translational and rotational loops, and two separation ratios of the cascade.

    ``separation_dominant`` = rotational dominant |s| / translational dominant |s|;
    ``separation_fastest`` = rotational dominant |s| / translational fastest |s| (the conservative one).
    Both should be well above 1 for the cascade of §4 (attitude loop faster than the position loop).
    """
    t = loop_poles(translational_mpc(scenario), scenario.translational.alpha)
    r = loop_poles(rotational_mpc(scenario), scenario.rotational.alpha)
    return {"translational": t, "rotational": r,
            "separation_dominant": r.dominant_rad_s / t.dominant_rad_s,
            "separation_fastest": r.dominant_rad_s / t.fastest_rad_s}


def format_report(scenario: Scenario) -> str:
    """:func:`report` as text."""
    rep = report(scenario)
    lines = [f"{scenario.name}: closed-loop poles of the receding-horizon MPC on each error model"]
    for name in ("translational", "rotational"):
        lp = rep[name]
        assert isinstance(lp, LoopPoles)
        z = ", ".join(f"{p:.4f}" for p in lp.z)
        s = ", ".join(f"{p:.3g}" for p in lp.s)
        lines.append(f"  {name:13s} K = {np.array2string(lp.gain, precision=3)}  stable: {lp.stable}")
        lines.append(f"  {'':13s} z = {z}")
        lines.append(f"  {'':13s} s = {s} rad/s (dominant {lp.dominant_rad_s:.3g}, fastest {lp.fastest_rad_s:.3g})")
        lines.append(f"  {'':13s} reference filter pole {lp.filter_rad_s:.3g} rad/s")
    lines.append(f"  separation: rotational/translational dominant {rep['separation_dominant']:.1f}x, "
                 f"rotational dominant/translational fastest {rep['separation_fastest']:.1f}x")
    return "\n".join(lines)
