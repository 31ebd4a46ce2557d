"""gmt-mpc: MPC guidance and control of a quadrotor tracking a ground moving target.

Implements "Three-dimensional guidance and control for ground moving target tracking by a quadrotor"
(Aeronautical Journal, 2021). See ``docs/paper-notes.md`` for every interpretation of the paper.
"""

from .errors import (
    ConfigError,
    GmtMpcError,
    ParameterError,
    ParameterTypeError,
    SimulationError,
    SolverError,
    UnknownNameError,
)
from .models.error_dynamics import ErrorModel
from .mpc import LinearMPC
from .qp import QPResult

__version__ = "0.1.0"

__all__ = ["ConfigError", "ErrorModel", "GmtMpcError", "LinearMPC", "ParameterError", "ParameterTypeError", "QPResult",
           "SimulationError", "SolverError", "UnknownNameError", "__version__"]
