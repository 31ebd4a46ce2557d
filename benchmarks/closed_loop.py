"""Wall time and real-time factor of a closed-loop scenario (default: paper-nominal, 250 s, two vehicles).

The baseline, measured in the same run, is the same closed loop with the inner loop evaluated step by step
from Python (``engine="reference"``: one CasADi call per model function per control step), over the first
``--baseline-s`` seconds and scaled to the whole run. Run:

    python benchmarks/closed_loop.py [SCENARIO] [--repeat 5] [--baseline-s 25]
"""

from __future__ import annotations

import argparse

import numpy as np

from gmt_mpc import config
from gmt_mpc.sim.loop import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario", nargs="?", default="paper-nominal")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--baseline-s", type=float, default=25.0, help="simulated seconds of the slow baseline")
    args = ap.parse_args()
    sc = config.load(args.scenario)
    simulate(sc, progress=False)  # warm-up run (imports, first allocations)
    walls = np.array([simulate(sc, progress=False).sim_wall_s for _ in range(args.repeat)])
    short = config.load(args.scenario, [f"duration_s={args.baseline_s}"])
    base_short = simulate(short, progress=False, engine="reference").sim_wall_s
    fast_short = np.median([simulate(short, progress=False).sim_wall_s for _ in range(args.repeat)])
    base = base_short * sc.duration_s / args.baseline_s
    med = float(np.median(walls))
    nveh = len(sc.vehicles)
    print(f"{sc.name}: {sc.duration_s:.0f} s simulated, {nveh} vehicles, {args.repeat} runs")
    print(f"compiled:  median {med:.3f} s, max {walls.max():.3f} s, real-time factor {sc.duration_s / med:.0f} "
          f"({nveh * sc.duration_s / med:.0f} vehicle-seconds per second)")
    print(f"reference (step by step, {args.baseline_s:.0f} s scaled): {base:.2f} s, real-time factor "
          f"{sc.duration_s / base:.0f}")
    print(f"speed-up over the reference, same {args.baseline_s:.0f} s: {base_short / fast_short:.1f}x")


if __name__ == "__main__":
    main()
