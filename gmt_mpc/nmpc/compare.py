"""The three vehicles side by side: every bundled scenario and the stress grid (gmt_mpc.bench.stress).

Per (run, vehicle): FOV retention, the least footprint margin (``footprint_margin_min``: the target's
distance from the nearest footprint edge as a fraction of the half-side), the altitude flown above z_0
(lower means a better image), motor saturation, and the NMPC's solve times against the budget (the
guidance period). ``benchmarks/nmpc_compare.py`` runs it and writes the table and the figure.
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

THREE = ("proposed", "fixed-altitude", "nmpc-fov")
VEHICLES_OVERRIDE = 'vehicles=["proposed", "fixed-altitude", "nmpc-fov"]'
#: The columns of a row, per vehicle.
FIELDS = ("fov_retention", "footprint_margin_min", "z_above_z0_mean", "saturated_fraction", "nlp_median_us",
          "nlp_p99_us", "nlp_max_us", "nlp_deadline_misses", "nlp_failures", "nlp_recovered", "nlp_safe_inputs")

#: The fields every vehicle's finished row holds as numbers (:func:`check_rows`), and the NMPC's NLP times.
NUMBERS = ("fov_retention", "footprint_margin_min", "z_above_z0_mean", "saturated_fraction",
           "nlp_deadline_misses", "nlp_failures", "nlp_recovered", "nlp_safe_inputs")
NLP_TIMES = ("nlp_median_us", "nlp_p99_us", "nlp_max_us")

#: The fallback chain's counts (late, failed, recovered, safe input), in the tables' order.
CHAIN = ("nlp_deadline_misses", "nlp_failures", "nlp_recovered", "nlp_safe_inputs")


def vehicle_row(v: dict[str, Any], steps: float) -> dict[str, Any]:
    """The comparison's fields of one vehicle's summary."""
    us = v["nlp_solve_us"]
    return {"fov_retention": v["fov_retention"], "footprint_margin_min": v["footprint_margin_min"],
            "z_above_z0_mean": v["z_above_z0_mean"], "saturated_fraction": v["saturated_steps"] / steps,
            "nlp_median_us": us["median"], "nlp_p99_us": us["p99"], "nlp_max_us": us["max"],
            "nlp_deadline_misses": v["nlp_deadline_misses"], "nlp_failures": v["nlp_failures"],
            "nlp_recovered": v["nlp_recovered"], "nlp_safe_inputs": v["nlp_safe_inputs"]}


def run_one(label: dict[str, Any], source: str, overrides: Sequence[str]) -> dict[str, Any]:
    """One run with the three vehicles: ``label`` plus, per vehicle, :data:`FIELDS` (never raises)."""
    from ..build import load
    from ..metrics import summarise
    from ..sim.loop import simulate

    row: dict[str, Any] = dict(label)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sc = load(source, [*overrides, VEHICLES_OVERRIDE])
            s = summarise(simulate(sc, progress=False))
    except Exception as exc:  # a failed run is a row with its error
        return {**row, "error": f"{type(exc).__name__}: {exc}"}
    steps = max(1.0, s["simulated_s"] * sc.rates.control_hz)
    row.update(error=None, diverged_at_s=s["diverged_at_s"], diverged_vehicle=s["diverged_vehicle"],
               budget_us=1e6 / sc.rates.guidance_hz, solver=sc.nmpc.solver)
    for name in THREE:
        for key, val in vehicle_row(s["vehicles"][name], steps).items():
            row[f"{name}.{key}"] = val
    return row


def jobs(scenarios: Sequence[str], stress_short: bool | None, seeds: Sequence[int],
         overrides: Sequence[str] = (), ratios: Sequence[float] | None = None
         ) -> list[tuple[dict[str, Any], str, tuple[str, ...]]]:
    """``(label, source, overrides)`` of each run: the bundled scenarios at their own seed, then the stress
    grid (``stress_short``: the short grid, None: none; ``ratios``: these burst ratios, default all) at each
    seed."""
    from ..bench import stress

    settings = json.dumps(list(overrides))
    out = [({"set": "scenario", "case": name, "seed": None, "settings": settings}, name, tuple(overrides))
           for name in scenarios]
    if stress_short is not None:
        for case in stress.cases(short=stress_short, ratios=stress.RATIOS if ratios is None else ratios):
            for seed in seeds:
                out.append(({"set": "stress", "case": case.label, "factor": case.factor, "level": case.level,
                             "ratio": case.ratio, "seed": seed, "settings": settings}, stress.BASE,
                            (*case.overrides, f"seed={seed}", *overrides)))
    for label, source, run_overrides in out:  # the whole run, so that resume never keeps another grid's
        label["job"] = json.dumps([source, *run_overrides])
    return out


def _run_key(label: dict[str, Any]) -> tuple[str, str, int | None]:
    """A run's identity: (set, case, seed); a seed read back from a CSV as 1.0 is 1."""
    seed = label.get("seed")
    return str(label["set"]), str(label["case"]), None if seed is None else int(seed)


