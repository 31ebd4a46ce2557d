"""The ``gmt-mpc`` command: run the paper's scenarios, list them, show them resolved.

Exit codes: 0 success, 1 the run diverged, 2 bad input (one line on stderr, no traceback; ``--debug``
shows it), 3 the results could not be written (one line says what was kept), 128 + the signal number when
stopped by Ctrl-C (130), SIGTERM (143) or SIGHUP (129): the partial results are written.
"""

from __future__ import annotations

import argparse
import math
import re
import signal
import sys
import warnings
from collections.abc import Sequence

from . import __version__, config
from .choices import ENGINES
from .errors import ConfigError, GmtMpcError, OutputError, ParameterError

EXIT_OK, EXIT_DIVERGED, EXIT_USAGE, EXIT_OUTPUT, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
#: The flag that sets each library parameter that messages name (the library never names a flag).
FLAGS = {"overrides": "--set", "grid": "--grid", "seeds": "--seeds", "out": "--out", "dask": "--dask",
         "workers": "--workers", "json": "--json", "engine": "--engine", "log_rate_hz": "--log-rate"}
#: A parameter name at the start of a message (or of a message it wraps), or ``pass <switch>=True``.
_PARAMETER = re.compile(rf"(?:^|(?<=: ))({'|'.join(FLAGS)})(?=[ :])|pass (resume|force)=True")


def _flags(message: str) -> str:
    """A library message as the command line says it: parameter names replaced by their flags."""
    return _PARAMETER.sub(lambda m: FLAGS[m[1]] if m[1] else f"use --{m[2]}", message)


