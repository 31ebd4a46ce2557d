"""Writing a run's results: atomic files in a run folder that is never overwritten silently."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from . import config
from .errors import GmtMpcError
from .metrics import summarise
from .models.quadrotor import STATE_NAMES, X, Y, Z
from .sim.record import CONTROL_COLUMNS, GUIDANCE_COLUMNS, SimResult

STATE = STATE_NAMES


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` on a temporary file next to ``path``, then rename it over ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o644)  # mkstemp makes it private; results are ordinary files
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON, atomically."""
    write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


def run_folder(out: str | Path | None, scenario: config.Scenario, force: bool = False) -> tuple[Path, str | None]:
    """The folder to write into, and a note when it is not the one asked for.

    The default is ``runs/<scenario>-seed<seed>``. An existing, non-empty folder is reused only with
    ``force``; otherwise the next free ``<name>-2``, ``<name>-3`` ... is taken.
    """
    base = Path(out) if out is not None else Path("runs") / f"{scenario.name}-seed{scenario.seed}"
    if base.exists() and not base.is_dir():
        raise GmtMpcError(f"out {str(base)!r} exists and is not a folder")
    if force or not base.exists() or not any(base.iterdir()):
        return base, None
    i = 2
    while (cand := base.with_name(f"{base.name}-{i}")).exists():
        i += 1
    return cand, f"{base} exists; writing to {cand} instead (pass force=True to overwrite)"


def guidance_table(result: SimResult) -> tuple[list[str], np.ndarray]:
    """The guidance-rate time series: target, then per vehicle its state at the guidance instants,
    the guidance log, and whether the target was in view."""
    n = result.scenario.rates.steps_per_guidance
    idx = np.arange(0, result.steps, n)
    cols = ["t", "target_x", "target_y", "target_z"]
    parts = [result.exo.t[idx][:, None], result.exo.target_at(idx)[:, [X, Y, Z]]]
    rows = result.logged(idx)  # the control-rate log may be kept at a lower rate (log_rate_hz)
    for name, log in result.vehicles.items():
        cols += [f"{name}.{s}" for s in STATE] + [f"{name}.{c}" for c in GUIDANCE_COLUMNS[1:]]
        cols.append(f"{name}.in_view")
        state = np.column_stack([log.control_column(s)[rows] for s in STATE])
        parts += [state, log.guidance[: idx.size, 1:], log.control_column("in_view")[rows][:, None]]
    return cols, np.hstack(parts)


def write_run(result: SimResult, folder: Path, plots: bool = True) -> dict[str, Any]:
    """Write the time series, the summary, the resolved scenario and (optionally) the figures.

    Files: ``timeseries.csv`` (guidance rate), ``timeseries.npz`` (everything at the control and guidance
    rates), ``summary.json``, ``scenario.toml``, and ``fig*.png``. Each file is written atomically; the
    summary is written last, so a folder with a summary is complete.
    """
    folder.mkdir(parents=True, exist_ok=True)
    write_text(folder / "scenario.toml", config.dumps(result.scenario))
    cols, table = guidance_table(result)
    header = ",".join(cols)
    atomic_write(folder / "timeseries.csv",
            lambda p: np.savetxt(p, table, delimiter=",", header=header, comments="", fmt="%.10g"))
    arrays: dict[str, np.ndarray] = {"t": result.t, "target": result.target,
                                     "control_rows": np.array(CONTROL_COLUMNS),
                                     "guidance_columns": np.array(GUIDANCE_COLUMNS)}
    for name, log in result.vehicles.items():
        arrays[f"{name}.control"] = log.control
        arrays[f"{name}.guidance"] = log.guidance
    atomic_write(folder / "timeseries.npz", lambda p: np.savez(p, **arrays))  # float logs barely compress
    summary = summarise(result)
    summary["files"] = ["scenario.toml", "timeseries.csv", "timeseries.npz",
                        *(p.name for p in result.streamed.values())]
    if plots:
        from .plots import save_figures

        summary["files"] += save_figures(result, folder, atomic_write)
    write_json(folder / "summary.json", summary)
    return summary
