"""The stress grid: where the altitude law (eq. 20) helps, with eq. (50)'s input bounds on.

Around a base case (``paper-accel-error`` with ``translational.input_bounds = true``, started at 4 m so
that eq. (19) holds at k = 0 for every epsilon of the grid), one factor changes at a time:

* the wind (§5's translational channels) times 2 and 3;
* the target's burst at 80 s and at 110 s (during the x and y wind) instead of 30 s;
* hills of 2 m at 20 m and 5 m at 40 m wavelength under the target;
* epsilon (eq. 14) of 0.5 and 1.5 m instead of 2;
* the sensor errors (eq. 10) times 2 and 3 (the guidance keeps Table 3's bounds: a stress beyond design).

Each of those is crossed with the burst magnitude as a fraction of the tilt authority g tan(0.25 rad) =
2.5 m/s^2, and with seeds. The claims checked on every (case, seed): Quad1 does not diverge, Quad1's FOV
retention is at least Quad2's, and Quad1's motors saturate on at most 1 % of control steps. What the full
grid found (``benchmarks/stress_grid.py``; docs/paper-notes.md, "Stress grid") is that the first and the last
hold everywhere, the second not everywhere.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

from ..build import load as _load_checked
from ..config import assignment, to_dict

BASE = "paper-accel-error"
BASE_OVERRIDES = ("translational.input_bounds=true", "initial.xi=[4.0, 0.0, 0.5, 0.0, 0.5, 0.0]")
#: Burst magnitudes per axis, as fractions of the tilt authority g tan(limit).
RATIOS = (0.6, 0.9, 1.0, 1.1, 1.3)
#: The claims' thresholds.
MAX_SATURATED_FRACTION = 0.01


def load(source: str, overrides: Sequence[str]) -> Any:
    """The checked scenario, without the Lemma-1 warning that ``paper-accel-error`` gives (Table 3)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return _load_checked(source, list(overrides))


@dataclass(frozen=True)
class Case:
    """One point of the grid: a factor's level and a burst."""

    factor: str  #: "base", "wind", "burst time", "hills", "epsilon", "noise"
    level: str  #: e.g. "x2", "80 s", "5 m / 40 m"
    ratio: float  #: burst magnitude / tilt authority
    burst_s: float
    overrides: tuple[str, ...]
    duration_s: float

    @property
    def label(self) -> str:
        return f"{self.factor} {self.level}, burst {self.ratio:g} at {self.burst_s:g} s"


def burst(start_s: float, accel: float) -> list[dict[str, Any]]:
    """The target's manoeuvre: a 7 s burst of ``accel`` m/s^2 per axis at ``start_s``, braked back 20 s later.

    The same shape as ``paper-accel-error`` (half-magnitude ramps of 1 s), after its 0-5 s start.
    """
    out = [{"start_s": 0.0, "accel_mps2": [0.4, 0.0]}, {"start_s": 5.0, "accel_mps2": [0.0, 0.0]}]
    for t0, sign in ((start_s, 1.0), (start_s + 20.0, -1.0)):
        for dt, frac in ((0.0, 0.5), (1.0, 1.0), (6.0, 0.5), (7.0, 0.0)):
            a = sign * frac * accel
            out.append({"start_s": t0 + dt, "accel_mps2": [a, a]})
    return out


def _factors(short: bool) -> list[tuple[str, str, float, tuple[str, ...]]]:
    """(factor, level, burst start, overrides) of each level, the base first."""
    base = load(BASE, list(BASE_OVERRIDES))
    wind = to_dict(base.disturbance)

    def scaled(k: float) -> tuple[str, ...]:
        return tuple(assignment(f"disturbance.{ch}", {**wind[ch], "amplitude": k * wind[ch]["amplitude"]})
                     for ch in ("z", "x", "y"))

    def noise(k: float) -> tuple[str, ...]:
        s = base.sensors
        return (assignment("sensors.uav_error_m", [k * e for e in s.uav_error_m]),
                assignment("sensors.mt_error_m", [k * e for e in s.mt_error_m]))

    def hills(amp: float, wl: float) -> tuple[str, ...]:
        return ('terrain.kind="hills"', f"terrain.amplitude_m={amp}", f"terrain.wavelength_m={wl}")

    levels = [("base", "-", 30.0, ()), ("hills", "5 m / 40 m", 30.0, hills(5, 40))]
    if short:  # the wind blows from 40 s (z) and 70 s (x): the short grid's wind case bursts during it
        return [*levels, ("wind", "x2, burst 80 s", 80.0, scaled(2.0))]
    return [*levels, ("wind", "x2", 30.0, scaled(2.0)), ("wind", "x3", 30.0, scaled(3.0)),
            ("burst time", "80 s", 80.0, ()),
            ("burst time", "110 s", 110.0, ()), ("hills", "2 m / 20 m", 30.0, hills(2, 20)),
            ("epsilon", "0.5 m", 30.0, ("guidance.epsilon_m=0.5",)),
            ("epsilon", "1.5 m", 30.0, ("guidance.epsilon_m=1.5",)), ("noise", "x2", 30.0, noise(2.0)),
            ("noise", "x3", 30.0, noise(3.0))]


