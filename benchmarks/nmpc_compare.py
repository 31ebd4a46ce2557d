"""The three vehicles (eq. 20, eq. 29, the FOV-constrained NMPC) on every bundled scenario and the stress grid.

    python benchmarks/nmpc_compare.py [--grid short|full|none] [--seeds 1] [--ratios 0.6,1,1.3] [--workers 2]
                                      [--out runs/nmpc-compare]
                                      [--set nmpc.solver="sqpmethod:qpoases"] [--ideal runs/x/rows.csv]
                                      [--resume]
    python benchmarks/nmpc_compare.py --from-rows runs/rt/rows.csv --ideal runs/ideal/rows.csv --out runs/both

Writes ``rows.csv``, ``table.md`` and ``compare.png`` into ``--out`` and prints the table (gmt_mpc.nmpc.compare).
``--ideal``: the rows of a run without a deadline (``--set nmpc.deadline_fraction=1000``), whose NMPC the
figure draws beside; ``--from-rows``: reuse a run's rows instead of running. ``--resume``: finish a stopped
run: the rows already in ``--out``'s rows.csv (same runs, same ``--set`` options, else a one-line error,
exit 2) are kept and only the missing runs are run (gmt_mpc.nmpc.compare.resume).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm import tqdm

from gmt_mpc.config import bundled
from gmt_mpc.nmpc import compare
from gmt_mpc.output import atomic_write, write_text


def _error(flag: str, exc: Exception) -> int:
    """Print the one-line error of ``flag`` and return the exit code 2."""
    print(f"nmpc_compare.py: error: {flag}: {exc}", file=sys.stderr)
    return 2


def _read(path: Path, flag: str) -> list[dict[str, Any]] | None:
    """The checked rows of ``path`` (gmt_mpc.nmpc.compare.read_rows), or None after a one-line error."""
    try:
        return compare.read_rows(path)
    except ValueError as exc:
        _error(flag, exc)
        return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", choices=("short", "full", "none"), default="full")
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--ratios", help="comma-separated burst ratios of the stress grid (default: all of "
                                     "gmt_mpc.bench.stress.RATIOS)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("runs/nmpc-compare"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--ideal", type=Path, help="rows.csv of a run without a deadline, drawn beside")
    ap.add_argument("--from-rows", type=Path, help="rows.csv of an earlier run: table and figure only")
    ap.add_argument("--resume", action="store_true",
                    help="keep the finished rows of --out's rows.csv (same runs and --set options) and run the rest")
    args = ap.parse_args()
    if args.seeds < 1 or args.workers < 1:
        ap.error(f"--seeds ({args.seeds}) and --workers ({args.workers}) must be >= 1")
    args.out.mkdir(parents=True, exist_ok=True)
    grid = {"short": True, "full": False, "none": None}[args.grid]
    if args.from_rows:
        rows = _read(args.from_rows, "--from-rows")
        if rows is None:
            return 2
    else:
        try:
            ratios = None if args.ratios is None else [float(r) for r in args.ratios.split(",")]
        except ValueError:
            ap.error(f"--ratios ({args.ratios!r}) must be comma-separated numbers")
        job_list = compare.jobs(list(bundled()), grid, range(args.seeds), args.set, ratios)
        rows = []
        if args.resume and (args.out / "rows.csv").exists():
            try:
                rows, job_list = compare.resume(job_list, compare.read_rows(args.out / "rows.csv"))
            except ValueError as exc:
                return _error("--resume", exc)
            print(f"--resume: {len(rows)} runs kept, {len(job_list)} to run", file=sys.stderr)
        for row in tqdm(compare.run(job_list, args.workers), total=len(job_list), desc="runs", file=sys.stderr,
                        disable=None):
            rows.append(row)  # rows.csv holds every finished run, so a stopped run keeps them
            atomic_write(args.out / "rows.csv", lambda tmp: pd.DataFrame(rows).to_csv(tmp, index=False))
    ideal = _read(args.ideal, "--ideal") if args.ideal else ()
    if ideal is None:
        return 2
    text = compare.markdown(rows, ideal) + "\n\n" + compare.seeds_table(rows, ideal)
    write_text(args.out / "table.md", text + "\n")
    fig = compare.figure(rows, ideal)
    atomic_write(args.out / "compare.png", lambda tmp: fig.savefig(tmp, dpi=110))
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
