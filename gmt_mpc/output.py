"""Writing results: atomic files, in folders that one writer holds at a time.

What this module promises (docs/reliability.md lists each promise with its test):

- a file appears whole or not at all: it is written to a hidden temporary file beside it (``.<name>.part-*``),
  then renamed over the name; a symbolic link at the name is replaced, never written through;
- a folder is held by one writer: an exclusive lock (``flock``) on the folder itself, which the kernel
  releases when the process ends, however it ends (``kill -9`` included);
- ``summary.json`` is written last and lists exactly the files of the result beside it;
- a write that fails is one :class:`~gmt_mpc.errors.OutputError` naming the file, the reason and what was
  kept; a signal (Ctrl-C, SIGTERM, SIGHUP) that arrives while ``summary.json`` is written waits until it is.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

try:
    import fcntl
except ImportError:  # Windows: folders are not locked (docs/reliability.md)
    fcntl = None  # type: ignore[assignment]

from . import config
from .errors import OutputError, ParameterError, ParameterTypeError
from .metrics import summarise
from .models.quadrotor import STATE_NAMES, X, Y, Z
from .qp.problem import QPStatus
from .sim.record import CONTROL_COLUMNS, GUIDANCE_COLUMNS, STATUS_COLUMN, SimResult
from .stops import deferred_signals, stopped_by_signal

STATE = STATE_NAMES
#: The files of a run besides its figures (``*.png``), in the order they are written; summary.json is last.
DATA_FILES = ("scenario.toml", "timeseries.csv", "timeseries.npz")
SUMMARY = "summary.json"
#: What in a run's files measures the machine, not the run: everything else is bit-identical between two
#: runs of the same scenario and seed, as long as no QP call missed its deadline (``qp_deadline_misses``
#: is 0; a late call's answer is replaced, so its outcome depends on the machine's load).
#: Summary fields as dotted paths (``*``: each vehicle); log columns.
WALL_TIME_SUMMARY = ("sim_wall_s", "realtime_factor", "vehicles.*.qp_solve_us")
WALL_TIME_COLUMNS = ("qp_us",)  #: a guidance-log column: in timeseries.csv as ``<vehicle>.qp_us``
_PART = ".part-"  # marks the temporary files of atomic writes


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` on a temporary file next to ``path``, then rename it over ``path``.

    Raises
    ------
    OutputError
        The file could not be written (read-only file system, disk full, no folder); nothing is left
        behind and an older ``path`` is unchanged.
    """
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}{_PART}", suffix=path.suffix, dir=path.parent)
        os.close(fd)
        write(Path(tmp))
        os.chmod(tmp, 0o644)  # mkstemp makes it private; results are ordinary files
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError(f"cannot write {str(path)!r}: {_reason(exc)}") from None
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


