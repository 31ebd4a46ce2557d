"""Parameter sweeps: a grid of scenario values times seeds, run locally or on a Dask cluster.

Every run becomes one row per vehicle with the figures of its ``summary.json``; only the summaries are
kept in memory. What a sweep folder promises (docs/reliability.md lists each with its test):

- ``sweep.json``, written before the first run, records the request (the resolved scenario's SHA-256, the
  grid, the seeds, the overrides, the package version) and its hash; ``resume=True`` refuses a folder whose
  request differs, in one line naming what differs;
- ``rows.jsonl`` holds whole runs: each run's rows are appended as it finishes, and on resume every line is
  checked against the plan; a torn or malformed line, or a run missing one of its vehicle rows, is dropped
  (the file is rewritten atomically first) and that run computed again;
- a run that fails is a row with its error, and a worker process that dies (killed, out of memory) is a
  failed row of the run it held: the worker is replaced and the sweep goes on (resume retries such runs);
- Ctrl-C stops the sweep (the CLI treats SIGTERM and SIGHUP alike): runs not finished are not recorded,
  the workers are stopped, and workers whose sweeping process is gone exit by themselves;
- one sweep at a time writes a folder (a lock); nothing is created before the runs can start.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import signal
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import config
from ._validate import integer
from ._version import __version__
from .build import load
from .config import assignment, parse_grid
from .errors import ConfigError, GmtMpcError, OutputError, ParameterTypeError
from .intervals import CONFIDENCE, METHODS, paired_difference, wilson
from .output import (
    Held,
    atomic_write,
    entries,
    folder_path,
    hold,
    write_text,
)
from .stops import deferred_signals, stopped_by_signal, stopping_on_signals
from .workers import DaskWorkers, LocalWorkers, Lost

#: Figures of a vehicle's summary copied into each row (``qp_solve_us`` flattened).
METRICS = ("gamma_min", "lambda_min", "fov_retention", "first_loss_s", "max_abs_ex", "max_abs_ey", "rms_exy",
           "motor_min", "motor_max", "saturated_steps", "fallback_count", "qp_failures", "sensor_holds")
#: Row fields that depend on the machine, not on the run (left out when comparing sweeps).
WALL_FIELDS = ("sim_wall_s", "qp_solve_us_median")
ROWS_FILE, MANIFEST = "rows.jsonl", "sweep.json"
#: Columns of the aggregate table; the grid keys come after ``vehicle``.
AGGREGATE_COLUMNS = ("point", "vehicle", "runs", "kept", "errors", "retention_p", "retention_lo", "retention_hi",
                     "gamma_min_q05", "gamma_min_q50", "gamma_min_q95", "fov_retention_mean", "fallback_rate")
#: Columns of the paired differences (``pair``: "<vehicle> - fixed-altitude"); the grid keys come after ``pair``.
DIFFERENCE_COLUMNS = ("point", "pair", "runs", "both_kept", "first_only", "second_only", "neither",
                      "retention_diff", "diff_lo", "diff_hi")
#: The vehicle every other one is compared with.
BASELINE = "fixed-altitude"
#: The start of the error of a run whose worker process died; resume runs these again.
LOST = "worker process died"
_NUMBERS = ("sim_wall_s", "simulated_s", *METRICS, "qp_solve_us_median", "fallback_rate")
_MISSING = object()


@dataclass(frozen=True)
class Run:
    """One run of the sweep: a grid point (index and values), a seed, and the vehicles it has rows for."""

    point: int
    values: tuple[tuple[str, Any], ...]
    seed: int
    vehicles: tuple[str, ...] = ()

    @property
    def run_id(self) -> str:
        return f"{self.point}-{self.seed}"

    def overrides(self, base: Sequence[str]) -> list[str]:
        return [*self.point_overrides(base), f"seed={self.seed}"]

    def point_overrides(self, base: Sequence[str]) -> list[str]:
        """The overrides of this run's grid point, without the seed."""
        return [*base, *(assignment(k, v) for k, v in self.values)]

    def key(self) -> dict[str, Any]:
        """The fields that say which run a row belongs to."""
        return {"run_id": self.run_id, "point": self.point, "seed": self.seed, **dict(self.values)}

    def failed(self, error: str) -> list[dict[str, Any]]:
        """The one row of a run that produced no result."""
        return [{**self.key(), "vehicle": None, "error": error}]

    def owns(self, row: Any) -> bool:
        """Whether ``row`` (read back from rows.jsonl) is a well-formed row of this run."""
        if not isinstance(row, dict) or any(row.get(k, _MISSING) != v for k, v in self.key().items()):
            return False
        error = row.get("error", _MISSING)
        if not isinstance(error, str | None):
            return False
        if row.get("vehicle") is None:
            return isinstance(error, str) and not error.startswith(LOST)
        return row["vehicle"] in self.vehicles and all(
            isinstance(row.get(k, _MISSING), int | float | None) and not isinstance(row[k], bool) for k in _NUMBERS)

    def complete(self, rows: list[dict[str, Any]]) -> bool:
        """Whether ``rows`` (each owned) are the whole result: one error row, or one row per vehicle."""
        if len(rows) == 1 and rows[0]["vehicle"] is None:
            return True
        return sorted(r["vehicle"] or "" for r in rows) == sorted(self.vehicles)


