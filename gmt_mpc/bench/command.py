"""``gmt-mpc bench qp``: run the QP benchmark, print its tables and claims, write JSON, raw times, ECDF, export."""

from __future__ import annotations

import argparse
from pathlib import Path

from .export import export
from .report import claims, ecdf_png, machine, markdown, save_raw, sizes_markdown
from .timing import SLOW, exact_against_daqp, instance_sets, qp_benchmark


def bench_qp(args: argparse.Namespace, solvers: list[str] | None) -> int:
    """Run ``gmt-mpc bench qp`` for parsed ``args``; returns the exit code (0)."""
    from ..errors import ConfigError
    from ..output import write_json
    from ..qp import available

    if args.export and Path(args.export).exists() and not Path(args.export).is_dir():
        raise ConfigError(f"--export ({args.export!r}): {args.export!r} exists and is not a folder")
    progress = False if args.quiet else None
    sets = instance_sets(args.quick, seed=0)
    result = qp_benchmark(solvers, quick=args.quick, budget_us=args.budget_us, warm=not args.cold,
                          cold=not args.warm, tight=not args.no_tight, progress=progress, sets=sets)
    print(markdown(result))
    left_out = {n: why for n, why in SLOW.items() if solvers is None and n in available()}
    for name, why in left_out.items():
        print(f"note: {name} left out by default ({why}); --solvers {name} includes it")
    sizes = exact_against_daqp(quick=args.quick) if "daqp" in available() else []
    if sizes:
        print()
        print(sizes_markdown(sizes))
    print()
    for line in claims(result, sizes):
        print(f"- {line}")
    result["exact_against_daqp"] = sizes
    result["machine"] = machine()
    if args.json:
        path = Path(args.json)
        ecdf_png(result, path.with_suffix(".png"))
        save_raw(result, path.with_name(f"{path.stem}_raw.npz"))
        write_json(path, {k: v for k, v in result.items() if not k.startswith("_")})
        print(f"wrote {path}, {path.with_suffix('.png')} and {path.with_name(f'{path.stem}_raw.npz')}")
    if args.export:
        counts = export(sets, Path(args.export))
        print(f"wrote a qpbenchmark test set to {args.export}: {counts['exported']} problems "
              f"({counts['skipped_softened']} softened instances left out); run it with "
              f"python {Path(args.export) / 'gmt_mpc_qpbenchmark.py'} run --author NAME")
    return 0