def write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON, atomically."""
    write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


def folder_path(param: str, out: str | Path) -> Path:
    """``out`` as a folder path, refused (ParameterError) when it names no folder of its own (``''``, ``.``,
    ``..``, ``/``)."""
    if not isinstance(out, str | os.PathLike):
        raise ParameterTypeError(f"{param} ({out!r}) must be a path")
    path = Path(out)
    if str(out) == "" or path.name in ("", "..") or "\0" in str(out):
        raise ParameterError(f"{param} ({str(out)!r}) must name a folder of its own, e.g. runs/x "
                          "(not '', '.', '..' or '/')")
    return path


def output_file(param: str, out: str | Path, suffix: str | None = None) -> Path:
    """``out`` as a file to write: not a folder, in a folder that can be made; ``suffix`` forced if given."""
    path = Path(out)
    if str(out) == "" or path.name in ("", ".", ".."):
        raise ParameterError(f"{param} ({str(out)!r}) must name a file")
    if suffix is not None and path.suffix.lower() != suffix:
        raise ParameterError(f"{param} ({str(out)!r}) must end in {suffix}")
    if path.is_dir():
        raise OutputError(f"{param} ({str(out)!r}) is a folder; give a file name")
    make_folder(param, path.parent)
    return path


def make_folder(param: str, path: Path) -> bool:
    """Create folder ``path`` (and its parents); True if it was created. One-line OutputError otherwise."""
    try:  # Python 3.11's is_dir raises for a name the file system refuses (too long), where 3.12's says False
        if path.is_dir():
            return False
        exists, link = path.exists(), path.is_symlink()
    except OSError as exc:
        raise OutputError(f"{param} {str(path)!r} cannot be used: {_reason(exc)}") from None
    if link or exists:
        what = "a dangling symbolic link" if link and not exists else "not a folder"
        raise OutputError(f"{param} {str(path)!r} exists and is {what}")
    try:
        path.mkdir(parents=True)
    except FileExistsError:  # made meanwhile by someone else, or a file on the way
        if not path.is_dir():
            raise OutputError(f"{param} {str(path)!r}: a part of the path is not a folder") from None
        return False
    except NotADirectoryError:
        raise OutputError(f"{param} {str(path)!r}: a part of the path is not a folder") from None
    except OSError as exc:
        raise OutputError(f"{param} {str(path)!r} cannot be created: {_reason(exc)}") from None
    return True


@dataclass
class Held:
    """A folder held by this process (an exclusive lock on it) until :meth:`release`."""

    path: Path
    created: bool
    note: str | None = None
    fd: int | None = None

    def release(self) -> None:
        """Drop the lock; remove the folder if this process created it and left it empty."""
        if self.fd is not None:
            os.close(self.fd)  # closing the descriptor drops the flock
            self.fd = None
        if self.created:
            with contextlib.suppress(OSError):
                self.path.rmdir()  # only succeeds when empty

    def __enter__(self) -> Held:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def hold(param: str, path: Path) -> Held | None:
    """Create and lock folder ``path``; None if another process holds it. It must be writable."""
    created = make_folder(param, path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError as exc:
        raise OutputError(f"{param} {str(path)!r} cannot be opened: {_reason(exc)}") from None
    try:
        if fcntl is not None:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            return None
        raise OutputError(f"{param} {str(path)!r} cannot be locked: {_reason(exc)}") from None
    held = Held(path, created, fd=fd)
    try:
        with tempfile.TemporaryFile(dir=path, prefix=f".probe{_PART}"):
            pass
    except BaseException as exc:  # Ctrl-C during the probe included: the lock is not kept
        held.release()
        if isinstance(exc, OSError):
            raise OutputError(f"{param} {str(path)!r} is not writable: {_reason(exc)}") from None
        raise
    return held


def entries(folder: Path) -> list[str]:
    """The names in ``folder``, without the temporary files an interrupted atomic write left behind."""
    return [e for e in os.listdir(folder) if not (e.startswith(".") and _PART in e)]


def is_run_file(name: str) -> bool:
    """Whether a file name is one a run writes (or the temporary file of an interrupted write)."""
    return name in (*DATA_FILES, SUMMARY) or name.endswith(".png") or (name.startswith(".") and _PART in name)


def run_folder(out: str | Path | None, scenario: config.Scenario, force: bool = False) -> Held:
    """Claim the folder a run writes into, before it runs; release it when done (``with`` works too).

    The default is ``runs/<scenario>-seed<seed>``. A folder another run holds, or a non-empty one without
    ``force``, is not used: the next free ``<name>-2``, ``<name>-3`` ... is taken, and ``note`` says so.
    With ``force`` the previous result is deleted first (``summary.json`` first), and a folder holding
    anything a run does not write is refused.
    """
    base = folder_path("out", out) if out is not None else Path("runs") / f"{scenario.name}-seed{scenario.seed}"
    i = 1
    while True:
        cand = base if i == 1 else base.with_name(f"{base.name}-{i}")
        held = hold("out", cand)
        if held is None and force and i == 1:
            raise OutputError(f"out {str(base)!r} is being written by another run; force cannot take it over")
        if held is not None:
            try:
                if not entries(cand) or force:
                    if os.listdir(cand):
                        _clear(held.path, os.listdir(cand))
                    if i > 1:
                        held.note = f"{base} exists; writing to {cand} instead (pass force=True to overwrite)"
                    return held
            except BaseException:  # an error, or Ctrl-C while force deletes: the lock is not kept
                held.release()
                raise
            held.release()
        i += 1


def _clear(folder: Path, entries: list[str]) -> None:
    """Delete a previous result from a held folder: summary.json first, so it never describes a mix."""
    foreign = sorted(e for e in entries if not is_run_file(e) or not (folder / e).is_file())
    if foreign:
        raise OutputError(f"out {str(folder)!r} holds {foreign[0]!r}, which is not a run's file; force only "
                          "overwrites a run folder")
    for name in sorted(entries, key=lambda e: e != SUMMARY):
        try:
            (folder / name).unlink()
        except OSError as exc:
            raise OutputError(f"out {str(folder)!r}: {name!r} could not be deleted: {_reason(exc)}") from None


def check_space(param: str, folder: Path, need: float) -> None:
    """Refuse (OutputError) when ``folder``'s file system has less than ``need`` bytes free."""
    free = shutil.disk_usage(folder).free
    if need > free:
        raise OutputError(f"{param} {str(folder)!r} has {free / 2**20:.0f} MB free; the results need about "
                          f"{need / 2**20:.0f} MB")


#: Guidance steps per block of ``timeseries.csv``: the table is never built at full length.
CSV_BLOCK = 4096


