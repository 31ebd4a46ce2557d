"""Peak memory of a long run: paper-nominal for 20,000 s (two vehicles), the full-rate logs streamed to disk
(and read back from there: no guidance rows are held in memory) and the control-rate log kept in memory at
``--log-rate`` (default 1 Hz). Reports the peak RSS of the process (the goal: under 300 MB) after each
phase (imports, the engine's build, the run, its summary), the files written and the wall time;
``--write-run`` also writes the run's results as ``gmt-mpc run --stream --no-plots`` does (timeseries.csv
in blocks, from the streamed files; timeseries.npz; summary.json). Run:

    python benchmarks/long_run_memory.py [--duration 20000] [--log-rate 1] [--engine auto] [--write-run]
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from gmt_mpc import config  # noqa: E402
from gmt_mpc.metrics import summarise  # noqa: E402
from gmt_mpc.output import write_run  # noqa: E402
from gmt_mpc.sim import compiled  # noqa: E402
from gmt_mpc.sim.loop import choose_engine, simulate  # noqa: E402


def _rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=20000.0)
    ap.add_argument("--log-rate", type=float, default=1.0)
    ap.add_argument("--engine", default="auto")
    ap.add_argument("--write-run", action="store_true", help="also write the results (output.write_run)")
    args = ap.parse_args()
    sc = config.load("paper-nominal", [f"duration_s={args.duration}"])
    imported = _rss_mib()
    if choose_engine(sc, args.engine) == "compiled":
        compiled.engine(sc)  # built (and compiled) before the run
    before = _rss_mib()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = simulate(sc, progress=False, engine=args.engine, log_rate_hz=args.log_rate, stream=tmp)
        s = summarise(res)
        wall = time.perf_counter() - t0
        sizes = {name: os.path.getsize(path) / 2**20 for name, path in res.streamed.items()}
        rows = {name: np.load(path, mmap_mode="r").shape[0] for name, path in res.streamed.items()}
        simulated_rss = _rss_mib()
        print(f"peak RSS after the imports {imported:.0f} MiB, the engine's build {before:.0f} MiB, the run and "
              f"its summary {simulated_rss:.0f} MiB")
        if args.write_run:
            t1 = time.perf_counter()
            write_run(res, Path(tmp), plots=False)
            csv_mib = os.path.getsize(Path(tmp) / "timeseries.csv") / 2**20
            print(f"write_run: {time.perf_counter() - t1:.1f} s, timeseries.csv {csv_mib:.0f} MiB; peak RSS after "
                  f"the simulation {simulated_rss:.0f} MiB, after writing {_rss_mib():.0f} MiB")
    print(f"{sc.name}, {args.duration:.0f} s, {len(sc.vehicles)} vehicles, engine {res.engine}: {wall:.1f} s wall "
          f"(real-time factor {args.duration / wall:,.0f}), complete: {s['complete']}")
    print(f"peak RSS {_rss_mib():.0f} MiB = {_rss_mib() * 2**20 / 1e6:.0f} MB (goal < 300 MB); in memory: the "
          f"control log at {args.log_rate:g} Hz; the guidance log is read from its file")
    for name in sorted(sizes):
        print(f"  streamed {name}.npy: {rows[name]} rows, {sizes[name]:.0f} MiB")


if __name__ == "__main__":
    main()