def _stored_key(r: dict[str, Any], i: int) -> tuple[str, str, int | None]:
    """:func:`_run_key` of a row read back from a rows.csv, or a ValueError naming what is wrong with it."""
    missing = [c for c in ("set", "case", "seed") if c not in r]
    if missing:
        raise ValueError(f"rows.csv has no {', '.join(missing)} column: it is not a rows.csv of nmpc_compare.py")
    try:
        return _run_key(r)
    except (TypeError, ValueError):
        raise ValueError(f"rows.csv's finished row {i + 1} has seed {r.get('seed')!r}, not a whole number") from None


def resume(job_list: Sequence[tuple[dict[str, Any], str, tuple[str, ...]]], old: Sequence[dict[str, Any]]
           ) -> tuple[list[dict[str, Any]], list[tuple[dict[str, Any], str, tuple[str, ...]]]]:
    """Resume a stopped comparison: the rows of ``old`` (an earlier ``rows.csv``) that finished without an
    error are kept, and only the jobs of ``job_list`` that they do not hold are left to run (an errored row is
    run again). Returns ``(kept rows, jobs to run)``.

    Raises
    ------
    ValueError
        When the rows fail :func:`check_rows`, or a kept row was run with other settings (its ``settings``,
        the ``--set`` overrides, differs from the jobs'), has no ``settings`` column, or is not one of
        ``job_list``'s runs (another grid, seed or ratio; its ``job``, the run's whole scenario and overrides,
        must be the job's: the short and full grids share labels but not durations): old and new rows are
        never mixed silently.
    """
    wanted = {_run_key(label): label for label, _, _ in job_list}
    kept = [r for r in old if not r.get("error")]
    seen = check_rows(old)
    for i, r in enumerate(kept):
        key = _stored_key(r, i)
        if key not in wanted:
            raise ValueError(f"rows.csv holds run {key[1]!r} seed {key[2]} that this job list does not: "
                             "resume with the same --grid, --seeds and --ratios")
        if r.get("settings") != wanted[key]["settings"]:
            raise ValueError(f"settings of {key[1]!r} seed {key[2]} in rows.csv = {r.get('settings')!r}, this run "
                             f"= {wanted[key]['settings']!r}: resume with the same --set options")
        if r.get("job") != wanted[key]["job"]:
            raise ValueError(f"run {key[1]!r} seed {key[2]} in rows.csv = {r.get('job')!r}, in this job list = "
                             f"{wanted[key]['job']!r}: resume with the same --grid, --seeds and --ratios")
    return kept, [j for j in job_list if _run_key(j[0]) not in seen]


def run(job_list: Sequence[tuple[dict[str, Any], str, tuple[str, ...]]], workers: int = 1
        ) -> Iterator[dict[str, Any]]:
    """Rows as they finish (a process pool when ``workers > 1``)."""
    if workers <= 1:
        yield from (run_one(*j) for j in job_list)
        return
    import multiprocessing

    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        yield from pool.map(run_one, *zip(*job_list, strict=True))


def _series(rows: Sequence[dict[str, Any]], ideal: Sequence[dict[str, Any]]
            ) -> list[tuple[str, str, dict[tuple[str, str, int | None], dict[str, Any]]]]:
    """``(label, vehicle, rows by run key)`` of each column: the three vehicles of ``rows`` and, with
    ``ideal``, the converged NMPC of ``ideal`` before the real-time one."""
    def by_key(src: Sequence[dict[str, Any]]) -> dict[tuple[str, str, int | None], dict[str, Any]]:
        return {_run_key(r): r for r in src if not r.get("error")}

    grid = by_key(rows)
    out = [(name, name, grid) for name in THREE[:2]]
    if ideal:
        out.append(("nmpc-fov converged (no deadline)", "nmpc-fov", by_key(ideal)))
    out.append(("nmpc-fov real-time" if ideal else "nmpc-fov", "nmpc-fov", grid))
    return out


