"""Sweep throughput: full 250 s paper-nominal runs per hour on the local process pool, and the parent's
peak memory. Run: ``python benchmarks/sweep_throughput.py [--runs 40] [--workers 2]``.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time

from gmt_mpc.sweeps import sweep


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=40, help="runs (seeds) in the sweep")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = sweep("paper-nominal", {"translational.N": [3]}, seeds=args.runs, workers=args.workers,
                    out=f"{tmp}/sweep", progress=False)
        wall = time.perf_counter() - t0
    runs = res.rows["run_id"].nunique()
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    sim = res.rows["sim_wall_s"].median()
    print(f"{runs} full 250 s runs (2 vehicles each) on {args.workers} workers in {wall:.1f} s: "
          f"{3600 * runs / wall:.0f} runs/hour (goal >= 1000)")
    print(f"per run: simulation loop median {sim:.2f} s; the rest is set-up, I/O and process start-up")
    print(f"parent peak RSS: {peak_mib:.0f} MiB")


if __name__ == "__main__":
    main()