def cases(short: bool = False, ratios: Sequence[float] = RATIOS) -> list[Case]:
    """The grid: every factor level crossed with every burst ratio (``short``: 3 levels, runs to 30 s after
    the burst)."""
    base = load(BASE, list(BASE_OVERRIDES))
    authority = base.quadrotor.g * math.tan(base.quadrotor.attitude_limits[1])
    out = []
    for factor, level, t0, extra in _factors(short):
        duration = t0 + 30.0 if short else max(150.0, t0 + 45.0)
        for ratio in ratios:
            segs = assignment("target.segments", burst(t0, ratio * authority))
            out.append(Case(factor, level, ratio, t0, (*BASE_OVERRIDES, *extra, segs, f"duration_s={duration}"),
                            duration))
    return out


def run_case(case: Case, seed: int) -> dict[str, Any]:
    """One (case, seed): per vehicle its retention, divergence, saturation and QP use (never raises)."""
    import warnings

    from ..metrics import summarise
    from ..sim.loop import simulate

    row: dict[str, Any] = {"factor": case.factor, "level": case.level, "ratio": case.ratio,
                           "burst_s": case.burst_s, "seed": seed}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sc = load(BASE, [*case.overrides, f"seed={seed}"])
            s = summarise(simulate(sc, progress=False))
    except Exception as exc:  # a failed run is a row with its error
        return {**row, "error": f"{type(exc).__name__}: {exc}"}
    steps = max(1.0, s["simulated_s"] * sc.rates.control_hz)
    row["error"] = None
    row["diverged_at_s"] = s["diverged_at_s"]
    for name, key in (("proposed", "q1"), ("fixed-altitude", "q2")):
        v = s["vehicles"][name]
        row[f"{key}_retention"] = v["fov_retention"]
        row[f"{key}_saturated_fraction"] = v["saturated_steps"] / steps
        row[f"{key}_gamma_min"] = v["gamma_min"]
        row[f"{key}_qp_rate"] = v["fallback_count"] / max(1.0, s["simulated_s"] * sc.rates.guidance_hz)
    return row


def run(grid: Sequence[Case], seeds: Sequence[int], workers: int = 2) -> Iterator[dict[str, Any]]:
    """Rows of every (case, seed), as they finish (a process pool when ``workers > 1``)."""
    jobs = [(c, s) for c in grid for s in seeds]
    if workers <= 1:
        yield from (run_case(c, s) for c, s in jobs)
        return
    import multiprocessing

    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        yield from pool.map(run_case, *zip(*jobs, strict=True))


def violations(row: dict[str, Any]) -> list[str]:
    """Which of the claims a row breaks (empty: all hold)."""
    if row.get("error"):
        return [f"run failed: {row['error']}"]
    out = []
    if row["diverged_at_s"] is not None:
        out.append(f"diverged at {row['diverged_at_s']:.1f} s")
    if row["q1_retention"] < row["q2_retention"]:
        out.append(f"Quad1 retention {row['q1_retention']:.3f} < Quad2's {row['q2_retention']:.3f}")
    if row["q1_saturated_fraction"] > MAX_SATURATED_FRACTION:
        out.append(f"Quad1 motors saturated on {100 * row['q1_saturated_fraction']:.2f} % of steps")
    return out


def figure(rows: Sequence[dict[str, Any]]) -> Any:
    """FOV retention of Quad1 and Quad2 against burst / tilt authority, one panel per factor level: the
    mean over seeds as a line, each seed as a dot (Quad1's nudged left, Quad2's right)."""
    import numpy as np
    from matplotlib.figure import Figure

    levels = list(dict.fromkeys((r["factor"], r["level"]) for r in rows))
    cols = 4
    fig = Figure(figsize=(3.2 * cols, 2.6 * math.ceil(len(levels) / cols)), layout="constrained")
    axes = fig.subplots(math.ceil(len(levels) / cols), cols, squeeze=False, sharex=True, sharey=True).ravel()
    for ax, (factor, level) in zip(axes, levels, strict=False):
        sel = [r for r in rows if (r["factor"], r["level"]) == (factor, level) and not r.get("error")]
        ratios = sorted({r["ratio"] for r in sel})
        for key, label, style, shift in (("q1", "Quad1 (eq. 20)", "o-", -0.012), ("q2", "Quad2 (fixed)", "s--", 0.012)):
            mean = [np.mean([r[f"{key}_retention"] for r in sel if r["ratio"] == x]) for x in ratios]
            (line,) = ax.plot(ratios, mean, style, lw=1.2, ms=4, label=f"{label}, mean", alpha=0.85)
            seeds = [(r["ratio"] + shift, r[f"{key}_retention"]) for r in sel]  # each seed, nudged apart
            ax.plot(*zip(*seeds, strict=True), ".", ms=3, color=line.get_color(), alpha=0.5)
        ax.axvline(1.0, color="0.6", lw=0.8)
        ax.set_title(f"{factor}: {level}" if level != "-" else factor, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[len(levels):]:
        ax.set_visible(False)
    axes[0].legend(fontsize=8)
    fig.supxlabel("burst per axis / tilt authority g tan(0.25)")
    fig.supylabel("FOV retention (line: mean over seeds; dots: each seed)")
    return fig