def markdown(rows: Sequence[dict[str, Any]], ideal: Sequence[dict[str, Any]] = ()) -> str:
    """One line per bundled scenario and vehicle; then the stress grid per vehicle: the runs that kept the
    target throughout as k/n with the 95 % Wilson interval (:func:`gmt_mpc.intervals.wilson`), the mean FOV
    retention, the worst least footprint margin, the mean altitude and saturation, the NLP times (mean of the
    runs' medians and p99s, the largest) against the budget and the fallback chain's counts (sums).
    ``ideal``: the rows of a run without a deadline, whose NMPC is a fourth vehicle (``converged``); then
    only the runs both sets hold are counted, in every column."""
    import numpy as np

    from ..intervals import wilson

    def cell(x: Any, fmt: str) -> str:
        return "-" if x is None else format(x, fmt)

    series = _series(rows, ideal)
    keys = sorted(set.intersection(*(set(src) for _, _, src in series)), key=str)
    head = ("| vehicle | FOV retention | min footprint margin | mean z - z_0 (m) | saturated | "
            "NLP median / p99 / max (ms) vs budget | late / failed / recovered / safe input |")
    lines = ["| run " + head, "|---" * 8 + "|"]
    for key in (k for k in keys if k[0] == "scenario"):
        for label, name, src in series:
            r = src[key]
            g = {k: r[f"{name}.{k}"] for k in FIELDS}
            nlp = (" / ".join(f"{g[k] / 1e3:.3g}" for k in ("nlp_median_us", "nlp_p99_us", "nlp_max_us"))
                   + f" vs {r['budget_us'] / 1e3:g}" if g["nlp_median_us"] is not None else "-")
            late = " / ".join(str(g[k]) for k in CHAIN) if name == "nmpc-fov" else "-"
            lines.append(f"| {key[1]} | {label} | {cell(g['fov_retention'], '.4f')} | "
                         f"{cell(g['footprint_margin_min'], '.3f')} | {cell(g['z_above_z0_mean'], '.2f')} | "
                         f"{cell(100 * g['saturated_fraction'], '.2f')} % | {nlp} | {late} |")
    grid = [k for k in keys if k[0] == "stress"]
    if grid:
        lines += ["", f"Stress grid, {len(grid)} runs (seeds {', '.join(map(str, sorted({k[2] for k in grid})))})", "",
                  "| vehicle | kept throughout, k/n [95 % Wilson] | mean FOV retention | worst min footprint margin | "
                  "mean z - z_0 (m) | saturated (mean) | NLP median / p99 (mean) / max (ms) vs budget | "
                  "late / failed / recovered / safe input |", "|---" * 8 + "|"]
        for label, name, src in series:
            sel = [src[k] for k in grid]

            def mean(key: str, sel: list[dict[str, Any]] = sel, name: str = name) -> float:
                vals = [r[f"{name}.{key}"] for r in sel if r[f"{name}.{key}"] is not None]
                return float(np.mean(vals)) if vals else float("nan")

            k = sum(_kept(r, name) for r in sel)
            lo, hi = wilson(k, len(sel))
            worst = min(r[f"{name}.footprint_margin_min"] for r in sel)
            late = " / ".join(str(sum(r[f"{name}.{c}"] for r in sel)) for c in CHAIN) if name == "nmpc-fov" else "-"
            nlp = (f"{mean('nlp_median_us') / 1e3:.3g} / {mean('nlp_p99_us') / 1e3:.3g} / "
                   f"{max(r[f'{name}.nlp_max_us'] for r in sel) / 1e3:.3g} vs {sel[0]['budget_us'] / 1e3:g}"
                   if name == "nmpc-fov" else "-")
            lines.append(f"| {label} | {k}/{len(sel)} [{lo:.2f}, {hi:.2f}] | {mean('fov_retention'):.4f} | "
                         f"{worst:.3f} | {mean('z_above_z0_mean'):.2f} | {100 * mean('saturated_fraction'):.2f} % | "
                         f"{nlp} | {late} |")
    failed = [r for src in (rows, ideal) for r in src if r.get("error")]
    if failed:
        lines.append(f"\n{len(failed)} runs failed: " + "; ".join(f"{r['case']}: {r['error']}" for r in failed))
    return "\n".join(lines)