def _seed_list(param: str, seeds: Any) -> list[int]:
    """Seeds ``0..n-1`` from a count, or an explicit list of distinct integers >= 0."""
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        if seeds < 1:
            raise ConfigError(f"{param} ({seeds}) must be at least 1")
        return list(range(seeds))
    if isinstance(seeds, str | bytes) or not isinstance(seeds, Sequence):
        raise ParameterTypeError(f"{param} ({seeds!r}) must be a count or a list of seeds")
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, int | np.integer) or s < 0:
            raise ConfigError(f"{param} ({s!r}) must be an integer >= 0")
    out = [int(s) for s in seeds]
    if not out:
        raise ConfigError(f"{param} must name at least one seed")
    if len(set(out)) != len(out):
        raise ConfigError(f"{param} ({out}) has a repeat")
    return out


def plan(scenario: str | Path, grid: Mapping[str, Sequence[Any]], seeds: int | Sequence[int],
         overrides: Sequence[str] = ()) -> list[Run]:
    """Every (grid point, seed), each grid point validated up front (a bad value fails before any run)."""
    seed_list = _seed_list("seeds", seeds)
    keys = list(grid)
    runs = []
    for point, combo in enumerate(itertools.product(*(grid[k] for k in keys))):
        values = tuple(zip(keys, combo, strict=True))
        probe = Run(point, values, seed_list[0])
        try:
            sc = load(scenario, probe.overrides(overrides))
        except ConfigError as exc:
            if not values:
                raise
            raise ConfigError(f"grid {', '.join(f'{k}={v!r}' for k, v in values)}: {exc}") from None
        runs += [Run(point, values, s, sc.vehicles) for s in seed_list]
    return runs


#: The grid point a worker loaded last, without its seed: ``{(source, file stamp, overrides): Scenario}``.
_LOADED: dict[tuple[Any, ...], Any] = {}


def _stamp(source: str) -> tuple[int, int] | None:
    """A scenario file's modification time and size (None for a bundled name): an edited file is loaded again."""
    try:
        st = os.stat(source)
    except OSError:
        return None
    return st.st_mtime_ns, st.st_size


def point_scenario(source: str, overrides: Sequence[str], run: Run) -> config.Scenario:
    """``load(source, run.overrides(overrides))``, with the grid point loaded once per worker: a sweep's
    runs of one point differ only in their seed (checked by :func:`_seed_list`), so the scenario of the last
    point is kept and given each run's seed (``dataclasses.replace``)."""
    from dataclasses import replace

    fixed = run.point_overrides(overrides)
    key = (source, _stamp(source), tuple(fixed))
    if key not in _LOADED:
        _LOADED.clear()
        _LOADED[key] = load(source, fixed)
    return replace(_LOADED[key], seed=run.seed)


