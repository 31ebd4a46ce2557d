"""The full stress grid of gmt_mpc.bench.stress: every claim checked on every (case, seed), and the figure.

    python benchmarks/stress_grid.py --seeds 5 --workers 2 --out runs/stress

Writes ``rows.csv``, ``summary.txt`` and ``retention.png`` into ``--out``; prints the summary table and
every broken claim. About 275 runs of 150 s: about 10 minutes on 2 cores.

Summary columns, per (factor, level, burst ratio) over the seeds: ``q1_retention``/``q2_retention`` the
mean FOV retention of Quad1/Quad2; ``q1_kept``/``q2_kept`` how many runs never lost the target;
``q1_sat_max`` the largest fraction of control steps with a saturated motor; ``q1_qp_rate`` the mean
fraction of guidance steps that called the altitude QP; ``diverged`` the runs that diverged; ``broken`` the
runs that break a claim (listed after the table).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from gmt_mpc.bench import stress


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("runs/stress"))
    args = parser.parse_args()
    if args.seeds < 1 or args.workers < 1:
        parser.error(f"--seeds ({args.seeds}) and --workers ({args.workers}) must be >= 1")
    try:  # the output folder is checked before the grid runs, so that no result is lost at the end
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / ".write-test").touch()
        (args.out / ".write-test").unlink()
    except OSError as exc:
        parser.error(f"--out ({str(args.out)!r}) cannot be written: {exc.strerror or exc}")
    grid = stress.cases()
    rows = list(tqdm(stress.run(grid, range(args.seeds), args.workers), total=len(grid) * args.seeds,
                     desc="stress grid", unit=" runs", file=sys.stderr, disable=None))
    frame = pd.DataFrame(rows)
    frame["violations"] = ["; ".join(stress.violations(r)) for r in rows]
    frame.to_csv(args.out / "rows.csv", index=False)
    table = (frame.groupby(["factor", "level", "ratio"], sort=False)
             .agg(q1_retention=("q1_retention", "mean"), q2_retention=("q2_retention", "mean"),
                  q1_kept=("q1_retention", lambda s: int((s == 1.0).sum())),
                  q2_kept=("q2_retention", lambda s: int((s == 1.0).sum())),
                  q1_sat_max=("q1_saturated_fraction", "max"), q1_qp_rate=("q1_qp_rate", "mean"),
                  diverged=("diverged_at_s", lambda s: int(s.notna().sum())),
                  broken=("violations", lambda s: int((s != "").sum())), runs=("seed", "count"))
             .reset_index())
    text = table.to_string(index=False, float_format=lambda x: f"{x:.3f}")
    (args.out / "summary.txt").write_text(text + "\n", encoding="utf-8")
    stress.figure(rows).savefig(args.out / "retention.png", dpi=110)
    print(text)
    broken = frame[frame["violations"] != ""]
    print(f"\n{len(broken)} of {len(frame)} runs break a claim")
    for _, r in broken.iterrows():
        print(f"- {r['factor']} {r['level']}, ratio {r['ratio']}, seed {r['seed']}: {r['violations']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