def guidance_table(result: SimResult, start: int = 0, stop: int | None = None) -> tuple[list[str], np.ndarray]:
    """The guidance-rate time series of guidance steps ``start .. stop - 1`` (default: all): target, then per
    vehicle its state at the guidance instants, the guidance log, and whether the target was in view."""
    n = result.scenario.rates.steps_per_guidance
    idx = np.arange(0, result.steps, n)[start:stop]
    cols = ["t", "target_x", "target_y", "target_z"]
    parts = [result.exo.t_at(idx)[:, None], result.exo.target_at(idx)[:, [X, Y, Z]]]
    for name, log in result.vehicles.items():
        cols += [f"{name}.{s}" for s in STATE] + [f"{name}.{c}" for c in GUIDANCE_COLUMNS[1:]]
        cols.append(f"{name}.in_view")
        # the control-rate log may be kept at a lower rate (log_rate_hz): a streamed run reads its file
        rows = result.control_at(name, idx)
        state = rows[:, [CONTROL_COLUMNS.index(s) for s in STATE]]
        parts += [state, log.guidance_rows(start, start + idx.size)[:, 1:],
                  rows[:, CONTROL_COLUMNS.index("in_view"), None]]
    return cols, np.hstack(parts)


#: A ``nan`` field of a CSV line (written empty, as pandas writes a missing value).
_NAN_FIELD = re.compile(r"(?<![^,\n])nan(?![^,\n])")


def write_csv(result: SimResult, path: Path, block: int | None = None) -> None:
    """``timeseries.csv`` written ``block`` (default :data:`CSV_BLOCK`) guidance steps at a time (memory does
    not grow with the run); numbers as ``%.10g``, NaN as an empty field, QP outcomes as their status
    strings. Called through :func:`atomic_write`: whole or not at all."""
    block = block or CSV_BLOCK
    steps = -(-result.steps // result.scenario.rates.steps_per_guidance)
    names = [s.value for s in QPStatus]  # code = index
    with open(path, "w", encoding="utf-8", newline="") as fh:
        for start in range(0, max(steps, 1), block):
            cols, table = guidance_table(result, start, min(start + block, steps))
            status = [i for i, col in enumerate(cols) if col.rpartition(".")[2] in STATUS_COLUMN.values()]
            if start == 0:
                fh.write(",".join(cols) + "\n")
            line = ",".join("%s" if i in status else "%.10g" for i in range(len(cols))) + "\n"
            rows = table.tolist()
            for row in rows:  # QP outcomes as their status strings, not codes
                for i in status:
                    row[i] = names[int(row[i])]
            fh.write(_NAN_FIELD.sub("", "".join(line % tuple(row) for row in rows)))


def write_run(result: SimResult, folder: Path, plots: bool = True) -> dict[str, Any]:
    """Write the time series, the resolved scenario, (optionally) the figures, and the summary last.

    Files: ``scenario.toml``, ``timeseries.csv`` (guidance rate), ``timeseries.npz`` (everything at the
    control and guidance rates), ``fig*.png``, and ``summary.json``, whose ``files`` lists those written.
    Ctrl-C (or SIGTERM, SIGHUP) while they are written stops the writing, writes the summary of what is
    there (with a note), and raises KeyboardInterrupt. A failed write still writes the summary when it can,
    then raises one :class:`~gmt_mpc.errors.OutputError` that says what was kept.
    """
    written: list[str] = []

    def put(name: str, write: Callable[[Path], None]) -> None:
        atomic_write(folder / name, write)
        written.append(name)

    interrupted, failure, notes = False, None, []
    try:
        put("scenario.toml", lambda p: p.write_text(config.dumps(result.scenario), encoding="utf-8"))
        put("timeseries.csv", lambda p: write_csv(result, p))
        names = np.array([s.value for s in QPStatus])  # code = index
        arrays: dict[str, np.ndarray] = {"t": result.t, "target": result.target,
                                         "control_rows": np.array(CONTROL_COLUMNS),
                                         "guidance_columns": np.array(GUIDANCE_COLUMNS), "qp_status_names": names}
        for name, log in result.vehicles.items():
            arrays[f"{name}.control"] = log.control
            if "guidance" not in log.files:  # a streamed run's is its file, guidance.<vehicle>.npy
                arrays[f"{name}.guidance"] = log.guidance
        put("timeseries.npz", lambda p: np.savez(p, **arrays))  # float logs barely compress
        if plots:
            from .plots import save_figures

            save_figures(result, folder, lambda path, write: put(path.name, write))
    except OutputError as exc:
        failure = str(exc)
        notes.append(f"{failure}; files lists what was written")
    except BaseException as exc:
        if not stopped_by_signal(exc):
            raise
        interrupted = True
        notes.append("interrupted while writing the results; files lists what was written")
    with deferred_signals():  # the summary is written whatever arrives now
        summary = summarise(result)
        summary["interrupted"] = summary["interrupted"] or interrupted  # the run's files are partial either way
        summary["notes"] += notes
        summary["files"] = [*written, *(p.name for p in result.streamed.values())]
        try:
            put(SUMMARY, lambda p: p.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n",
                                                encoding="utf-8"))
        except OutputError as exc:
            failure = failure or str(exc)
    if failure:
        raise OutputError(f"{failure}; kept in {str(folder)!r}: {', '.join(written) or 'nothing'}")
    if interrupted:
        raise KeyboardInterrupt
    return summary
