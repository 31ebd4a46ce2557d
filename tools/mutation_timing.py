"""What a mutant's test run costs, and whether a cheaper way of running the tests gives the same verdicts.

Runs mutants of a module that ``tools/mutation.py`` has already tried, again, the way mutmut's fork server
runs them: one process imports and collects the tests, and each mutant's tests (mutmut's selection for the
mutated function) run with ``pytest -x`` in a child forked from it. Each run records the child's CPU time and
wall time, its verdict and the first test that failed, and compares the verdict with mutmut's.

Four ways of running the same tests: ``set`` (mutmut's order: that of a Python set), ``fast`` (fastest
first, by the clean run's durations, as ``tests/conftest.py`` orders them under ``tools/mutation.py``),
``preload`` (fastest first in a child that starts with ``tests/conftest.py``'s ``mutation_preload`` done, as
under ``tools/mutation.py``, where the fork server does it once: the child's cost is counted from after the
preload), and ``skip`` (``preload`` without the tests slower than ``--skip-slower`` in the clean run, as
``tools/mutation.py --skip-slower``). With ``fast``, the first failure is the cheapest failing test, so the
verdict of every cheaper selection "skip the tests slower than S" follows from the same run: killed exactly
when that test's clean duration is at most S. The ways are run one after the other for each mutant, so that
their costs are compared under the same load.

Usage (from the repository root, after ``tools/mutation.py`` has tried some of the module)::

    nice -n 19 python tools/mutation_timing.py sim --sample 60 --orders fast
    nice -n 19 python tools/mutation_timing.py sim --sample 20 --orders set fast --slowest
    nice -n 19 python tools/mutation_timing.py qp --sample 60 --seed 3 --orders fast preload skip
    nice -n 19 python tools/mutation_timing.py qp --again --orders skip  # the same mutants, another way
    python tools/mutation_timing.py qp --summary       # the costs of the runs so far, each way

The results go to ``.mutation/<module>/timing.json`` (one entry per mutant and order, kept across runs).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import resource
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mutation  # tools/mutation.py: the module table and mutmut's configuration


def sample(name: str, size: int, slowest: bool, seed: int, killed_only: bool = False) -> list[str]:
    """Known results (killed or survived; only killed if ``killed_only``) of a module: ``size`` of them at
    random, or of the functions whose estimated time (the clean durations of their selected tests) is largest
    if ``slowest``."""
    stats = json.loads((mutation.WORK / name / "mutants" / "mutmut-stats.json").read_text(encoding="utf-8"))
    verdicts = mutation.KILLED if killed_only else mutation.KILLED | mutation.NOT_KILLED
    known = sorted(k for k, s in mutation.results(name).items() if s in verdicts)
    rng = random.Random(seed)
    rng.shuffle(known)
    if slowest:
        cost = {k: estimate(stats, k) for k in known}
        known.sort(key=lambda k: -cost[k])  # stable: random within a function
    return known[:size]


def tests_of(stats: dict, mutant: str) -> list[str]:
    """mutmut's tests for a mutant: those that called the mutated function in the statistics run."""
    return list(set(stats["tests_by_mangled_function_name"].get(mutant.rsplit("__mutmut_", 1)[0], ())))


def estimate(stats: dict, mutant: str) -> float:
    """The clean run's total duration of a mutant's tests (mutmut's estimate of a survivor's run)."""
    return sum(stats["duration_by_test"][t] for t in tests_of(stats, mutant))


class FirstFailure:
    """A pytest plugin that writes the node id of the first failed test to a file."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def pytest_runtest_logreport(self, report: object) -> None:
        """Record the node id of a failed report, if none is recorded yet."""
        if getattr(report, "failed", False) and not self.path.exists():
            self.path.write_text(report.nodeid, encoding="utf-8")  # type: ignore[attr-defined]


def preload() -> None:
    """``tests/conftest.py``'s ``mutation_preload`` (the conftest module pytest has loaded)."""
    conftest = next(m for m in list(sys.modules.values()) if hasattr(m, "mutation_preload"))
    conftest.mutation_preload()


def summary(done: dict, mutants: list[str] | None = None) -> list[str]:
    """The CPU time per mutant of each way (median, mean, max), killed and survived apart, over the mutants
    run every way (or only ``mutants``), and each way's median ratio to ``fast`` on the same mutants."""
    by: dict[str, dict[str, dict]] = {}
    for entry in done.values():
        if mutants is None or entry["mutant"] in mutants:
            by.setdefault(entry["mutant"], {})[entry["order"]] = entry
    orders = sorted({o for runs in by.values() for o in runs})
    both = {m: runs for m, runs in by.items() if len(runs) == len(orders)}
    lines = [f"{len(both)} mutants run in each of: {', '.join(orders)}"]
    for verdict in ("killed", "survived"):
        group = [runs for runs in both.values() if runs[orders[0]]["killed"] == (verdict == "killed")]
        for order in orders if group else ():
            cpu = [runs[order]["cpu_s"] for runs in group]
            line = (f"  {verdict:8} {order:8} n={len(cpu):3}  CPU s: median {statistics.median(cpu):.2f}, "
                    f"mean {statistics.mean(cpu):.2f}, max {max(cpu):.2f}")
            if order != "fast" and "fast" in orders:
                ratio = statistics.median(runs[order]["cpu_s"] / runs["fast"]["cpu_s"] for runs in group)
                line += f"; median ratio to fast {ratio:.2f}"
            lines.append(line)
    same = sum(len({runs[o]["killed"] for o in orders}) == 1 for runs in both.values())
    agree = sum(runs[orders[0]]["killed"] == (runs[orders[0]]["known"] in mutation.KILLED) for runs in both.values())
    lines.append(f"  same verdict every way: {same} of {len(both)}; the same as mutmut's: {agree} of {len(both)}")
    return lines


