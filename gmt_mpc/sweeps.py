"""Parameter sweeps: a grid of scenario values times seeds, run locally or on a Dask cluster.

Every run becomes one row per vehicle with the figures of its ``summary.json``. Rows are appended to
``rows.jsonl`` as runs finish, so an interrupted sweep keeps them and ``resume=True`` skips them. A run
that fails (an exception, or a divergence) is a row with its error; it never ends the sweep. Only the
summaries are kept in memory.
"""

from __future__ import annotations

import itertools
import json
import os
import sys
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .build import load
from .config import assignment, parse_grid
from .errors import ConfigError, GmtMpcError
from .output import atomic_write, write_json, write_text

#: Figures of a vehicle's summary copied into each row (``qp_solve_us`` flattened).
METRICS = ("gamma_min", "lambda_min", "fov_retention", "first_loss_s", "max_abs_ex", "max_abs_ey", "rms_exy",
           "motor_min", "motor_max", "saturated_steps", "fallback_count", "qp_failures", "sensor_holds")
#: Row fields that depend on the machine, not on the run (left out when comparing sweeps).
WALL_FIELDS = ("sim_wall_s", "qp_solve_us_median")
ROWS_FILE = "rows.jsonl"


@dataclass(frozen=True)
class Run:
    """One run of the sweep: a grid point (index and values) and a seed."""

    point: int
    values: tuple[tuple[str, Any], ...]
    seed: int

    @property
    def run_id(self) -> str:
        return f"{self.point}-{self.seed}"

    def overrides(self, base: Sequence[str]) -> list[str]:
        return [*base, *(assignment(k, v) for k, v in self.values), f"seed={self.seed}"]


def plan(scenario: str | Path, grid: Mapping[str, Sequence[Any]], seeds: int | Sequence[int],
         overrides: Sequence[str] = ()) -> list[Run]:
    """Every (grid point, seed), each grid point validated up front (a bad value fails before any run)."""
    seed_list = list(range(seeds)) if isinstance(seeds, int) else list(seeds)
    if not seed_list:
        raise ConfigError("seeds must be at least 1")
    keys = list(grid)
    runs = []
    for point, combo in enumerate(itertools.product(*(grid[k] for k in keys))):
        values = tuple(zip(keys, combo, strict=True))
        probe = Run(point, values, seed_list[0])
        try:
            load(scenario, probe.overrides(overrides))
        except ConfigError as exc:
            raise ConfigError(f"grid {', '.join(f'{k}={v!r}' for k, v in values)}: {exc}") from None
        runs += [Run(point, values, s) for s in seed_list]
    return runs


def run_one(scenario: str, overrides: Sequence[str], run: Run) -> list[dict[str, Any]]:
    """Run one sweep member and return its rows (one per vehicle); never raises."""
    import warnings

    from .metrics import summarise
    from .sim.loop import simulate

    base = {"run_id": run.run_id, "point": run.point, "seed": run.seed, **dict(run.values)}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sc = load(scenario, run.overrides(overrides))
            s = summarise(simulate(sc, progress=False))
    except Exception as exc:  # a failed run is a row with its error, never the end of the sweep
        return [{**base, "vehicle": None, "error": f"{type(exc).__name__}: {exc}"}]
    error = f"diverged at t = {s['diverged_at_s']} s" if s["diverged_at_s"] is not None else None
    rows = []
    for vehicle, v in s["vehicles"].items():
        rows.append({**base, "vehicle": vehicle, "error": error, "sim_wall_s": s["sim_wall_s"],
                     "simulated_s": s["simulated_s"], **{k: v[k] for k in METRICS},
                     "qp_solve_us_median": v["qp_solve_us"]["median"],
                     "fallback_rate": v["fallback_count"] / max(1.0, s["simulated_s"] * sc.rates.guidance_hz)})
    return rows


#: What a sweep says when its worker processes die (most often: a script without a ``__main__`` guard).
GUARD_HINT = ("sweep: a worker process died; with workers > 1 each worker re-runs your script, so put the "
              "sweep call under `if __name__ == \"__main__\":` (or pass workers=1)")


def _reimported() -> bool:
    """Whether this is a spawned worker still starting up, re-running the user's script (multiprocessing's
    own test, ``_check_not_importing_main``)."""
    import multiprocessing

    return bool(getattr(multiprocessing.current_process(), "_inheriting", False))


