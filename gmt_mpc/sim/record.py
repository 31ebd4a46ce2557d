"""The run record: the named columns of the logs, and :class:`SimResult`.

Every other module reads a log by column name (:meth:`VehicleLog.guidance_column`,
:meth:`VehicleLog.control_column`), never by position. The control-rate log holds the state (named as
:data:`~gmt_mpc.models.quadrotor.STATE_NAMES`), the commands, the camera check and the attitude
references; the guidance-rate log holds what each guidance step computed. QP outcomes are stored as
:attr:`QPStatus.code <gmt_mpc.qp.problem.QPStatus.code>`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..config import Scenario
from ..models.quadrotor import STATE_NAMES
from ..qp.problem import QPStatus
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
GUIDANCE_COLUMNS = ("t", "gamma", "lambda", "e_x", "e_y", "e_z", "de_x", "de_y", "de_z", "z_hat", "z_r_law",
                    "z_r", "z_0", "fallback", "qp_status", "slack", "qp_us", "a_x", "a_y", "a_z", "held",
                    "qp_status_x", "qp_status_y", "u_min_z", "u_max_z", "u_min_x", "u_max_x", "u_min_y",
                    "u_max_y")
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
    """The logs of one vehicle: control rate (CONTROL_COLUMNS) and guidance rate (GUIDANCE_COLUMNS)."""

    control: np.ndarray
    guidance: np.ndarray

    def guidance_column(self, name: str) -> np.ndarray:
        """One guidance-rate column by name."""
        return self.guidance[:, _G_INDEX[name]]

    def control_column(self, name: str) -> np.ndarray:
        """One control-rate column by name (a state name such as ``"z"``, or ``"v1"``, ``"in_view"``...)."""
        return self.control[:, _C_INDEX[name]]

    def qp_outcomes(self, loop: str) -> dict[QPStatus, int]:
        """How many guidance steps of ``loop`` ("z", "x", "y") had each QP outcome."""
        codes = self.guidance_column(STATUS_COLUMN[loop])
        known = codes[(codes >= 0) & (codes < len(QPStatus))].astype(np.intp)  # codes are whole numbers
        counts = np.bincount(known, minlength=len(QPStatus)).tolist()
        return {s: counts[s.code] for s in QPStatus}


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
    #: loop-steps whose QP the compiled graph could not settle, solved in Python (0 for other engines)
    python_qp_steps: int = 0

    @property
    def t(self) -> np.ndarray:
        """Control-step times of the logged steps, s."""
        return self.exo.t[: self.steps]

    def guidance_frame(self, vehicle: str = "proposed") -> Any:
        """One vehicle's guidance-rate log as a pandas DataFrame (columns: GUIDANCE_COLUMNS)."""
        import pandas as pd

        return pd.DataFrame(self.vehicles[vehicle].guidance, columns=list(GUIDANCE_COLUMNS))

    def control_frame(self, vehicle: str = "proposed") -> Any:
        """One vehicle's control-rate log as a DataFrame: time, then CONTROL_COLUMNS."""
        import pandas as pd

        frame = pd.DataFrame(self.vehicles[vehicle].control, columns=list(CONTROL_COLUMNS))
        frame.insert(0, "t", self.t)
        return frame
