"""The run record: the named columns of the logs, and :class:`SimResult`.

Every other module reads a log by column name (:meth:`VehicleLog.guidance_column`,
:meth:`VehicleLog.control_column`), never by position. The control-rate log holds the state (named as
:data:`~gmt_mpc.models.quadrotor.STATE_NAMES`), the commands, the camera check and the attitude
references; the guidance-rate log holds what each guidance step computed. QP outcomes are stored as
:attr:`QPStatus.code <gmt_mpc.qp.problem.QPStatus.code>`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from ..config import Scenario
from ..errors import ParameterError
from ..models.quadrotor import STATE_NAMES
from ..qp.problem import QPStatus
from ..stops import deferred_signals
from .exogenous import Exogenous

#: Rows of the per-control-step log: state, commanded voltages (before clipping to [0, 1]), saturation
#: flag, camera, filtered attitude references.
CONTROL_COLUMNS = (*STATE_NAMES, "v1", "v2", "v3", "v4", "saturated", "in_view", "c_x", "c_y",
                   "phi_r", "theta_r", "psi_r")

#: The translational loops, in the order of their columns.
LOOPS = ("z", "x", "y")

#: Columns of the per-guidance-step log of each vehicle. Errors are the measured ones (eq. 9);
#: ``fallback`` flags a QP call of the altitude loop; ``qp_status_<loop>`` are QPStatus codes
#: (NONE when the closed form met every bound); ``qp_us`` is the altitude QP's backend time;
#: ``u_min_<loop>``/``u_max_<loop>`` are the loop's input bounds (m/s^2; NaN when it has none).
#: ``nlp_us``, ``nlp_iter`` and ``nlp_status`` (:class:`gmt_mpc.nmpc.solver.Outcome` codes) are the
#: ``nmpc-fov`` vehicle's NLP solve (0, 0 and -1, "no NLP", for the other vehicles).
GUIDANCE_COLUMNS = ("t", "gamma", "lambda", "e_x", "e_y", "e_z", "de_x", "de_y", "de_z", "z_hat", "z_r_law",
                    "z_r", "z_0", "fallback", "qp_status", "slack", "qp_us", "a_x", "a_y", "a_z", "held",
                    "qp_status_x", "qp_status_y", "u_min_z", "u_max_z", "u_min_x", "u_max_x", "u_min_y",
                    "u_max_y", "nlp_us", "nlp_iter", "nlp_status")
_G_INDEX = {name: i for i, name in enumerate(GUIDANCE_COLUMNS)}
_C_INDEX = {name: i for i, name in enumerate(CONTROL_COLUMNS)}

#: The guidance-column of each loop's QP outcome.
STATUS_COLUMN = {"z": "qp_status", "x": "qp_status_x", "y": "qp_status_y"}


def guidance_row(row: np.ndarray, **values: float) -> None:
    """Fill one guidance-log ``row`` from named values (every column must be given)."""
    row[:] = [values[name] for name in GUIDANCE_COLUMNS]


def status_code(status: QPStatus) -> float:
    """The number stored in the log for a QP outcome."""
    return float(status.code)


@dataclass
class VehicleLog:
    """The logs of one vehicle: control rate (CONTROL_COLUMNS) and guidance rate (GUIDANCE_COLUMNS).

    A streamed run's guidance log is its file (``files["guidance"]``, mapped read-only as ``guidance``):
    :meth:`guidance_column` and :meth:`guidance_rows` read it in blocks, so memory holds only what they
    return. ``files["control"]`` is the full-rate control log of a streamed run.
    """

    control: np.ndarray
    guidance: np.ndarray
    files: dict[str, Path] = field(default_factory=dict)

    def guidance_column(self, name: str) -> np.ndarray:
        """One guidance-rate column by name."""
        i = _G_INDEX[name]
        if "guidance" not in self.files:
            return self.guidance[:, i]
        out = np.empty(self.guidance.shape[0])
        for start, rows in read_blocks(self.files["guidance"], 0, out.size):
            out[start:start + rows.shape[0]] = rows[:, i]
        return out

    def guidance_rows(self, start: int, stop: int) -> np.ndarray:
        """Guidance steps ``start .. stop - 1`` of the guidance-rate log (a copy when it is streamed); a negative
        ``start`` is refused (a streamed read would seek into the file's header)."""
        if start < 0:
            raise ParameterError(f"guidance_rows: start ({start}) must be >= 0 (a guidance step)")
        if "guidance" not in self.files:
            return self.guidance[start:stop]
        return read_rows(self.files["guidance"], start, stop)

    def control_column(self, name: str) -> np.ndarray:
        """One control-rate column by name (a state name such as ``"z"``, or ``"v1"``, ``"in_view"``...)."""
        return self.control[:, _C_INDEX[name]]

    def qp_outcomes(self, loop: str) -> dict[QPStatus, int]:
        """How many guidance steps of ``loop`` ("z", "x", "y") had each QP outcome."""
        codes = self.guidance_column(STATUS_COLUMN[loop])
        known = codes[(codes >= 0) & (codes < len(QPStatus))].astype(np.intp)  # codes are whole numbers
        counts = np.bincount(known, minlength=len(QPStatus)).tolist()
        return {s: counts[s.code] for s in QPStatus}


#: Rows per read of a streamed log (:func:`read_blocks`).
READ_ROWS = 8192


def _data_start(f: BinaryIO) -> tuple[int, int]:
    """``(rows, columns)`` of an open 2-D float64 ``.npy`` file, left at the start of its data."""
    major, _ = np.lib.format.read_magic(f)
    read = np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
    shape, fortran, dtype = read(f)
    if len(shape) != 2 or fortran or dtype != np.dtype("<f8"):
        raise ParameterError(f"{getattr(f, 'name', 'log')!r}: a streamed log must be a C-ordered 2-D float64 array "
                             f"(got shape {shape}, dtype {dtype})")
    return shape[0], shape[1]


def read_blocks(path: Path, start: int, stop: int, rows: int = READ_ROWS) -> Any:
    """Rows ``start .. stop - 1`` of a streamed ``.npy`` log, read (not mapped) ``rows`` at a time:
    yields ``(offset from start, block)``."""
    with open(path, "rb") as f:
        total, cols = _data_start(f)
        stop = min(stop, total)
        f.seek(start * cols * 8, 1)
        for a in range(start, stop, rows):
            b = min(a + rows, stop)
            yield a - start, np.fromfile(f, dtype="<f8", count=(b - a) * cols).reshape(b - a, cols)


def _mapped(path: Path) -> np.ndarray:
    """A streamed log mapped read-only (pages are read when touched), or read when it has no rows."""
    with open(path, "rb") as f:
        rows, cols = _data_start(f)
    return np.load(path, mmap_mode="r") if rows else np.empty((0, cols))


def read_rows(path: Path, start: int, stop: int) -> np.ndarray:
    """Rows ``start .. stop - 1`` of a streamed ``.npy`` log, read (not mapped)."""
    blocks = [b for _, b in read_blocks(path, start, stop, max(stop - start, 1))]
    if blocks:
        return blocks[0]
    with open(path, "rb") as f:
        return np.empty((0, _data_start(f)[1]))


@dataclass
class SimResult:
    """A closed-loop run. Logs are truncated to what was computed."""

    scenario: Scenario
    exo: Exogenous
    vehicles: dict[str, VehicleLog]
    steps: int  #: control steps computed
    sim_wall_s: float
    diverged_at_s: float | None = None
    diverged_vehicle: str | None = None
    interrupted: bool = False
    notes: list[str] = field(default_factory=list)
    #: per vehicle, the parameter x = [e_z state, lower(, u_min, u_max)] of every altitude QP call
    qp_calls: dict[str, np.ndarray] = field(default_factory=dict)
    engine: str = "python"  #: the engine that ran it (:data:`gmt_mpc.sim.loop.ENGINES`)
    #: the control-rate log keeps every ``log_stride``-th control step (1: all of them)
    log_stride: int = 1
    #: the full-rate logs streamed to disk, by name (``control.<vehicle>``, ``guidance.<vehicle>``)
    streamed: dict[str, Path] = field(default_factory=dict)
    #: loop-steps whose QP the compiled graph could not settle, solved in Python (0 for other engines)
    python_qp_steps: int = 0
    #: the compiled engine's graph ran as compiled C (False: uncompiled, or a Python engine)
    compiled_c: bool = False

    @property
    def t(self) -> np.ndarray:
        """Control-step times of the logged steps (every ``log_stride``-th), s."""
        return self.exo.t_at(np.arange(0, self.steps, self.log_stride))

    @property
    def target(self) -> np.ndarray:
        """The true target state ``[z, dz, x, dx, y, dy]`` at the logged control steps."""
        return self.exo.target_at(np.arange(0, self.steps, self.log_stride))

    def logged(self, steps: np.ndarray) -> np.ndarray:
        """The rows of the control-rate log that hold control steps ``steps`` (each a logged one)."""
        steps = np.asarray(steps, dtype=int)
        if np.any(steps % self.log_stride):
            raise ParameterError(f"log_rate_hz: the control-rate log keeps every {self.log_stride}th step, not "
                                 "every guidance step; choose a log rate that is a multiple of rates.guidance_hz")
        return steps // self.log_stride

    def control_at(self, vehicle: str, steps: np.ndarray) -> np.ndarray:
        """``vehicle``'s control-rate rows at control steps ``steps`` (increasing): from the kept log, or,
        for steps it does not keep, read from the streamed full-rate file."""
        log = self.vehicles[vehicle]
        steps = np.asarray(steps, dtype=int)
        if "control" not in log.files or not np.any(steps % self.log_stride) or not steps.size:
            return log.control[self.logged(steps)]
        return read_rows(log.files["control"], int(steps[0]), int(steps[-1]) + 1)[steps - steps[0]]

    def guidance_frame(self, vehicle: str = "proposed") -> Any:
        """One vehicle's guidance-rate log as a pandas DataFrame (columns: GUIDANCE_COLUMNS)."""
        import pandas as pd

        log = self.vehicles[vehicle]
        return pd.DataFrame(log.guidance_rows(0, log.guidance.shape[0]), columns=list(GUIDANCE_COLUMNS))

    def control_frame(self, vehicle: str = "proposed") -> Any:
        """One vehicle's control-rate log as a DataFrame: time, then CONTROL_COLUMNS."""
        import pandas as pd

        frame = pd.DataFrame(self.vehicles[vehicle].control, columns=list(CONTROL_COLUMNS))
        frame.insert(0, "t", self.t)
        return frame


#: Bytes of a streamed file's header (fixed, so that it can be rewritten in place).
_HEADER = 128


class ChunkedNpy:
    """A ``.npy`` file of float64 rows written in chunks, a valid file after every chunk.

    The rows are written first and the header (which holds the row count) after, so an interruption at
    any point leaves a file that ``numpy.load`` reads: every row of the chunks completed.
    """

    def __init__(self, path: Path, columns: int) -> None:
        self.path, self.columns, self.rows = Path(path), columns, 0
        self._f: BinaryIO = open(self.path, "wb")  # noqa: SIM115 (closed by close())
        self._header()

    def _header(self) -> None:
        head = repr({"descr": "<f8", "fortran_order": False, "shape": (self.rows, self.columns)})
        pad = _HEADER - 10 - len(head) - 1
        self._f.seek(0)
        self._f.write(b"\x93NUMPY\x01\x00" + (_HEADER - 10).to_bytes(2, "little") + (head + " " * pad + "\n").encode())
        self._f.seek(0, 2)

    def append(self, rows: np.ndarray) -> None:
        """Add ``rows`` (shape ``(k, columns)``) at the end."""
        if rows.size:
            self._f.write(np.ascontiguousarray(rows, dtype="<f8").tobytes())
            self.rows += rows.shape[0]
            self._f.flush()
            self._header()
            self._f.flush()

    def close(self) -> None:
        """Finish the file."""
        self._f.close()


class RunLogs:
    """The logs of a run as the engines write them.

    An engine writes period ``j``'s rows into :meth:`control` and :meth:`guidance` and says with
    :meth:`done` which periods are final. By default every row is kept in memory (one array for the whole
    run). With ``stride > 1`` or ``stream``, the engines write into a window of :data:`WINDOW` periods that
    is emptied as it fills: its final rows go to the streamed files (full rate) and, every ``stride``-th
    control step, to the in-memory log, so memory stays flat however long the run. A streamed run keeps no
    guidance rows in memory: its :class:`VehicleLog` reads them from the file.

    Parameters
    ----------
    names : list of str
        The vehicles.
    n, n_c, n_g : int
        Control steps per guidance period, control steps, guidance periods.
    stride : int
        Keep every ``stride``-th control-rate row in memory.
    stream : path, optional
        A folder: write ``control.<vehicle>.npy`` and ``guidance.<vehicle>.npy`` there, in chunks.
    slack : int
        Periods an engine may write past the last final one (a chunk of the compiled engine).
    """

    #: Periods in the window of a windowed log.
    WINDOW = 1024

    def __init__(self, names: list[str], n: int, n_c: int, n_g: int, stride: int = 1, stream: Path | None = None,
                 slack: int = 1) -> None:
        self.names, self.n, self.n_c, self.stride = names, n, n_c, stride
        nv, nc_, ng_ = len(names), len(CONTROL_COLUMNS), len(GUIDANCE_COLUMNS)
        self.windowed = stride > 1 or stream is not None
        self.window = (self.WINDOW if self.windowed else n_g) + slack
        self.c = np.empty((nv, self.window * n, nc_))
        self.g = np.empty((nv, self.window, ng_))
        self.base = self.final = 0  # first period in the window; periods final
        self.files: dict[str, ChunkedNpy] = {}
        if self.windowed:
            self.kept_c = np.empty((nv, -(-n_c // stride), nc_))
            self.kept_g = np.empty((nv, 0 if stream is not None else n_g, ng_))  # a streamed one is its file
            if stream is not None:
                Path(stream).mkdir(parents=True, exist_ok=True)
                for v in names:
                    self.files[f"control.{v}"] = ChunkedNpy(Path(stream) / f"control.{v}.npy", nc_)
                    self.files[f"guidance.{v}"] = ChunkedNpy(Path(stream) / f"guidance.{v}.npy", ng_)

    def _room(self, j: int, count: int) -> int:
        """The window's offset of period ``j``, after emptying the window if ``count`` periods do not fit."""
        if j + count > self.base + self.window:
            self._flush()
        if j < self.base or j + count > self.base + self.window:
            raise IndexError(f"periods {j}..{j + count - 1} are outside the log's window")
        return j - self.base

    def control(self, j: int, count: int) -> np.ndarray:
        """Where periods ``j .. j + count - 1`` write their control-rate rows: ``(vehicles, count n, columns)``."""
        a = self._room(j, count) * self.n
        return self.c[:, a:a + count * self.n]

    def guidance(self, j: int, count: int) -> np.ndarray:
        """Where periods ``j .. j + count - 1`` write their guidance rows: ``(vehicles, count, columns)``."""
        a = self._room(j, count)
        return self.g[:, a:a + count]

    def done(self, periods: int) -> None:
        """Periods before ``periods`` are final."""
        self.final = periods

    def _flush(self) -> None:
        """Move the final periods out of the window (to the files and the kept rows), whole: a signal (Ctrl-C)
        is held until it is done, so no vehicle's file gets a window the others lack and none gets one twice."""
        if not self.windowed or self.final == self.base:
            return
        with deferred_signals():
            k0, k1 = self.base * self.n, min(self.final * self.n, self.n_c)
            rows = self.c[:, : k1 - k0]
            first = -(-k0 // self.stride) * self.stride  # the first kept step at or after k0
            self.kept_c[:, first // self.stride:-(-k1 // self.stride)] = rows[:, first - k0::self.stride]
            m = self.final - self.base
            if not self.files:
                self.kept_g[:, self.base:self.final] = self.g[:, :m]
            for i, v in enumerate(self.names):
                if self.files:
                    self.files[f"control.{v}"].append(rows[i])
                    self.files[f"guidance.{v}"].append(self.g[i, :m])
            rest = self.window - m
            self.c[:, : rest * self.n] = self.c[:, m * self.n:].copy()
            self.g[:, :rest] = self.g[:, m:].copy()
            self.base = self.final

    def close(self) -> tuple[dict[str, VehicleLog], dict[str, Path]]:
        """The logs of the final periods, by vehicle, and the streamed files (finished)."""
        done = min(self.final * self.n, self.n_c)
        if self.windowed:
            self._flush()
            for f in self.files.values():
                f.close()
            c, g = self.kept_c[:, : -(-done // self.stride)], self.kept_g[:, : self.final]
        else:
            c, g = self.c[:, :done], self.g[:, : self.final]
        paths = {name: f.path for name, f in self.files.items()}
        if paths:
            return {v: VehicleLog(c[i], _mapped(paths[f"guidance.{v}"]),
                                  {k: paths[f"{k}.{v}"] for k in ("control", "guidance")})
                    for i, v in enumerate(self.names)}, paths
        return {v: VehicleLog(c[i], g[i]) for i, v in enumerate(self.names)}, paths