def _local(scenario: str, overrides: Sequence[str], runs: Sequence[Run], workers: int) -> Iterator[list[dict]]:
    if workers <= 1:
        for run in runs:
            yield run_one(scenario, overrides, run)
        return
    try:
        yield from _pool(scenario, overrides, runs, workers)
    except BrokenProcessPool:
        raise GmtMpcError(GUARD_HINT) from None


def _pool(scenario: str, overrides: Sequence[str], runs: Sequence[Run], workers: int) -> Iterator[list[dict]]:
    import multiprocessing

    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        pending: set[Future] = set()
        todo = iter(runs)
        try:
            for run in itertools.islice(todo, 2 * workers):
                pending.add(pool.submit(run_one, scenario, list(overrides), run))
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    yield fut.result()
                    nxt = next(todo, None)
                    if nxt is not None:
                        pending.add(pool.submit(run_one, scenario, list(overrides), nxt))
        finally:
            for fut in pending:
                fut.cancel()


def _dask(scenario: str, overrides: Sequence[str], runs: Sequence[Run], address: str) -> Iterator[list[dict]]:
    try:
        from distributed import Client, as_completed
    except ImportError as exc:
        raise ConfigError("dask needs dask.distributed: pip install 'gmt-mpc[sweep]'") from exc
    try:
        client = Client(address, timeout=10)
    except (OSError, TimeoutError, ValueError) as exc:
        raise GmtMpcError(f"cannot connect to the Dask scheduler at {address!r}: {exc}") from None
    try:
        futures = [client.submit(run_one, scenario, list(overrides), run, pure=False) for run in runs]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            client.cancel(futures)
    finally:
        client.close()


@dataclass
class SweepResult:
    """A sweep's rows, its aggregate table and where they were written."""

    rows: Any  # pandas.DataFrame
    aggregate: Any  # pandas.DataFrame
    folder: Path | None
    interrupted: bool = False
    skipped: int = 0  #: runs already in rows.jsonl (resume)


def _read_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    rows = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:  # a line cut by a crash: that run is simply run again
            continue
    return rows


def aggregate(rows: Any, keys: Sequence[str]) -> Any:
    """Per grid point and vehicle: retention probability (Wilson 95 %), gamma_min quantiles, fallback rate.

    ``retention_p`` is the fraction of runs with ``fov_retention == 1`` (the target never lost).
    """
    import pandas as pd
    from scipy.stats import binomtest

    ok = rows[rows["vehicle"].notna()] if len(rows) else rows
    out = []
    for (point, vehicle), grp in ok.groupby(["point", "vehicle"], sort=True):
        n = len(grp)
        kept = int((grp["fov_retention"] == 1.0).sum())
        ci = binomtest(kept, n).proportion_ci(confidence_level=0.95, method="wilson")
        g = grp["gamma_min"].astype(float)
        out.append({"point": point, "vehicle": vehicle, **{k: grp[k].iloc[0] for k in keys}, "runs": n,
                    "errors": int(grp["error"].notna().sum()), "retention_p": kept / n, "retention_lo": ci.low,
                    "retention_hi": ci.high, "gamma_min_q05": g.quantile(0.05), "gamma_min_q50": g.quantile(0.5),
                    "gamma_min_q95": g.quantile(0.95), "fov_retention_mean": grp["fov_retention"].mean(),
                    "fallback_rate": grp["fallback_rate"].mean()})
    return pd.DataFrame(out)