class _Parser(argparse.ArgumentParser):
    """argparse with the package's one-line error style and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"gmt-mpc: error: {message}\n")
        raise SystemExit(EXIT_USAGE)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="gmt-mpc", description="MPC guidance and control of a quadrotor tracking a ground target.")
    p.add_argument("--version", action="version", version=f"gmt-mpc {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    # --debug is accepted after the subcommand too; SUPPRESS keeps a missing one from resetting it
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    run = sub.add_parser("run", parents=[common], help="run a scenario (default: paper-nominal)")
    run.add_argument("scenario", nargs="?", default="paper-nominal", help="bundled name or TOML path")
    run.add_argument("--out", help="output folder (default: runs/<scenario>-seed<seed>)")
    run.add_argument("--seed", type=int, help="random seed of the sensor errors")
    run.add_argument("--qp-solver", help="QP backend for the altitude constraint (eq. 50)")
    run.add_argument("--log-rate", type=float, metavar="HZ",
                     help="keep the control-rate log at HZ, a multiple of the guidance rate (any rate that divides "
                          "the control rate with --stream; default: every step)")
    run.add_argument("--stream", action="store_true",
                     help="write the full-rate logs to OUT/control.<vehicle>.npy, guidance.<vehicle>.npy as the run "
                          "goes and read back from there (memory stays flat with --log-rate; the files are valid after "
                          "Ctrl-C)")
    run.add_argument("--engine", choices=("auto", *ENGINES), default="auto",
                     help="compiled: a guidance period per compiled call (exact QP solver only); python: guidance "
                          "in Python (any backend); stepwise: a slow check; auto (default): the fastest that fits")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario value, e.g. --set translational.N=2 (repeatable)")
    run.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    run.add_argument("--quiet", action="store_true", help="no progress bar and no summary on stdout")
    run.add_argument("--force", action="store_true", help="overwrite an existing output folder")
    sub.add_parser("list", parents=[common], help="list the bundled scenarios")
    show = sub.add_parser("show", parents=[common], help="print a scenario fully resolved, as TOML")
    show.add_argument("scenario", help="bundled name or TOML path")
    show.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    bench = sub.add_parser("bench", parents=[common],
                           help="benchmarks: QP backends, or backends driving the closed loop")
    bsub = bench.add_subparsers(dest="bench", parser_class=_Parser, required=True)
    bqp = bsub.add_parser("qp", parents=[common],
                          help="every QP backend on recorded and random fallback QPs (eq. 50)")
    bqp.add_argument("--json", help="write the results as JSON (and the ECDF plot beside it)")
    bqp.add_argument("--quick", action="store_true", help="fewer instances (for CI)")
    bqp.add_argument("--solvers", help="comma-separated backend names (default: all available)")
    bqp.add_argument("--budget-us", type=_positive, default=1000.0, help="solve-time budget, microseconds")
    start = bqp.add_mutually_exclusive_group()
    start.add_argument("--warm", action="store_true", help="only warm starts (backends that can)")
    start.add_argument("--cold", action="store_true", help="only cold starts (backends that can warm start)")
    bqp.add_argument("--no-tight", action="store_true", help="skip the tight-tolerance profile")
    bqp.add_argument("--export", metavar="DIR", help="also write the instances as a qpbenchmark test set in DIR")
    bqp.add_argument("--quiet", action="store_true", help="no progress bar")
    bcl = bsub.add_parser("closed-loop", parents=[common], help="each backend drives the same scenario")
    bcl.add_argument("scenario", nargs="?", default="paper-nominal")
    bcl.add_argument("--solvers", help="comma-separated backend names (default: all available)")
    bcl.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    bcl.add_argument("--nmpc", help="comma-separated NMPC solvers for the nmpc-fov vehicle (default: "
                     "ipopt; 'none' to skip)")
    sw = sub.add_parser("sweep", parents=[common],
                        help="a grid of scenario values times seeds, locally or on a Dask cluster")
    sw.add_argument("scenario", nargs="?", help="bundled name or TOML path (not with --file)")
    sw.add_argument("--file", help="a sweep file (sweeps/*.toml): scenario, grid, seeds and overrides; --seeds, "
                    "--workers, --dask and --out still apply")
    sw.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...", help="repeatable")
    sw.add_argument("--seeds", type=int, help="seeds 0..N-1 per grid point (default 1; or --grid seed=...)")
    where = sw.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, help="local processes (default: the core count)")
    where.add_argument("--dask", metavar="ADDRESS", help="a dask.distributed scheduler, e.g. tcp://host:8786")
    sw.add_argument("--out", help="output folder (default: runs/sweep-<scenario>)")
    sw.add_argument("--resume", action="store_true", help="skip the runs already in OUT/rows.jsonl")
    sw.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="fixed overrides")
    sw.add_argument("--quiet", action="store_true", help="no progress bar and no table")
    sub.add_parser("solvers", parents=[common], help="every QP backend: installed, version, warm start, caveats")
    sub.add_parser("schema", parents=[common], help="print the JSON Schema of summary.json (units and meanings)")
    poles = sub.add_parser("poles", parents=[common],
                           help="closed-loop poles of each loop and the cascade's separation")
    poles.add_argument("scenario", nargs="?", default="paper-nominal", help="bundled name or TOML path")
    poles.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    return p


def _positive(text: str) -> float:
    """An argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number > 0")
    return value


def _load(args: argparse.Namespace) -> config.Scenario:
    from .build import load

    overrides = list(args.set)
    if getattr(args, "seed", None) is not None:
        overrides.append(f"seed={args.seed}")
    if getattr(args, "qp_solver", None) is not None:
        overrides.append(f'translational.qp_solver="{args.qp_solver}"')
    return load(args.scenario, overrides)


