"""The exact solver's public call against DAQP's own call, on eq. (50) in full, at four horizons, same run.

For each ``(P, N)`` of :data:`gmt_mpc.bench.trajectories.SIZES`, a closed-loop sequence of 500 eq. (50)
instances (output bounds [-2, 3], input bounds [-4, 4]; :func:`gmt_mpc.bench.trajectories.trajectory`)
is solved by:

* ``exact``: ``mpc.solve_constrained(e, lower, upper, u_min, u_max)``, the public call, with the full
  ``QPResult`` (argument checks, forming the QP's parameter, the record), on the sequence in order
  (warm starts from the previous step's active set, as in the closed loop);
* ``exact shuffled``: the same call on the same instances in a random order (the walk between sets);
* ``exact solve_u`` and ``exact solve``: the solver's own calls on the parameter formed beforehand, ``u``
  alone and the full record (their difference is the record's cost);
* ``exact cold``: the first call of a new solver on each instance (its region maps built on the spot);
* ``daqp``: ``daqp.solve(H, f, A, b_upper, b_lower, sense)`` on data formed beforehand, outside the timer
  (DAQP's one-shot call, from an empty working set), with the input bounds as its simple bounds;
* ``daqp Model warm``: DAQP's reusable workspace (``daqp.Model``: ``update`` of f and the bounds, then
  ``solve``), each solve starting from the previous one's working set: the fair match for exact's warm start;
* ``numpy gain``: ``gain @ e``, eq. (51)'s closed form, the floor of any call.

Each size's sequence is solved once before the timing (so exact's regions are built: ``exact cold`` shows
the first visit of each). The methods take turns on each instance (so that the load of the machine falls
alike on all of them).
Medians and p99 over ``--repeat`` passes, in microseconds; ratios are against DAQP in the same run, on the
instances both solve (DAQP reports the softened ones, where no input meets the output bounds, as
infeasible; exact's time on those is shown apart). BLAS threads are capped at one. Run:

    python benchmarks/mpc_solve.py [--repeat 20] [--steps 500]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: the machine's 2 cores are shared
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from gmt_mpc.bench import call_times_us
from gmt_mpc.bench.trajectories import BOUNDS, SIZES, trajectory
from gmt_mpc.mpc import LinearMPC
from gmt_mpc.qp import ExactSolver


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


def interleaved_us(calls: dict[str, tuple[Callable[[Any], object], list[Any]]], repeat: int
                   ) -> dict[str, np.ndarray]:
    """Per-call times in microseconds, the methods taking turns on each instance (so that the machine's
    load changes alike for all of them), ``repeat`` passes; ``[pass * n + instance]``."""
    times: dict[str, list[int]] = {name: [] for name in calls}
    clock = time.perf_counter_ns
    n = len(next(iter(calls.values()))[1])
    for _ in range(repeat):
        for j in range(n):
            for name, (fn, args) in calls.items():
                a = args[j]
                t0 = clock()
                fn(a)
                times[name].append(clock() - t0)
    return {name: np.array(t) / 1e3 for name, t in times.items()}


def measure(P: int, N: int, steps: int, repeat: int, daqp: object) -> None:
    """Time and print one size (see the module docstring)."""
    traj = trajectory(P, N, steps=steps)
    mpc, states = traj.mpc, traj.states
    layout, values = mpc.bounds(**BOUNDS)
    qp = mpc.qp(layout)
    results = [mpc.solve_constrained(e, **BOUNDS) for e in states]
    ok = np.array([r.status == "optimal" for r in results])
    active = np.array([bool(r.active) for r in results])
    order = np.random.default_rng(1).permutation(len(states))
    lower, upper, u_min, u_max = (BOUNDS[k] for k in ("lower", "upper", "u_min", "u_max"))

    shuffled = LinearMPC(mpc.model, mpc.P, mpc.N, mpc.Q, mpc.R)  # its own solver: its own warm start
    xs = [np.concatenate([e, values]) for e in states]
    bare, full = ExactSolver(qp), ExactSolver(qp)
    calls: dict[str, tuple[Callable[[Any], object], list[Any]]] = {
        "numpy gain": (mpc.gain.dot, list(states)),
        "exact": (lambda e: mpc.solve_constrained(e, lower, upper, u_min, u_max), list(states)),
        "exact shuffled": (lambda e: shuffled.solve_constrained(e, lower, upper, u_min, u_max), list(states[order])),
        "exact solve_u": (bare.solve_u, xs),  # the parameter formed beforehand: u alone
        "exact solve": (full.solve, xs),  # the parameter formed beforehand: the full record
    }
    if daqp is not None:
        data = _daqp_data(mpc, layout, states, values)
        calls["daqp"] = (lambda a: daqp.solve(*a), data)  # type: ignore[attr-defined]
        for i in np.flatnonzero(ok)[:50]:  # the same answers, as a check of the comparison itself
            u_d = daqp.solve(*data[i])[0]  # type: ignore[attr-defined]
            assert np.allclose(u_d, results[i].u, rtol=1e-6, atol=1e-6), (P, N, i, u_d, results[i].u)
        if hasattr(daqp, "Model"):  # DAQP's reusable workspace, warm: each solve starts from the last working set
            model = daqp.Model()  # type: ignore[attr-defined]
            h, f0, a, upper0, lower0, sense = data[0]
            model.setup(h, f0, a, upper0.copy(), lower0.copy(), sense.copy())
            calls["daqp Model warm"] = (lambda d: (model.update(f=d[1], bupper=d[3], blower=d[4]), model.solve()),
                                        data)
    paths = mpc.constrained(layout).backend
    before = [paths.hits, paths.shifts, paths.walks, paths.recalls, paths.robust]
    rows = interleaved_us(calls, repeat)
    counts = [after - b for after, b in zip([paths.hits, paths.shifts, paths.walks, paths.recalls, paths.robust],
                                            before, strict=True)]
    n = len(states)
    rows["exact shuffled"] = rows["exact shuffled"][
        np.argsort(np.tile(order, repeat) + n * np.repeat(np.arange(repeat), n))]  # back in instance order
    rows["exact cold"] = np.array([call_times_us(ExactSolver(qp).solve, [x], 1)[0] for x in xs] * repeat)
    mask = np.tile(ok, repeat)
    print(f"P={P} N={N}: {n} instances, {active.mean():.0%} with an active bound, {(~ok).mean():.0%} "
          f"softened; {repeat} passes")
    base = np.median(rows["daqp"][mask]) if "daqp" in rows else None
    warm = np.median(rows["daqp Model warm"][mask]) if "daqp Model warm" in rows else None
    for name, t in rows.items():
        t_ok = t[mask]
        ratio = f"{np.median(t_ok) / base:5.2f}x daqp's time" if base else ""
        ratio += f", {np.median(t_ok) / warm:5.2f}x daqp.Model's" if warm else ""
        print(f"{'':7s} {name:16s} {np.median(t_ok):10.2f} {np.percentile(t_ok, 99):9.2f}  {ratio}")
    if (~ok).any():
        t = rows["exact"][~mask]
        print(f"{'':7s} {'exact softened':16s} {np.median(t):10.2f} {np.percentile(t, 99):9.2f}  "
              "(the lexicographic soft phase; daqp reports these infeasible)")
    print(f"{'':7s} exact's paths (public call, in order): " + ", ".join(
        f"{name} {c / (n * repeat):.0%}" for name, c in zip(("previous set", "shifted set", "walk", "recent set",
                                                              "robust path"), counts, strict=True)))
    record = np.median(rows["exact solve"][mask]) - np.median(rows["exact solve_u"][mask])
    print(f"{'':7s} the record costs {record:.2f} us more than u alone (solve - solve_u, medians)")
    act = np.tile(ok & active, repeat)
    if base and act.any():
        t_e, t_d = np.median(rows["exact"][act]), np.median(rows["daqp"][act])
        print(f"{'':7s} active bound only: exact {t_e:.2f} us, daqp {t_d:.2f} us, ratio {t_e / t_d:.2f}")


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
    print(f"{'P,N':7s} {'method':16s} {'median us':>10s} {'p99 us':>9s}  vs daqp.solve, vs daqp.Model warm (medians)")
    for P, N in SIZES:
        measure(P, N, args.steps, args.repeat, daqp)


if __name__ == "__main__":
    main()
