"""The three vehicles (eq. 20, eq. 29, the FOV-constrained NMPC) on every bundled scenario and the stress grid.

    python benchmarks/nmpc_compare.py [--grid short|full|none] [--seeds 1] [--workers 2] [--out runs/nmpc-compare]
                                      [--set nmpc.solver="sqpmethod:qpoases"]

Writes ``rows.csv``, ``table.md`` and ``compare.png`` into ``--out`` and prints the table (gmt_mpc.nmpc.compare).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from gmt_mpc.config import bundled
from gmt_mpc.nmpc import compare


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", choices=("short", "full", "none"), default="full")
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("runs/nmpc-compare"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    if args.seeds < 1 or args.workers < 1:
        ap.error(f"--seeds ({args.seeds}) and --workers ({args.workers}) must be >= 1")
    args.out.mkdir(parents=True, exist_ok=True)
    grid = {"short": True, "full": False, "none": None}[args.grid]
    job_list = compare.jobs(list(bundled()), grid, range(args.seeds), args.set)
    rows = list(tqdm(compare.run(job_list, args.workers), total=len(job_list), desc="runs", file=sys.stderr,
                     disable=None))
    pd.DataFrame(rows).to_csv(args.out / "rows.csv", index=False)
    text = compare.markdown(rows)
    (args.out / "table.md").write_text(text + "\n", encoding="utf-8")
    compare.figure(rows).savefig(args.out / "compare.png", dpi=110)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
