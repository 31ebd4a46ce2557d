"""Real-time factor of a closed-loop scenario on both engines, in the same run (default: paper-nominal, 250 s,
two vehicles).

Each run is timed around the whole ``simulate()`` call, each with its own seed as in a sweep: the per-run
set-up (the scenario's check, the sensor sequences, buffers) is included; the target and wind sequences,
which do not depend on the seed, are built once per process, as in a sweep worker; the compilation is not
(the compiled engine is built once first, as a sweep worker does; its build and compile times are
reported, and how many runs they take to pay back). Run:

    python benchmarks/closed_loop.py [SCENARIO] [--repeat 9] [--python-repeat 3] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from gmt_mpc import config  # noqa: E402
from gmt_mpc.sim import compiled, jit  # noqa: E402
from gmt_mpc.sim.loop import simulate  # noqa: E402


def _threads(value: str | None) -> None:
    """Set ``$GMT_MPC_THREADS`` (None: unset)."""
    if value is None:
        os.environ.pop("GMT_MPC_THREADS", None)
    else:
        os.environ["GMT_MPC_THREADS"] = value


def _walls(sc: config.Scenario, engine: str, repeat: int, threads: tuple[str | None, ...] = (None,)
           ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Wall time of ``repeat`` whole simulate() calls, each with its own seed (as a sweep's runs), and of their
    loops alone; per entry of ``threads`` (``$GMT_MPC_THREADS``, None: as the caller set it), alternated seed
    by seed."""
    own = os.environ.get("GMT_MPC_THREADS")
    total: list[list[float]] = [[] for _ in threads]
    loop: list[list[float]] = [[] for _ in threads]
    for seed in range(1, repeat + 1):
        run = replace(sc, seed=sc.seed + seed)
        for i, n in enumerate(threads):
            _threads(own if n is None else n)
            t0 = time.perf_counter()
            res = simulate(run, progress=False, engine=engine)
            total[i].append(time.perf_counter() - t0)
            loop[i].append(res.sim_wall_s)
    _threads(own)
    return [(np.array(t), np.array(lp)) for t, lp in zip(total, loop, strict=True)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario", nargs="?", default="paper-nominal")
    ap.add_argument("--repeat", type=int, default=9, help="runs of the compiled engine")
    ap.add_argument("--python-repeat", type=int, default=3, help="runs of the Python engine")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    print("load average (1, 5, 15 min) at the start: {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    sc = config.load(args.scenario, args.set)
    t0 = time.perf_counter()
    eng = compiled.engine(sc)
    first = time.perf_counter() - t0
    simulate(sc, progress=False, engine="python")  # warm-up (imports, first allocations)
    simulate(sc, progress=False, engine="compiled")
    (fast, fast_loop), (one, one_loop) = _walls(sc, "compiled", args.repeat, (None, "1"))
    (slow, slow_loop), = _walls(sc, "python", args.python_repeat)
    d, nveh = sc.duration_s, len(sc.vehicles)
    print(f"{sc.name}: {d:.0f} s simulated, {nveh} vehicles; compiled x{args.repeat} (on up to "
          f"{min(compiled.threads(), nveh)} threads, and on 1), python x{args.python_repeat}")
    for name, tot, lp in (("compiled", fast, fast_loop), ("compiled, 1 thread", one, one_loop),
                          ("python", slow, slow_loop)):
        med = float(np.median(tot))
        print(f"{name:18s} whole run median {med * 1e3:8.1f} ms (max {tot.max() * 1e3:.1f}), loop alone "
              f"{np.median(lp) * 1e3:.1f} ms: real-time factor {d / med:,.0f} ({nveh * d / med:,.0f} vehicle-s/s)")
    print(f"threads' speed-up, same run: {np.median(one) / np.median(fast):.2f}x")
    ratio = float(np.median(slow) / np.median(fast))
    print(f"speed-up of compiled over python, same run: {ratio:.1f}x "
          f"(on 1 thread: {np.median(slow) / np.median(one):.1f}x)")
    print("load average (1, 5, 15 min) at the end: {:.2f} {:.2f} {:.2f} on {} cores".format(*os.getloadavg(),
                                                                                      os.cpu_count()))
    if eng.binary is None:
        print("no C compiler: the compiled engine ran its graph uncompiled (CasADi's virtual machine)")
        return
    rec = jit.compile_record(eng.binary)
    when = "now" if eng.compile_s else "earlier (cached)"
    saved = float(np.median(slow) - np.median(fast))
    print(f"graph build + C generation {eng.build_s:.2f} s per process; compiled {when} in "
          f"{rec.get('compile_s', eng.compile_s):.1f} s ({rec.get('source_lines', '?')} lines of C, "
          f"{rec.get('compiler', '?')}); first engine call {first:.2f} s")
    print(f"binary: {eng.binary}; the compile pays back after {rec.get('compile_s', 0.0) / saved:.0f} runs, "
          f"the per-process build after {eng.build_s / saved:.1f} runs")


if __name__ == "__main__":
    main()