def _run(args: argparse.Namespace) -> int:
    from . import memory
    from .memory import output_bytes
    from .output import check_space, run_folder, write_run
    from .sim.loop import choose_engine, log_stride, simulate

    scenario = _load(args)
    choose_engine(scenario, args.engine)  # before the folder is made
    stride = log_stride(scenario, args.log_rate)
    if scenario.rates.steps_per_guidance % stride and not args.stream:  # the CSV needs each guidance step's state
        spg = scenario.rates.steps_per_guidance
        rates = ", ".join(f"{scenario.rates.control_hz / k:g}" for k in range(1, spg + 1) if spg % k == 0)
        raise ParameterError(f"log_rate_hz ({args.log_rate}) must be a multiple of rates.guidance_hz "
                             f"({scenario.rates.guidance_hz}) that divides rates.control_hz: one of {rates} Hz "
                             "(any rate with --stream)")
    memory.check(scenario, memory.Logs(stride, args.stream))  # the logs as this run keeps them, before the folder
    with run_folder(args.out, scenario, args.force) as held:  # claimed and checked before simulating
        folder = held.path
        if held.note and not args.quiet:
            print(f"note: {_flags(held.note)}", file=sys.stderr)
        check_space("out", folder, output_bytes(scenario, plots=not args.no_plots))
        result = simulate(scenario, progress=None if not args.quiet else False, engine=args.engine,
                          log_rate_hz=args.log_rate, stream=folder if args.stream else None)
        try:
            summary = write_run(result, folder, plots=not args.no_plots)
        except KeyboardInterrupt:
            print(f"gmt-mpc: {_stopped()} while writing the results; summary.json and what was written are in "
                  f"{folder}", file=sys.stderr)
            return _interrupted_code()
    if not args.quiet:
        _print_summary(summary, folder)
    if result.interrupted:
        print(f"gmt-mpc: {_stopped()}; partial results in {folder}", file=sys.stderr)
        return _interrupted_code()
    if result.diverged_at_s is not None:
        print(f"gmt-mpc: {result.notes[-1]}; partial results in {folder}", file=sys.stderr)
        return EXIT_DIVERGED
    return EXIT_OK


