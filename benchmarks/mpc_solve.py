"""Median and p99 time per call of the closed form (eq. 51) and the exact fallback QP (eq. 50), P=3, N=2.

Baselines measured in the same run: a bare numpy gain product, and qpsolvers' daqp (if installed) on the
same QPs. Run: ``python benchmarks/mpc_solve.py [--repeat N]``.
"""

from __future__ import annotations

import argparse

import numpy as np

import gmt_mpc as g
from gmt_mpc.bench import call_times_us


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--discretization", default="exact", choices=["euler", "exact"])
    args = ap.parse_args()
    mpc = g.LinearMPC(g.ErrorModel(0.1, args.discretization), P=3, N=2, Q=[500, 500, 1000], R=1.0)
    rng = np.random.default_rng(0)
    states = [np.array([rng.uniform(-2.2, -1.0), rng.uniform(-3, 1), rng.uniform(-1, 1)]) for _ in range(500)]
    xs = [np.append(e, -2.0) for e in states]
    solver = mpc.backend("exact")
    active = np.mean([bool(solver.solve(x).active) for x in xs])
    gain = mpc.gain
    rows = {
        "numpy gain product": call_times_us(lambda e: gain @ e, states, args.repeat),
        "mpc.solve (eq. 51)": call_times_us(mpc.solve, states, args.repeat),
        "exact solve_u (u only)": call_times_us(solver.solve_u, xs, args.repeat),
        "exact solve (QPResult)": call_times_us(solver.solve, xs, args.repeat),
        "mpc.solve_constrained": call_times_us(lambda e: mpc.solve_constrained(e, -2.0), states, args.repeat),
    }
    try:
        import qpsolvers

        if "daqp" in qpsolvers.available_solvers:
            qp = mpc.constraint_qp
            inst = [qp.instance(x) for x in xs]
            rows["qpsolvers daqp (same QPs)"] = call_times_us(
                lambda d: qpsolvers.solve_qp(d.H, d.f, d.A[1:] if qp.dropped else d.A,
                                             d.b[1:] if qp.dropped else d.b, solver="daqp"), inst, args.repeat)
    except ImportError:
        pass
    base = np.median(rows["numpy gain product"])
    print(f"P=3 N=2 {args.discretization}: {len(states)} states, {active:.0%} with an active bound, "
          f"{args.repeat} passes")
    print(f"{'method':28s} {'median us':>10s} {'p99 us':>9s} {'x gain':>7s}")
    for name, t in rows.items():
        print(f"{name:28s} {np.median(t):10.2f} {np.percentile(t, 99):9.2f} {np.median(t) / base:7.1f}")
    if "qpsolvers daqp (same QPs)" in rows:
        daqp = np.median(rows["qpsolvers daqp (same QPs)"])
        print(f"qpsolvers daqp / exact solve_u: {daqp / np.median(rows['exact solve_u (u only)']):.1f}x; "
              f"qpsolvers daqp / exact solve (full record): {daqp / np.median(rows['exact solve (QPResult)']):.1f}x "
              "(qpsolvers' wrapper included; DAQP's own API is in `gmt-mpc bench qp`'s overhead table)")


if __name__ == "__main__":
    main()