def main(argv: list[str] | None = None) -> int:
    """Run the sampled mutants in each order and print the comparison."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("module", choices=list(mutation.MODULES))
    parser.add_argument("--sample", type=int, default=60, help="how many known mutants (default 60)")
    parser.add_argument("--slowest", action="store_true", help="the mutants of the slowest functions first")
    parser.add_argument("--killed-only", action="store_true",
                        help="only mutants mutmut killed (which test kills each first; no survivor's full run)")
    parser.add_argument("--orders", nargs="+", choices=("set", "fast", "preload", "skip"), default=["fast"])
    parser.add_argument("--skip-slower", type=float, default=0.5, metavar="SECONDS",
                        help="the \"skip\" way: as \"preload\", without the tests slower than this (default 0.5)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--summary", action="store_true", help="only print the summary of the runs so far")
    parser.add_argument("--again", action="store_true",
                        help="the mutants already run (timing.json), in the ways not yet run: the same mutants")
    args = parser.parse_args(argv)
    out_path = mutation.WORK / args.module / "timing.json"
    done = json.loads(out_path.read_text(encoding="utf-8")) if out_path.exists() else {}
    if args.summary:
        print("\n".join(summary(done)))
        return 0

    folder = mutation.WORK / args.module / "mutants"
    stats_path = folder / "mutmut-stats.json"
    stats = json.loads(stats_path.read_text(encoding="utf-8"))
    known = mutation.results(args.module)
    chosen = (sorted({e["mutant"] for e in done.values()}) if args.again
              else sample(args.module, args.sample, args.slowest, args.seed, args.killed_only))

    cfg = mutation.mutmut_config(mutation.MODULES[args.module])
    os.environ.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1",
                      GMT_MPC_HYPOTHESIS_PROFILE="mutation",
                      GMT_MPC_MUTATION_TESTS=",".join(Path(t).name for t in mutation.MODULES[args.module].tests))
    os.environ.pop("GMT_MPC_MUTATION_PRELOAD", None)  # the "preload" order does it in the child
    os.chdir(folder)
    sys.path.insert(0, str(folder))
    import pytest

    # the fork server's warm-up: import and collect once
    pytest.main(["--rootdir=.", "--collect-only", "-qqq", *cfg["pytest_add_cli_args_test_selection"],
                 *cfg["pytest_add_cli_args"]])
    for mutant in chosen:
        for order in args.orders:
            key = f"{mutant} {order}"
            if key in done:
                continue
            tests = tests_of(stats, mutant)
            failed = Path(f"/tmp/mutation_timing_{os.getpid()}.txt")
            before = Path(f"/tmp/mutation_timing_{os.getpid()}.start")
            failed.unlink(missing_ok=True)
            pid = os.fork()
            if pid == 0:
                sys.stdout = open(os.devnull, "w")  # noqa: SIM115
                if order in ("preload", "skip"):  # what the fork server has done under tools/mutation.py: not counted
                    try:
                        preload()
                    except BaseException:  # never run the parent's loop in the child
                        import traceback

                        traceback.print_exc()
                        os._exit(99)
                sys.stderr = sys.stdout
                usage = resource.getrusage(resource.RUSAGE_SELF)
                before.write_text(json.dumps([usage.ru_utime + usage.ru_stime, time.perf_counter()]),
                                  encoding="utf-8")
                os.environ["MUTANT_UNDER_TEST"] = mutant
                if order != "set":  # what tests/conftest.py does under tools/mutation.py (pytest keeps this order)
                    tests.sort(key=lambda t: stats["duration_by_test"][t])
                if order == "skip":  # tools/mutation.py --skip-slower
                    tests = [t for t in tests if stats["duration_by_test"][t] <= args.skip_slower]
                code = pytest.main(["--rootdir=.", "--tb=native", "-x", "-q", "-p", "no:randomly", *tests,
                                    *cfg["pytest_add_cli_args"]], plugins=[FirstFailure(failed)])
                os._exit(int(code))
            _, status, usage = os.wait4(pid, 0)
            end = time.perf_counter()
            cpu0, start = json.loads(before.read_text(encoding="utf-8"))
            before.unlink()
            code = os.waitstatus_to_exitcode(status)
            first = failed.read_text(encoding="utf-8") if failed.exists() else None
            failed.unlink(missing_ok=True)
            done[key] = {"mutant": mutant, "order": order, "known": known.get(mutant), "exit": code,
                         "killed": code != 0, "first_failure": first,
                         "first_failure_duration": stats["duration_by_test"].get(first) if first else None,
                         "cpu_s": usage.ru_utime + usage.ru_stime - cpu0, "wall_s": end - start,
                         "tests": len(tests), "estimate_s": estimate(stats, mutant),
                         "skip_slower": args.skip_slower if order == "skip" else None}
            out_path.write_text(json.dumps(done, indent=1), encoding="utf-8")
            print(json.dumps(done[key]), flush=True)
    print("\n".join(summary(done, chosen)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