def _kept(row: dict[str, Any], name: str) -> bool:
    """The vehicle kept the target throughout the run (``fov_retention == 1``) and did not diverge."""
    return row[f"{name}.fov_retention"] == 1.0 and row.get("diverged_vehicle") != name


def seeds_table(rows: Sequence[dict[str, Any]], ideal: Sequence[dict[str, Any]] = ()) -> str:
    """The stress grid over seeds: per vehicle the runs that kept the target throughout as ``k/n`` with the
    95 % Wilson interval (:func:`gmt_mpc.intervals.wilson`), the mean retention and the divergences, pooled
    and per factor level. ``ideal``: the rows of a run without a deadline, whose NMPC is the column
    "converged"; only the (case, seed) pairs both hold are counted, so every column is on the same runs.
    With no such run (``--grid none``) a one-line note instead of the table: a k/n of 0/0 has no interval."""
    from ..intervals import wilson

    def key(r: dict[str, Any]) -> tuple[str, int]:
        return str(r["case"]), int(r["seed"])

    grid = {key(r): r for r in rows if r["set"] == "stress" and not r.get("error")}
    conv = {key(r): r for r in ideal if r["set"] == "stress" and not r.get("error")}
    pairs = sorted(set(grid) & set(conv)) if ideal else sorted(grid)
    columns = [("proposed", "proposed", grid), ("fixed-altitude", "fixed-altitude", grid)]
    if ideal:
        columns.append(("NMPC converged (no deadline)", "nmpc-fov", conv))
    columns.append(("NMPC real-time (100 ms deadline)", "nmpc-fov", grid))

    def cell(sel: list[tuple[str, int]], name: str, src: dict[Any, dict[str, Any]]) -> str:
        k = sum(_kept(src[c], name) for c in sel)
        lo, hi = wilson(k, len(sel))
        mean = sum(src[c][f"{name}.fov_retention"] for c in sel) / len(sel)
        return f"{k}/{len(sel)} [{lo:.2f}, {hi:.2f}]; {mean:.3f}"

    if not pairs:  # e.g. --grid none: no runs to count, so no intervals (wilson needs n >= 1)
        return "No stress-grid runs (--grid none, or no finished run both sets hold): no table over seeds."
    chosen = set(pairs)
    levels = list(dict.fromkeys((r["factor"], r["level"]) for c, r in grid.items() if c in chosen))
    seeds = sorted({c[1] for c in pairs})
    lines = [f"Runs that kept the target throughout, k/n [95 % Wilson interval]; mean FOV retention; {len(pairs)} "
             f"runs (seeds {', '.join(map(str, seeds))})", "",
             "| factor level | " + " | ".join(c[0] for c in columns) + " |", "|---" * (len(columns) + 1) + "|"]
    for factor, level in levels:
        sel = [c for c in pairs if (grid[c]["factor"], grid[c]["level"]) == (factor, level)]
        lines.append(f"| {factor} {level} | " + " | ".join(cell(sel, n, src) for _, n, src in columns) + " |")
    lines.append("| **all** | " + " | ".join(f"**{cell(pairs, n, src)}**" for _, n, src in columns) + " |")
    div = " | ".join(str(sum(src[c].get("diverged_vehicle") == n for c in pairs)) for _, n, src in columns)
    lines.append(f"| diverged | {div} |")
    return "\n".join(lines)


