"""How closely the two engines agree, run by run: the bundled scenarios and cells of the stress grid.

For each run, both engines (``compiled`` and ``python``, the same scenario and seed): the largest difference
of the control-rate time series (absolute, and relative to the column's range), the largest relative
difference of ``gamma_min``, and each vehicle's ``lost_steps`` and whether it never lost the target. The
engines run the same definitions, so they differ by rounding; a closed loop that amplifies rounding (an
altitude QP whose answer moves 200 times as much as its parameter, flipping between softened and optimal
steps) turns 1e-16 into visible differences. This script measures that instead of claiming 1e-9 for every
run (docs/architecture.md, "Checks").

    python benchmarks/engine_agreement.py [--stress-seeds 2]
"""

from __future__ import annotations

import argparse
import os
import warnings

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import numpy as np  # noqa: E402

from gmt_mpc import config  # noqa: E402
from gmt_mpc.errors import LemmaWarning  # noqa: E402
from gmt_mpc.metrics import summarise  # noqa: E402
from gmt_mpc.sim.loop import simulate  # noqa: E402

#: The stress grid's base case (sweeps/stress-map.toml) and the cells measured.
STRESS = ["translational.input_bounds=true", "initial.xi=[4.0, 0.0, 0.5, 0.0, 0.5, 0.0]", "duration_s=150"]
CELLS = ((1.0, 1.0), (1.0, 2.0), (0.9, 2.0), (1.3, 3.0))


def compare(sc: config.Scenario) -> str:
    """One line: both engines on ``sc``."""
    a, b = (simulate(sc, progress=False, engine=e) for e in ("compiled", "python"))
    sa, sb = (summarise(r)["vehicles"] for r in (a, b))
    parts = []
    for v in sc.vehicles:
        ca, cb = np.asarray(a.vehicles[v].control), np.asarray(b.vehicles[v].control)
        n = min(len(ca), len(cb))
        diff = np.abs(ca[:n] - cb[:n])
        nan_mismatch = int(np.sum(np.isnan(ca[:n]) != np.isnan(cb[:n])))
        gamma = abs(sa[v]["gamma_min"] - sb[v]["gamma_min"]) / max(abs(sb[v]["gamma_min"]), 1e-300)
        kept = "same" if (sa[v]["lost_steps"] == 0) == (sb[v]["lost_steps"] == 0) else "DIFFERENT"
        parts.append(f"{v}: max|d| state {np.nanmax(diff[:, :12]):.1e}, any column {np.nanmax(diff):.1e}, "
                     f"gamma_min rel {gamma:.1e}, lost {sa[v]['lost_steps']}/{sb[v]['lost_steps']}, never-lost {kept}"
                     + (f", NaN in one engine only: {nan_mismatch}" if nan_mismatch else ""))
    steps = "" if a.steps == b.steps else f" STEPS DIFFER: {a.steps} compiled, {b.steps} python;"
    return f"{sc.name} seed {sc.seed}:{steps} " + "; ".join(parts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stress-seeds", type=int, default=2, help="seeds per stress cell")
    args = ap.parse_args()
    warnings.simplefilter("ignore", LemmaWarning)
    for name in config.bundled():
        print(compare(config.load(name)), flush=True)
    print(compare(config.load("paper-accel-error", ["translational.input_bounds=true"])), "(input bounds on)")
    for acc, wind in CELLS:
        for seed in range(args.stress_seeds):
            sc = config.load("paper-accel-error", [*STRESS, f"target.accel_scale={acc}",
                                                   f"disturbance.translational_scale={wind}", f"seed={seed}"])
            print(f"stress accel x{acc} wind x{wind}:", compare(sc), flush=True)


if __name__ == "__main__":
    main()
