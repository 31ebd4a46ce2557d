"""gmt-mpc: MPC guidance and control of a quadrotor tracking a ground moving target.

Implements "Three-dimensional guidance and control for ground moving target tracking by a quadrotor"
(Aeronautical Journal, 2021). See ``docs/paper-notes.md`` for every interpretation of the paper.

The public API: the models and MPC (``ErrorModel``, ``LinearMPC``), scenarios (``load_scenario``,
``Scenario``), the closed loop (``simulate``, ``summarise``), sweeps (``sweep``), and the modules
``guidance``, ``control``, ``plots``, ``bench``, ``tuning`` and ``qp``.
"""

__version__ = "0.1.0"

from .config import Scenario
from .config import load as load_scenario
from .errors import (
    ConfigError,
    GmtMpcError,
    ParameterError,
    ParameterTypeError,
    SimulationError,
    SolverError,
    UnknownNameError,
)
from .metrics import summarise
from .models.error_dynamics import ErrorModel
from .mpc import LinearMPC
from .qp import QPResult
from .sim.loop import simulate
from .sweeps import sweep

__all__ = ["ConfigError", "ErrorModel", "GmtMpcError", "LinearMPC", "ParameterError", "ParameterTypeError", "QPResult",
           "Scenario", "SimulationError", "SolverError", "UnknownNameError", "__version__", "load_scenario",
           "simulate", "summarise", "sweep"]