def run_one(scenario: str, overrides: Sequence[str], run: Run) -> list[dict[str, Any]]:
    """Run one sweep member and return its rows (one per vehicle).

    A failure is a row with its error; only an interruption (Ctrl-C) raises, as KeyboardInterrupt: a run
    cut short is not a result. The scenario of a grid point is loaded once per worker
    (:func:`point_scenario`), its compiled engine built once per process (``sim.compiled.engine``).
    """
    import warnings

    from .metrics import summarise
    from .sim.loop import simulate

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sc = point_scenario(scenario, overrides, run)
            res = simulate(sc, progress=False)
        if res.interrupted:
            raise KeyboardInterrupt
        s = summarise(res)
    except Exception as exc:  # a failed run is a row with its error, never the end of the sweep
        if stopped_by_signal(exc):  # Ctrl-C turned into a library's own error: not the run's failure
            raise KeyboardInterrupt from None
        return run.failed(f"{type(exc).__name__}: {exc}")
    error = f"diverged at t = {s['diverged_at_s']} s" if s["diverged_at_s"] is not None else None
    rows = []
    for vehicle, v in s["vehicles"].items():
        rows.append({**run.key(), "vehicle": vehicle, "error": error, "sim_wall_s": s["sim_wall_s"],
                     "simulated_s": s["simulated_s"], **{k: v[k] for k in METRICS},
                     "qp_solve_us_median": v["qp_solve_us"]["median"],
                     "fallback_rate": v["fallback_count"] / max(1.0, s["simulated_s"] * sc.rates.guidance_hz)})
    return rows


def _serial(fn: Callable[..., Any], args: tuple[Any, ...], runs: Sequence[Run]) -> Iterator[tuple[Run, Any]]:
    """The runs in this process, one after the other (Ctrl-C inside one stops them)."""
    for run in runs:
        yield run, fn(*args, run)


@dataclass
class SweepResult:
    """A sweep's rows, its aggregate table and where they were written."""

    rows: Any  # pandas.DataFrame
    aggregate: Any  # pandas.DataFrame
    folder: Path | None
    interrupted: bool = False
    skipped: int = 0  #: runs already in rows.jsonl (resume)
    notes: list[str] = field(default_factory=list)  #: what resume repaired, and why there is no map
    differences: Any = None  #: pandas.DataFrame of :func:`differences`


def _grid(grid: Any) -> dict[str, list[Any]]:
    """The grid as ``{key: [values]}`` from a mapping, a list of ``KEY=V1,V2`` specs, or one spec."""
    if isinstance(grid, str):
        grid = [grid]
    if isinstance(grid, Mapping):
        out = {}
        for key, values in grid.items():
            if not isinstance(key, str):
                raise ParameterTypeError(f"grid key ({key!r}) must be a string")
            if isinstance(values, str | bytes) or not isinstance(values, Sequence):
                raise ParameterTypeError(f"grid {key} ({values!r}) must be a list of values")
            if not values:
                raise ConfigError(f"grid {key} has no values")
            out[key] = list(values)
    elif not isinstance(grid, Sequence) or not all(isinstance(g, str) for g in grid):
        raise ParameterTypeError(f"grid ({grid!r}) must be a mapping {{key: [values]}} or a list of "
                                 "'KEY=V1,V2,...' strings")
    else:
        out = parse_grid(list(grid))
    for key, values in out.items():  # as the seeds: a repeated point would run twice and count twice
        if len({repr(v) for v in values}) != len(values):
            raise ConfigError(f"grid {key} ({values!r}) has a repeat")
    return out


#: The keys of a sweep file's ``[sweep]`` table, and what each holds.
FILE_KEYS = {"scenario": "a bundled name or a TOML path (relative to the sweep file)",
             "grid": "a table {key = [values]}", "seeds": "a count or a list of seeds",
             "set": "a list of 'KEY=VALUE' overrides", "description": "a note"}