def sweep(scenario: str | Path = "paper-nominal", grid: Mapping[str, Sequence[Any]] | Sequence[str] = (),
          seeds: int | Sequence[int] = 1, workers: int | None = None, dask: str | None = None,
          out: str | Path | None = None, resume: bool = False, overrides: Sequence[str] = (),
          progress: bool | None = None) -> SweepResult:
    """Run ``scenario`` over every grid point and seed.

    Parameters
    ----------
    grid : mapping or sequence of str
        ``{"translational.N": [2, 3]}`` or ``["translational.N=2,3"]``.
    seeds : int or sequence of int
        A count (seeds 0..n-1) or explicit seeds.
    workers : int, optional
        Local processes (default: the core count); 1 runs in this process.
    dask : str, optional
        Address of a running dask.distributed scheduler (``tcp://host:port``) instead of local workers.
    out : path, optional
        Folder for ``rows.jsonl`` (streamed), ``rows.csv/json``, ``aggregate.csv/json``, ``sweep.json`` and
        ``retention.png``. Without it nothing is written and nothing can be resumed.
    resume : bool
        Skip the runs already in ``out/rows.jsonl``.

    Returns
    -------
    SweepResult
        Rows and aggregate as pandas DataFrames.
    """
    import pandas as pd

    if _reimported():  # a worker re-running an unguarded script: leave quietly, the parent says why (GUARD_HINT)
        raise SystemExit(3)

    grid_map = parse_grid(list(grid)) if not isinstance(grid, Mapping) else {k: list(v) for k, v in grid.items()}
    source = str(scenario)
    runs = plan(source, grid_map, seeds, overrides)
    folder = Path(out) if out is not None else None
    rows_path = folder / ROWS_FILE if folder else None
    if folder:
        if folder.exists() and any(folder.iterdir()) and not resume:
            raise ConfigError(f"out {str(folder)!r} is not empty; pass resume=True to continue that sweep")
        folder.mkdir(parents=True, exist_ok=True)
    done_rows = _read_rows(rows_path) if (rows_path and resume) else []
    done = {r["run_id"] for r in done_rows}
    todo = [r for r in runs if r.run_id not in done]
    results = list(done_rows)
    interrupted = False
    bar = _bar(len(runs), len(runs) - len(todo), progress)
    stream = _dask(source, overrides, todo, dask) if dask else _local(source, overrides, todo,
                                                                     workers or os.cpu_count() or 1)
    try:
        with open(rows_path, "a", encoding="utf-8") if rows_path else _NullFile() as sink:
            for rows in stream:
                for row in rows:
                    sink.write(json.dumps(row, allow_nan=False, default=_json_default) + "\n")
                sink.flush()
                results += rows
                if bar is not None:
                    bar.update(1)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if bar is not None:
            bar.close()
    keys = list(grid_map)
    frame = pd.DataFrame(results)
    if len(frame):
        frame = frame.sort_values(["point", "seed", "vehicle"], na_position="first", kind="stable")
        frame = frame.reset_index(drop=True)
    agg = aggregate(frame, keys)
    if folder:
        _write(folder, frame, agg, keys, {"scenario": source, "grid": grid_map, "seeds": seeds,
                                          "overrides": list(overrides), "runs": len(runs),
                                          "completed_runs": len({r["run_id"] for r in results}),
                                          "interrupted": interrupted})
    return SweepResult(frame, agg, folder, interrupted, len(done))


def _json_default(value: Any) -> Any:
    if isinstance(value, np.integer | np.floating):
        return value.item()
    raise TypeError(f"not JSON serialisable: {value!r}")


class _NullFile:
    def __enter__(self) -> _NullFile:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def write(self, text: str) -> None:
        return None

    def flush(self) -> None:
        return None


def _bar(total: int, initial: int, progress: bool | None) -> Any:
    if progress is None:
        progress = sys.stderr.isatty()
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc="sweep", unit=" runs", file=sys.stderr)


def _write(folder: Path, rows: Any, agg: Any, keys: Sequence[str], meta: dict[str, Any]) -> None:
    write_text(folder / "rows.csv", rows.to_csv(index=False))
    write_text(folder / "aggregate.csv", agg.to_csv(index=False))
    write_text(folder / "rows.json", rows.to_json(orient="records", indent=1))
    write_text(folder / "aggregate.json", agg.to_json(orient="records", indent=1))
    if len(agg) and keys:
        retention_png(agg, keys, folder / "retention.png")
    write_json(folder / "sweep.json", meta)


def retention_png(agg: Any, keys: Sequence[str], path: Path) -> None:
    """:func:`gmt_mpc.plots.retention` (retention with Wilson intervals, gamma_min quantiles) as a PNG."""
    import matplotlib.pyplot as plt

    from .plots import retention

    fig = retention(agg, keys)
    fig.tight_layout()
    atomic_write(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)


__all__ = ["METRICS", "WALL_FIELDS", "SweepResult", "aggregate", "parse_grid", "plan", "run_one", "sweep"]
