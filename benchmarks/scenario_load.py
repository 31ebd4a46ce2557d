"""Loading a scenario with many target segments: the median and p99 over repeats, for a few list lengths.

The rules of a long list are checked once per element, and their messages are formatted only when one breaks
(docs/reliability.md). Run:

    python benchmarks/scenario_load.py [--segments 100 1000 10000] [--repeat 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gmt_mpc import config


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--segments", type=int, nargs="+", default=[100, 1000, 10000])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    print("| segments | median s | p99 s | per segment us |")
    print("|---:|---:|---:|---:|")
    for n in args.segments:
        data = config.read("paper-nominal")
        data["target"] = {"segments": [{"start_s": float(i), "accel_mps2": [0.0, 0.0]} for i in range(n)]}
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            config.from_dict(data)
            times.append(time.perf_counter() - t0)
        med = float(np.median(times))
        print(f"| {n} | {med:.3f} | {np.percentile(times, 99):.3f} | {1e6 * med / n:.1f} |")


if __name__ == "__main__":
    main()