def _sweep(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .sweeps import read_plan, sweep

    if args.file is not None:
        given = [flag for flag, v in (("scenario", args.scenario), ("--grid", args.grid), ("--set", args.set)) if v]
        if given:
            raise ConfigError(f"sweep --file {args.file!r} gives the scenario, the grid and the overrides; "
                              f"{', '.join(given)} cannot be given with it")
        plan = read_plan(args.file)
        plan["seeds"] = args.seeds if args.seeds is not None else plan["seeds"]
        name = Path(args.file).stem
    else:
        if args.scenario is None or not args.grid:
            raise ConfigError("sweep needs at least one --grid KEY=V1,V2,... and a scenario (or --file FILE)")
        plan = {"scenario": args.scenario, "grid": args.grid, "seeds": args.seeds, "overrides": args.set}
        name = Path(args.scenario).stem
    out = args.out if args.out is not None else Path("runs") / f"sweep-{name}"
    res = sweep(**plan, workers=args.workers, dask=args.dask, out=out, resume=args.resume,
                progress=None if not args.quiet else False)
    for note in res.notes:
        print(f"note: {_flags(note)}", file=sys.stderr)
    if not args.quiet:
        cols = [c for c in ("vehicle", *res.aggregate.columns[2:]) if c in res.aggregate.columns]
        print(res.aggregate[cols].to_string(index=False, float_format=lambda v: f"{v:.3g}"))
        if res.differences is not None and len(res.differences):  # the paired differences, Newcombe's interval
            cols = [c for c in ("pair", *res.differences.columns[2:]) if c in res.differences.columns]
            print(res.differences[cols].to_string(index=False, float_format=lambda v: f"{v:.3g}"))
        print(f"results: {out}" + (f" ({res.skipped} runs resumed)" if res.skipped else ""))
    if res.interrupted:
        print(f"gmt-mpc: {_stopped()}; finished runs are in {Path(out) / 'rows.jsonl'} (--resume continues)",
              file=sys.stderr)
        return _interrupted_code()
    return EXIT_OK


def _solver_list(text: str | None) -> list[str] | None:
    from .qp import check

    if not text:
        return None
    names = [n.strip() for n in text.split(",") if n.strip()]
    for n in names:
        check(n)
    return names


def _bench(args: argparse.Namespace) -> int:
    from . import bench

    if getattr(args, "json", None) is not None:  # checked before the benchmark runs
        from .output import output_file

        output_file("json", args.json, ".json")
    solvers = _solver_list(args.solvers)
    if args.bench == "closed-loop":
        table = bench.closed_loop_benchmark(args.scenario, solvers, args.set)
        print(bench.closed_loop_markdown(table))
        if all(v == 0 for row in table.values() for k, v in row.items() if k.endswith("fallback_count")):
            low = " ".join(f"--set '{o}'" for o in bench.LOW_START)
            print(f"note: no QP was needed in this scenario; {low} starts low")
        if args.nmpc != "none":
            nmpc = [n.strip() for n in args.nmpc.split(",") if n.strip()] if args.nmpc else bench.NMPC_SOLVERS
            print()
            print(bench.closed_loop_markdown(bench.nmpc_closed_loop_benchmark(args.scenario, nmpc, args.set)))
        return EXIT_OK
    from .bench.command import bench_qp

    return bench_qp(args, solvers)


def _print_summary(summary: dict, folder: object) -> None:
    print(f"{summary['scenario']} (seed {summary['seed']}): {summary['simulated_s']:.1f} s simulated in "
          f"{summary['sim_wall_s']:.2f} s (real-time factor {summary['realtime_factor']:.0f})")
    keys = ("gamma_min", "lambda_min", "fov_retention", "first_loss_s", "max_abs_ex", "max_abs_ey", "motor_min",
            "motor_max", "saturated_steps", "fallback_count", "qp_failures")
    names = list(summary["vehicles"])
    print(f"{'':16s}" + "".join(f"{n:>16s}" for n in names))
    for k in keys:
        vals = [summary["vehicles"][n][k] for n in names]
        print(f"{k:16s}" + "".join(f"{'-' if v is None else (f'{v:.3f}' if isinstance(v, float) else v):>16}"
                                    for v in vals))
    print(f"results: {folder}")


def _warning_line(message: Warning | str, category: type[Warning], *_: object, **__: object) -> None:
    """Warnings as one line each on stderr, once per text (validation runs more than once)."""
    text = f"gmt-mpc: warning: {message}"
    if text not in _SHOWN:
        _SHOWN.add(text)
        print(text, file=sys.stderr)


_SHOWN: set[str] = set()
def _stopped() -> str:
    """``interrupted`` or ``stopped by SIGTERM``: what ended the command."""
    from .stops import stop_requested

    signum = stop_requested() or signal.SIGINT
    return "interrupted" if signum == signal.SIGINT else f"stopped by {signal.Signals(signum).name}"


def _interrupted_code() -> int:
    """128 + the signal's number (130 for Ctrl-C), as a shell reports a process its signal stopped."""
    from .stops import stop_requested

    return 128 + (stop_requested() or signal.SIGINT)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``gmt-mpc`` console script.

    SIGINT, SIGTERM and SIGHUP stop a command the same way (KeyboardInterrupt, partial results kept).
    """
    from .stops import stopping_on_signals

    warnings.showwarning = _warning_line
    with stopping_on_signals():
        return _main(argv)


def _main(argv: Sequence[str] | None) -> int:
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # bad usage (exit 2), --help or --version (exit 0)
        return int(exc.code or 0)
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    try:
        if args.command == "list":
            for name, desc in config.bundled().items():
                print(f"{name:20s} {desc}")
            return EXIT_OK
        if args.command == "show":
            sys.stdout.write(config.dumps(_load(args)))
            return EXIT_OK
        if args.command == "bench":
            return _bench(args)
        if args.command in ("solvers", "schema"):
            from .bench.catalog import table
            from .schema import dumps

            sys.stdout.write(table() + "\n" if args.command == "solvers" else dumps())
            return EXIT_OK
        if args.command in ("run", "sweep"):  # a bad $GMT_MPC_THREADS stops a sweep before its first run
            from .sim.compiled import threads

            threads()
        if args.command == "sweep":
            return _sweep(args)
        if args.command == "poles":
            from .tuning import format_report

            print(format_report(_load(args)))
            return EXIT_OK
        return _run(args)
    except GmtMpcError as exc:
        if args.debug:
            raise
        print(f"gmt-mpc: error: {_flags(str(exc))}", file=sys.stderr)
        return EXIT_OUTPUT if isinstance(exc, OutputError) else EXIT_USAGE
    except Exception as exc:
        from .stops import stop_requested

        if stop_requested() is None or args.debug:
            raise
        # a library call turned the signal into its own error (SWIG does), in the set-up
        print(f"gmt-mpc: {_stopped()} before any result was computed ({type(exc).__name__} in a library call); "
              "nothing written", file=sys.stderr)
        return _interrupted_code()
    except KeyboardInterrupt:  # before the closed loop started (it handles Ctrl-C itself): nothing to keep
        print(f"gmt-mpc: {_stopped()} before any result was computed; nothing written", file=sys.stderr)
        return _interrupted_code()


if __name__ == "__main__":
    raise SystemExit(main())