def read_plan(path: str | Path) -> dict[str, Any]:
    """A sweep file: a TOML file whose ``[sweep]`` table names the scenario, the grid, the seeds and the
    fixed overrides (``sweeps/*.toml``). Returns :func:`sweep`'s keyword arguments ``scenario``, ``grid``,
    ``seeds`` and ``overrides``; every value is checked by :func:`sweep` itself.
    """
    import tomllib

    from .config.rules import one_of

    file = Path(path)
    try:
        table = tomllib.loads(file.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"sweep file {str(file)!r} cannot be read: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"sweep file {str(file)!r} is not valid TOML: {str(exc).splitlines()[0]}") from None
    body = table.get("sweep")
    if not isinstance(body, dict) or set(table) != {"sweep"}:
        raise ConfigError(f"sweep file {str(file)!r} must hold one [sweep] table (with {', '.join(FILE_KEYS)})")
    for key in body:
        one_of("sweep", key, tuple(FILE_KEYS))
    scenario = body.get("scenario")
    if not isinstance(scenario, str) or not scenario:
        raise ConfigError(f"sweep.scenario ({scenario!r}) must be {FILE_KEYS['scenario']}")
    if scenario.endswith(".toml") and not Path(scenario).is_absolute():
        scenario = str(file.parent / scenario)
    if not isinstance(body.get("grid", {}), dict):
        raise ConfigError(f"sweep.grid ({body['grid']!r}) must be {FILE_KEYS['grid']}")
    fixed = body.get("set", [])
    if not isinstance(fixed, list):
        raise ConfigError(f"sweep.set ({fixed!r}) must be {FILE_KEYS['set']}")
    return {"scenario": scenario, "grid": body.get("grid", {}), "seeds": body.get("seeds"), "overrides": fixed}


def _request(source: str, grid: dict[str, list[Any]], seeds: list[int], overrides: list[str]) -> dict[str, Any]:
    """What a sweep folder holds the results of; all but ``scenario`` (a label) is compared on resume."""
    resolved = config.dumps(load(source, overrides)).encode()
    return {"scenario": source, "grid": grid, "seeds": seeds, "overrides": overrides,
            "scenario_sha256": hashlib.sha256(resolved).hexdigest(), "gmt_mpc": __version__}


def _digest(request: dict[str, Any]) -> str:
    compared = {k: v for k, v in request.items() if k != "scenario"}
    return hashlib.sha256(json.dumps(compared, sort_keys=True, default=str).encode()).hexdigest()


def _differs(folder: Path, request: dict[str, Any]) -> None:
    """Raise ConfigError unless ``folder``'s manifest records the same request."""
    try:
        manifest = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
        theirs = manifest["request"]
        same = manifest["request_sha256"] == _digest(request)
    except (OSError, ValueError, KeyError, TypeError):
        raise ConfigError(f"out {str(folder)!r} has no readable {MANIFEST}: it is not a sweep that can be resumed"
                          ) from None
    if not same:
        what = next((k for k in request if k != "scenario" and theirs.get(k) != request[k]), "request")
        there, here = theirs.get(what), request.get(what)
        if what == "scenario_sha256":  # the file changed, or another scenario: name them, shorten the hashes
            what = "the resolved scenario"
            there, here = f"{theirs.get('scenario')} {str(there)[:12]}", f"{request['scenario']} {here[:12]}"
        raise ConfigError(f"out {str(folder)!r} holds a different sweep: {what} differs ({there!r} there, "
                          f"{here!r} here); resume needs the same request")


def _read_rows(folder: Path, runs: Sequence[Run]) -> tuple[list[dict], list[str]]:
    """The rows of the runs of ``runs`` that rows.jsonl holds whole, and notes on what was dropped."""
    path = folder / ROWS_FILE
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except FileNotFoundError:
        return [], []
    except OSError as exc:
        raise OutputError(f"out {str(path)!r} cannot be read ({exc.strerror}); a symbolic link is not followed"
                          ) from None
    with os.fdopen(fd, encoding="utf-8", errors="replace") as fh:
        lines = fh.read().splitlines()
    by_id = {r.run_id: r for r in runs}
    groups: dict[str, list[dict]] = {}
    dropped = 0
    for line in lines:
        try:
            row = json.loads(line)
        except ValueError:
            row = None
        run = by_id.get(row.get("run_id")) if isinstance(row, dict) else None  # type: ignore[arg-type]
        if run is None or not run.owns(row):
            dropped += 1
            continue
        groups.setdefault(run.run_id, []).append(row)
    kept = {rid: rows for rid, rows in groups.items() if by_id[rid].complete(rows)}
    partial = len(groups) - len(kept)
    notes = [f"{ROWS_FILE}: dropped {dropped} line(s) (torn, malformed, of another plan, or of a run whose "
             f"worker died) and {partial} incomplete run(s); they are computed again"] if dropped or partial else []
    return [row for rows in kept.values() for row in rows], notes


def _open_rows(folder: Path, rows: list[dict]) -> Any:
    """rows.jsonl rewritten (atomically) with ``rows``, then opened to append (never through a link)."""
    path = folder / ROWS_FILE
    write_text(path, "".join(_line(r) for r in rows))
    try:
        return open(path, "a", encoding="utf-8",  # closed by the caller, after the runs
                    opener=lambda p, flags: os.open(p, flags | getattr(os, "O_NOFOLLOW", 0)))
    except OSError as exc:
        raise OutputError(f"out {str(path)!r} cannot be opened: {exc.strerror}") from None


def _line(row: dict) -> str:
    return json.dumps(row, allow_nan=False, default=_json_default) + "\n"


def _kept(grp: Any) -> Any:
    """Per row: the target never lost (``fov_retention == 1``)."""
    return grp["fov_retention"] == 1.0


def aggregate(rows: Any, keys: Sequence[str]) -> Any:
    """Per grid point and vehicle: retention probability (Wilson 95 %), gamma_min quantiles, fallback rate.

    ``retention_p = kept / runs``, the fraction of runs with ``fov_retention == 1`` (the target never lost),
    with its Wilson score interval ``[retention_lo, retention_hi]`` (:func:`gmt_mpc.intervals.wilson`).
    """
    import pandas as pd

    out: list[dict[str, Any]] = []
    ok = rows[rows["vehicle"].notna()] if len(rows) else rows
    for (point, vehicle), grp in (ok.groupby(["point", "vehicle"], sort=True) if len(ok) else ()):
        n = len(grp)
        kept = int(_kept(grp).sum())
        lo, hi = wilson(kept, n)
        g = grp["gamma_min"].astype(float)
        out.append({"point": point, "vehicle": vehicle, **{k: grp[k].iloc[0] for k in keys}, "runs": n, "kept": kept,
                    "errors": int(grp["error"].notna().sum()), "retention_p": kept / n, "retention_lo": lo,
                    "retention_hi": hi, "gamma_min_q05": g.quantile(0.05), "gamma_min_q50": g.quantile(0.5),
                    "gamma_min_q95": g.quantile(0.95), "fov_retention_mean": grp["fov_retention"].mean(),
                    "fallback_rate": grp["fallback_rate"].mean()})
    return pd.DataFrame(out, columns=AGGREGATE_COLUMNS[:2] + tuple(keys) + AGGREGATE_COLUMNS[2:])


def differences(rows: Any, keys: Sequence[str]) -> Any:
    """Per grid point, each vehicle's retention probability minus the fixed-altitude vehicle's, on the seeds
    both ran: the paired table, the difference and Newcombe's paired interval
    (:func:`gmt_mpc.intervals.paired_difference`). Empty without a fixed-altitude vehicle."""
    import pandas as pd

    out: list[dict[str, Any]] = []
    ok = rows[rows["vehicle"].notna()] if len(rows) else rows
    vehicles = list(dict.fromkeys(ok["vehicle"])) if len(ok) else []
    if BASELINE in vehicles:
        for point, grp in ok.groupby("point", sort=True):
            kept = grp.assign(kept=_kept(grp)).pivot(index="seed", columns="vehicle", values="kept")
            for vehicle in (v for v in vehicles if v != BASELINE and v in kept):
                pair = kept[[vehicle, BASELINE]].dropna().astype(bool)
                a, b = pair[vehicle].to_numpy(), pair[BASELINE].to_numpy()
                d = paired_difference(int(np.sum(a & b)), int(np.sum(a & ~b)), int(np.sum(~a & b)),
                                      int(np.sum(~a & ~b)))
                out.append({"point": point, "pair": f"{vehicle} - {BASELINE}", **{k: grp[k].iloc[0] for k in keys},
                            "runs": d.n, "both_kept": d.both, "first_only": d.first_only,
                            "second_only": d.second_only, "neither": d.neither, "retention_diff": d.diff,
                            "diff_lo": d.low, "diff_hi": d.high})
    return pd.DataFrame(out, columns=DIFFERENCE_COLUMNS[:2] + tuple(keys) + DIFFERENCE_COLUMNS[2:])


#: The exit code of a spawned worker that found itself re-running the user's script (no ``__main__`` guard).
REIMPORT_EXIT = 87
#: What a sweep says then, in one line.
GUARD_HINT = ("sweep: the worker processes re-run your script, which calls sweep at import: put the call "
              "under `if __name__ == \"__main__\":` (or pass workers=1)")


def _reimported() -> bool:
    """Whether this is a spawned worker still starting up, re-running the user's script (multiprocessing's
    own test, as in its ``_check_not_importing_main``)."""
    import multiprocessing

    return bool(getattr(multiprocessing.current_process(), "_inheriting", False))


def sweep(scenario: str | Path = "paper-nominal", grid: Mapping[str, Sequence[Any]] | Sequence[str] = (),
          seeds: int | Sequence[int] | None = None, workers: int | None = None, dask: str | None = None,
          out: str | Path | None = None, resume: bool = False, overrides: Sequence[str] = (),
          progress: bool | None = None) -> SweepResult:
    """Run ``scenario`` over every grid point and seed.

    Parameters
    ----------
    grid : mapping or sequence of str
        ``{"translational.N": [2, 3]}`` or ``["translational.N=2,3"]``. A ``seed`` key gives the seeds
        (then ``seeds`` must not be given).
    seeds : int or sequence of int
        A count (seeds 0..n-1, default 1) or explicit distinct seeds.
    workers : int, optional
        Local processes (default: the core count); 1 runs in this process.
    dask : str, optional
        Address of a running dask.distributed scheduler (``tcp://host:port``) instead of local workers.
    out : path, optional
        Folder for ``sweep.json`` (the request, first), ``rows.jsonl`` (streamed), ``rows.csv/json``,
        ``aggregate.csv/json`` and ``retention.png``. Without it nothing is written and nothing can be resumed.
    resume : bool
        Continue the sweep in ``out``: the same request only; the runs it holds whole are kept.
    overrides : sequence of str
        Fixed ``KEY=VALUE`` overrides; not a grid key, and not ``seed``.

    Returns
    -------
    SweepResult
        Rows and aggregate as pandas DataFrames.
    """
    if _reimported():  # a worker re-running an unguarded script: leave quietly, the parent says why
        raise SystemExit(REIMPORT_EXIT)
    if not isinstance(scenario, str | os.PathLike):
        raise ParameterTypeError(f"scenario ({scenario!r}) must be a bundled scenario name or a path to a TOML file")
    source = str(scenario)
    grid_map = _grid(grid)
    if "seed" in grid_map:
        if seeds is not None:
            raise ConfigError("grid seed and seeds both choose the seeds; give one of them")
        seed_list = _seed_list("grid seed", grid_map.pop("seed"))
    else:
        seed_list = _seed_list("seeds", 1 if seeds is None else seeds)
    fixed = [overrides] if isinstance(overrides, str) else list(overrides)
    for o in fixed:
        if not isinstance(o, str):
            raise ParameterTypeError(f"overrides ({o!r}) must be 'KEY=VALUE' strings")
        key = o.partition("=")[0].strip()
        if key == "seed" or key in grid_map:
            raise ConfigError(f"overrides {key}: " + ("each run's seed comes from seeds" if key == "seed" else
                                                       "it is also a grid key"))
    if workers is not None and dask is not None:
        raise ConfigError("give workers or dask, not both")
    if workers is not None:
        integer("workers", workers, minimum=1)
    if dask is not None and (not isinstance(dask, str) or not dask.strip()):
        raise ConfigError(f"dask ({dask!r}) must be a scheduler address, e.g. tcp://host:8786")
    job = _Job(source, fixed, plan(source, grid_map, seed_list, fixed), list(grid_map),
               _request(source, grid_map, seed_list, fixed))
    with stopping_on_signals((signal.SIGINT,), only_default=True):  # tells Ctrl-C from a run's failure
        return _sweep(job, out, resume, workers, dask, progress)


@dataclass(frozen=True)
class _Job:
    """A checked sweep request: what to run and what it is recorded as."""

    source: str
    fixed: list[str]
    runs: list[Run]
    keys: list[str]
    request: dict[str, Any]


def _sweep(job: _Job, out: str | Path | None, resume: bool, workers: int | None, dask: str | None,
           progress: bool | None) -> SweepResult:
    """:func:`sweep` once its arguments are checked: open the folder (resume: check it), then run."""
    held: Held | None = None
    done_rows: list[dict] = []
    notes: list[str] = []
    if out is not None:
        folder = folder_path("out", out)
        held = hold("out", folder)
        if held is None:
            raise OutputError(f"out {str(folder)!r} is being written by another sweep")
    try:
        if held is not None:
            names = entries(held.path)
            if names and not resume:
                raise ConfigError(f"out {str(held.path)!r} is not empty; pass resume=True to continue that sweep")
            if names:
                _differs(held.path, job.request)
                done_rows, notes = _read_rows(held.path, job.runs)
        return _execute(job, held, done_rows, notes, workers, dask, progress)
    finally:
        if held is not None:
            held.release()


def _execute(job: _Job, held: Held | None, done_rows: list[dict], notes: list[str], workers: int | None,
             dask: str | None, progress: bool | None) -> SweepResult:
    """Connect, write the manifest, run what is left, and write the tables."""
    import pandas as pd

    done = {r["run_id"] for r in done_rows}
    todo = [r for r in job.runs if r.run_id not in done]
    n_workers = workers or os.cpu_count() or 1
    cluster = DaskWorkers(dask) if dask is not None else None  # connected before anything is written
    folder = held.path if held else None
    meta = {"request": job.request, "request_sha256": _digest(job.request), "runs": len(job.runs)}
    results = list(done_rows)
    interrupted = False
    bar = _bar(len(job.runs), len(done), progress)
    try:
        args = (job.source, job.fixed)
        if cluster is not None:
            stream = cluster.run(run_one, args, todo)
        elif n_workers <= 1 or len(todo) <= 1:
            stream = _serial(run_one, args, todo)
        else:
            stream = LocalWorkers(min(n_workers, len(todo))).run(run_one, args, todo)
        sink = None
        if folder is not None:
            with deferred_signals():
                _manifest(folder, meta, results, finished=False, interrupted=False)
                sink = _open_rows(folder, done_rows)
        try:
            for run, out in stream:
                if isinstance(out, Lost) and out.why == f"exit code {REIMPORT_EXIT}":
                    raise GmtMpcError(GUARD_HINT)
                rows = run.failed(f"{LOST} ({out.why}) while running this run") if isinstance(out, Lost) else out
                if sink is not None:
                    _append(sink, rows)
                results += rows
                if bar is not None:
                    bar.update(1)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            stream.close()
            if sink is not None:
                sink.close()
    finally:
        if bar is not None:
            bar.close()
        if cluster is not None:
            cluster.close()
    try:  # the tables: a signal now waits until they are whole
        with deferred_signals():
            frame = pd.DataFrame(results)
            if len(frame):
                frame = frame.sort_values(["point", "seed", "vehicle"], na_position="first", kind="stable")
                frame = frame.reset_index(drop=True)
            agg, diff = aggregate(frame, job.keys), differences(frame, job.keys)
            if folder is not None:
                notes += _write(folder, frame, agg, diff, job.keys)
                _manifest(folder, meta, results, finished=not interrupted, interrupted=interrupted)
    except KeyboardInterrupt:
        interrupted = True
    return SweepResult(frame, agg, folder, interrupted, len(done), notes, diff)


def _append(sink: Any, rows: list[dict]) -> None:
    """Append one run's rows in one write; a failure is an OutputError (the runs before it are kept)."""
    try:
        sink.write("".join(_line(r) for r in rows))
        sink.flush()
    except OSError as exc:
        raise OutputError(f"cannot append to {sink.name!r}: {exc.strerror or exc}; the runs before are kept "
                          "(resume continues)") from None


def _manifest(folder: Path, meta: dict[str, Any], results: list[dict], finished: bool, interrupted: bool) -> None:
    """sweep.json: the request, its hash, and how far the sweep got."""
    body = {**meta, "completed_runs": len({r["run_id"] for r in results}), "finished": finished,
            "interrupted": interrupted}
    write_text(folder / MANIFEST, json.dumps(body, indent=2, allow_nan=False, default=str) + "\n")


def _json_default(value: Any) -> Any:
    if isinstance(value, np.integer | np.floating):
        return value.item()
    raise TypeError(f"not JSON serialisable: {value!r}")


def _bar(total: int, initial: int, progress: bool | None) -> Any:
    if progress is None:
        progress = sys.stderr.isatty()
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc="sweep", unit=" runs", file=sys.stderr)


