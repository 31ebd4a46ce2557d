"""The full stress grid of gmt_mpc.bench.stress: every claim checked on every (case, seed), and the figure.

    python benchmarks/stress_grid.py --seeds 5 --workers 2 --out runs/stress

Writes ``rows.csv``, ``summary.txt`` and ``retention.png`` into ``--out``; prints the summary table and
every broken claim. About 275 runs of 150 s; a few minutes on 2 cores.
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
    grid = stress.cases()
    rows = list(tqdm(stress.run(grid, range(args.seeds), args.workers), total=len(grid) * args.seeds,
                     desc="stress grid", unit=" runs", file=sys.stderr))
    args.out.mkdir(parents=True, exist_ok=True)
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
