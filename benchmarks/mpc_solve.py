"""The exact solver's public call against DAQP's own call, on eq. (50) in full, at four horizons, same run.

For each ``(P, N)`` of :data:`gmt_mpc.bench.trajectories.SIZES`, a closed-loop sequence of 500 eq. (50)
instances (output bounds [-2, 3], input bounds [-4, 4]; :func:`gmt_mpc.bench.trajectories.trajectory`)
is solved by:

* ``exact``: ``mpc.solve_constrained(e, lower, upper, u_min, u_max)``, the public call, with the full
  ``QPResult`` (argument checks, forming the QP's parameter, the record), on the sequence in order
  (warm starts from the previous step's active set, as in the closed loop);
* ``exact shuffled``: the same call on the same instances in a random order (the walk between sets);
* ``exact cold``: the first call of a new solver on each instance (its region maps built on the spot);
* ``daqp``: ``daqp.solve(H, f, A, b_upper, b_lower, sense)`` on data formed beforehand, outside the timer
  (DAQP's own call; it has no reusable model in its Python API), with the input bounds as its simple
  bounds;
* ``numpy gain``: ``gain @ e``, eq. (51)'s closed form, the floor of any call.

Medians and p99 over ``--repeat`` passes, in microseconds; ratios are against DAQP in the same run, on the
instances both solve (DAQP reports the softened ones, where no input meets the output bounds, as
infeasible; exact's time on those is shown apart). BLAS threads are capped at one. Run:

    python benchmarks/mpc_solve.py [--repeat 20] [--steps 500]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: the machine's 2 cores are shared
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402

import numpy as np  # noqa: E402

from gmt_mpc.bench import call_times_us  # noqa: E402
from gmt_mpc.bench.trajectories import BOUNDS, SIZES, trajectory  # noqa: E402
from gmt_mpc.qp import ExactSolver  # noqa: E402


def _daqp_data(mpc, layout, states, values):  # noqa: ANN001, ANN202
    """DAQP's arguments for each instance: input bounds as its simple bounds, the output rows general."""
    qp = mpc.qp(layout)
    n = mpc.N
    hard = list(qp.hard)
    general = [i for i in qp.kept if i not in qp.hard]
    out = []
    for e in states:
        d = qp.instance(np.concatenate([e, values]))
        lo, hi = -d.b[hard[:n]], d.b[hard[n:]]  # rows u_min (-E <= -u_min), then u_max (E <= u_max)
        upper = np.concatenate([hi, d.b[general]])
        lower = np.concatenate([lo, np.full(len(general), -1e30)])
        out.append((d.H, d.f, np.ascontiguousarray(d.A[general]), upper, lower, np.zeros(upper.size, np.int32)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=20, help="passes over the instances (default 20)")
    ap.add_argument("--steps", type=int, default=500, help="instances per size (default 500)")
    args = ap.parse_args()
    try:
        import daqp
    except ImportError:
        daqp = None
        print("daqp is not installed (pip install daqp): exact alone")
    print(f"{'P,N':7s} {'method':16s} {'median us':>10s} {'p99 us':>9s}  {'vs daqp (median)':s}")
    for P, N in SIZES:
        traj = trajectory(P, N, steps=args.steps)
        mpc, states = traj.mpc, traj.states
        layout, values = mpc.bounds(**BOUNDS)
        qp = mpc.qp(layout)
        results = [mpc.solve_constrained(e, **BOUNDS) for e in states]
        ok = np.array([r.status == "optimal" for r in results])
        active = np.array([bool(r.active) for r in results])
        rng = np.random.default_rng(1)
        order = rng.permutation(len(states))
        lower, upper, u_min, u_max = (BOUNDS[k] for k in ("lower", "upper", "u_min", "u_max"))
        call = lambda e: mpc.solve_constrained(e, lower, upper, u_min, u_max)  # noqa: E731
        n = len(states)
        rows: dict[str, np.ndarray] = {
            "numpy gain": call_times_us(mpc.gain.dot, list(states), args.repeat),
            "exact": call_times_us(call, list(states), args.repeat),
            "exact shuffled": call_times_us(call, list(states[order]), args.repeat)[
                np.argsort(np.tile(order, args.repeat) + n * np.repeat(np.arange(args.repeat), n))],
        }
        xs = [np.concatenate([e, values]) for e in states]
        cold = []
        for x in xs:
            fresh = ExactSolver(qp)
            cold.append(call_times_us(fresh.solve, [x], 1)[0])
        rows["exact cold"] = np.array(cold * args.repeat)
        if daqp is not None:
            data = _daqp_data(mpc, layout, states, values)
            rows["daqp"] = call_times_us(lambda a: daqp.solve(*a), data, args.repeat)
            for i in np.flatnonzero(ok)[:50]:  # the same answers, as a check of the comparison itself
                u_d = daqp.solve(*data[i])[0]
                assert np.allclose(u_d, results[i].u, rtol=1e-6, atol=1e-6), (P, N, i, u_d, results[i].u)
        mask = np.tile(ok, args.repeat)
        print(f"P={P} N={N}: {n} instances, {active.mean():.0%} with an active bound, {(~ok).mean():.0%} "
              f"softened; {args.repeat} passes")
        base = np.median(rows["daqp"][mask]) if "daqp" in rows else None
        for name, t in rows.items():
            t_ok = t[mask]
            ratio = f"{np.median(t_ok) / base:5.2f}x daqp's time" if base else ""
            print(f"{'':7s} {name:16s} {np.median(t_ok):10.2f} {np.percentile(t_ok, 99):9.2f}  {ratio}")
        if (~ok).any():
            t = rows["exact"][~mask]
            print(f"{'':7s} {'exact softened':16s} {np.median(t):10.2f} {np.percentile(t, 99):9.2f}  "
                  "(the lexicographic soft phase; daqp reports these infeasible)")
        act = np.tile(ok & active, args.repeat)
        if base and act.any():
            print(f"{'':7s} active bound only: exact {np.median(rows['exact'][act]):.2f} us, daqp "
                  f"{np.median(rows['daqp'][act]):.2f} us, ratio "
                  f"{np.median(rows['exact'][act]) / np.median(rows['daqp'][act]):.2f}")


if __name__ == "__main__":
    main()