def _write(folder: Path, rows: Any, agg: Any, diff: Any, keys: Sequence[str]) -> list[str]:
    """The tables and figures of a sweep folder; returns a note when there are more than two keys (no map)."""
    write_text(folder / "rows.csv", rows.to_csv(index=False))
    write_text(folder / "aggregate.csv", agg.to_csv(index=False))
    write_text(folder / "differences.csv", diff.to_csv(index=False))
    write_text(folder / "rows.json", rows.to_json(orient="records", indent=1))
    body = {"confidence": CONFIDENCE, "intervals": METHODS, "keys": list(keys),
            "vehicles": json.loads(agg.to_json(orient="records")),
            "differences": json.loads(diff.to_json(orient="records"))}
    write_text(folder / "aggregate.json", json.dumps(body, indent=1, allow_nan=False) + "\n")
    if not len(agg) or not keys:
        return []
    _png(folder / "retention.png", "retention", agg, keys)  # one key: this line plot is the whole picture
    if len(keys) > 2:
        return [f"no robustness map ({MAP}): it needs exactly two grid keys, this sweep has {len(keys)}; "
                "retention.png plots the retention against the first"]
    if len(keys) == 2:
        _png(folder / MAP, "robustness_map", agg, diff, keys)
    return []


#: The heatmap of a two-key sweep.
MAP = "robustness.png"


def _png(path: Path, figure: str, *args: Any) -> None:
    """``gmt_mpc.plots.<figure>(*args)`` saved as a PNG (atomically)."""
    import matplotlib.pyplot as plt

    from . import plots

    fig = getattr(plots, figure)(*args)
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    atomic_write(path, lambda p: fig.savefig(p, dpi=110, format="png", bbox_inches="tight"))
    plt.close(fig)


__all__ = ["METRICS", "WALL_FIELDS", "SweepResult", "aggregate", "differences", "parse_grid", "plan", "read_plan",
           "run_one", "sweep"]
