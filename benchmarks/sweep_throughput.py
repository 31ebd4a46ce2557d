"""Sweep throughput: full 250 s paper-nominal runs (two vehicles each) per hour on the local process pool,
with the peak memory of a worker. BLAS and OpenMP are capped at one thread (set here, before numpy loads,
and inherited by the spawned workers): on busy cores, threads fight each other. Each worker builds the
compiled engine once (the binary is compiled once, on disk) and reuses it for every seed.

    python benchmarks/sweep_throughput.py [--runs 200] [--workers 2] [--setup-repeat 15]
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

from gmt_mpc.sim import compiled  # noqa: E402
from gmt_mpc.sweeps import sweep  # noqa: E402


def _setup_reuse(repeat: int) -> None:
    """One worker's run (``sweeps.run_one``) with the grid point's scenario loaded once and given each seed,
    against loading it for every run, alternated in this process: medians and their ratio."""
    import numpy as np

    from gmt_mpc import sweeps

    plan = sweeps.plan("paper-nominal", {"translational.N": [3]}, list(range(repeat + 1)))
    sweeps.run_one("paper-nominal", [], plan[0])  # warm-up
    reused, fresh = [], []
    for run in plan[1:]:
        for times, clear in ((reused, False), (fresh, True)):
            if clear:
                sweeps._LOADED.clear()
            t0 = time.perf_counter()
            sweeps.run_one("paper-nominal", [], run)
            times.append(time.perf_counter() - t0)
    a, b = float(np.median(reused)), float(np.median(fresh))
    print(f"one run in a worker (run_one, {repeat} pairs alternated): scenario reused {a * 1e3:.1f} ms, loaded "
          f"every run {b * 1e3:.1f} ms (median): {b / a:.2f}x, {(b - a) * 1e3:.1f} ms saved per run")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=200, help="runs (seeds) in the sweep")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--setup-repeat", type=int, default=15, help="pairs of runs timed for the set-up reuse")
    args = ap.parse_args()
    from gmt_mpc import config

    print("load average (1, 5, 15 min) at the start: {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    t0 = time.perf_counter()
    compiled.engine(config.load("paper-nominal"))  # compiles the binary if it is not cached yet
    print(f"engine ready in {time.perf_counter() - t0:.1f} s (the workers find the binary on disk)")
    _setup_reuse(args.setup_repeat)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = sweep("paper-nominal", {"translational.N": [3]}, seeds=args.runs, workers=args.workers,
                    out=f"{tmp}/sweep", progress=False)
        wall = time.perf_counter() - t0
    runs = res.rows["run_id"].nunique()
    errors = int(res.rows["error"].notna().sum()) if "error" in res.rows else 0
    worker_mib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    parent_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    sim = res.rows.drop_duplicates("run_id")["sim_wall_s"]
    print(f"{runs} full 250 s runs on {args.workers} workers in {wall:.1f} s, worker start-up included: "
          f"{3600 * runs / wall:,.0f} runs/hour (goal >= 100,000); {errors} rows with an error")
    print(f"per run, simulation loop: median {sim.median() * 1e3:.1f} ms, p99 {sim.quantile(0.99) * 1e3:.1f} ms; "
          f"the rest is scenario loading, exogenous sequences, summaries, I/O and process start-up")
    print(f"peak RSS: largest worker {worker_mib:.0f} MiB, parent {parent_mib:.0f} MiB")
    print("load average (1, 5, 15 min) at the end: {:.2f} {:.2f} {:.2f} on {} cores".format(*os.getloadavg(),
                                                                                      os.cpu_count()))


if __name__ == "__main__":
    main()
