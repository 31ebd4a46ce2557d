"""gmt-mpc: MPC guidance and control of a quadrotor tracking a ground moving target.

Implements "Three-dimensional guidance and control for ground moving target tracking by a quadrotor"
(Aeronautical Journal, 2021). See ``docs/paper-notes.md`` for every interpretation of the paper.

The public API: the models and MPC (``ErrorModel``, ``LinearMPC``), scenarios (``load_scenario``,
``Scenario``), the closed loop (``simulate``, ``summarise``), sweeps (``sweep``), and the modules
``guidance``, ``control``, ``plots``, ``bench``, ``tuning`` and ``qp``. Names are imported on first use,
so that ``import gmt_mpc.config`` reads scenarios without loading the solvers.
"""

from __future__ import annotations

import importlib
from typing import Any

from ._version import __version__
from .errors import (
    ConfigError,
    GmtMpcError,
    ParameterError,
    ParameterTypeError,
    SimulationError,
    SolverError,
    UnknownNameError,
)

#: Public names defined in submodules: ``name -> (module, attribute)``.
_LAZY = {"Scenario": ("config", "Scenario"), "load_scenario": ("build", "load"), "summarise": ("metrics", "summarise"),
         "ErrorModel": ("models.error_dynamics", "ErrorModel"), "LinearMPC": ("mpc", "LinearMPC"),
         "QPResult": ("qp", "QPResult"), "simulate": ("sim.loop", "simulate"), "sweep": ("sweeps", "sweep")}


def __getattr__(name: str) -> Any:
    """Import a public name (or a submodule, ``gmt_mpc.qp``) on first use."""
    if name in _LAZY:
        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(f"{__name__}.{module}"), attr)
    else:
        try:
            value = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":
                raise
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    globals()[name] = value
    return value


__all__ = ["ConfigError", "ErrorModel", "GmtMpcError", "LinearMPC", "ParameterError", "ParameterTypeError", "QPResult",
           "Scenario", "SimulationError", "SolverError", "UnknownNameError", "__version__", "load_scenario",
           "simulate", "summarise", "sweep"]