def figure(rows: Sequence[dict[str, Any]], ideal: Sequence[dict[str, Any]] = ()) -> Any:
    """Left: the least footprint margin of each vehicle on each bundled scenario. Right: the stress grid's
    mean FOV retention against the burst ratio, per vehicle. ``ideal``: the rows of a run without a
    deadline, whose NMPC is drawn beside (``nmpc-fov, no deadline``); then only the stress runs both hold."""
    import numpy as np
    from matplotlib.figure import Figure

    ok = [r for r in rows if not r.get("error")]
    if ideal:  # the stress runs both sets hold, as in seeds_table
        sel = [r for r in ideal if not r.get("error")]
        both = {(r["case"], r["seed"]) for r in sel if r["set"] == "stress"}
        ok = [r for r in ok if r["set"] != "stress" or (r["case"], r["seed"]) in both]
        both &= {(r["case"], r["seed"]) for r in ok}
        sel = [r for r in sel if r["set"] != "stress" or (r["case"], r["seed"]) in both]
    series = [(name, name, ok) for name in THREE]
    if ideal:
        series.append(("nmpc-fov", f"nmpc-fov, no deadline ({len(both)} stress runs)", sel))
    fig = Figure(figsize=(11, 3.8), layout="constrained")
    left, right = fig.subplots(1, 2)
    width = 0.8 / len(series)
    for k, (name, label, sel) in enumerate(series):
        scen = [r for r in sel if r["set"] == "scenario"]
        x = np.arange(len(scen))
        left.bar(x + (k - (len(series) - 1) / 2) * width, [r[f"{name}.footprint_margin_min"] for r in scen],
                 width, label=label)
        left.set_xticks(x, [r["case"] for r in scen], rotation=20, fontsize=8)
        grid = [r for r in sel if r["set"] == "stress"]
        ratios = sorted({r["ratio"] for r in grid})
        right.plot(ratios, [np.mean([r[f"{name}.fov_retention"] for r in grid if r["ratio"] == q]) for q in ratios],
                   ("o-", "s--", "^-", "v:")[k], label=label)
    left.axhline(0.0, color="k", lw=0.8)
    left.set_ylim(bottom=max(left.get_ylim()[0], -2.0))  # a lost target's margin is unbounded below
    left.set_ylabel("least footprint margin (half-sides; < 0: lost; axis cut at -2)", fontsize=8)
    left.legend(fontsize=8)
    right.set_xlabel("burst per axis / tilt authority (stress grid)")
    right.set_ylabel(f"FOV retention, mean over {len([r for r in ok if r['set'] == 'stress'])} runs")
    right.grid(alpha=0.3)
    right.legend(fontsize=8)
    return fig


def read_rows(path: Any) -> list[dict[str, Any]]:
    """The rows of a ``rows.csv`` written by ``benchmarks/nmpc_compare.py`` (empty cells as None), checked by
    :func:`check_rows`; a one-line ValueError naming ``path`` if it is not a file, empty, not a CSV or not
    such a file."""
    import pandas as pd

    if not os.path.isfile(path):
        raise ValueError(f"{path} is {'a directory' if os.path.isdir(path) else 'missing'}, not a rows.csv file")
    try:
        frame = pd.read_csv(path)
    except pd.errors.EmptyDataError:
        raise ValueError(f"{path} is empty, not a rows.csv of nmpc_compare.py") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"{path} is not a CSV file ({why})") from None
    rows = frame.astype(object).where(frame.notna(), None).to_dict("records")
    try:
        check_rows(rows, list(frame.columns))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    return rows


def check_rows(rows: Sequence[dict[str, Any]], columns: Sequence[str] | None = None
               ) -> set[tuple[str, str, int | None]]:
    """The run keys of the finished rows (no ``error``) of a rows.csv read back, or a one-line ValueError: a
    column the tables need is missing (of ``columns``, default the rows' keys), a run is there twice, or a
    finished row is cut or edited (a cell the tables read is not a number: :data:`NUMBERS`)."""
    have = set(columns) if columns is not None else {c for r in rows for c in r}
    stress = any(r.get("set") == "stress" for r in rows)
    need = ["set", "case", "seed", "error", "budget_us", *(f"{n}.{f}" for n in THREE for f in FIELDS),
            *(("factor", "level", "ratio") if stress else ())]
    if have or rows:
        missing = [c for c in need if c not in have]
        if missing:
            raise ValueError(f"rows.csv has no {', '.join(missing[:4])}{'...' if len(missing) > 4 else ''} "
                             "column: it is not a rows.csv of nmpc_compare.py")
    seen: set[tuple[str, str, int | None]] = set()
    for i, r in enumerate(r for r in rows if not r.get("error")):
        key = _stored_key(r, i)
        if key in seen:
            raise ValueError(f"rows.csv holds run {key[1]!r} seed {key[2]} twice: remove one")
        seen.add(key)
        for name in THREE:
            for field in NUMBERS + (NLP_TIMES if name == "nmpc-fov" else ()):
                value = r.get(f"{name}.{field}")
                if not isinstance(value, int | float) or value != value:
                    raise ValueError(f"rows.csv's row of {key[1]!r} seed {key[2]} has {name}.{field} = {value!r}, "
                                     "not a number (a cut or edited row): remove it (--resume runs it again)")
    return seen
