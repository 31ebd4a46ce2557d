"""QP backends by name, one family per module (as qpsolvers does).

Names: ``exact`` (ours), ``osqp`` (OSQP's own API, warm-started), ``daqp`` (DAQP's own API),
``qpsolvers:<solver>`` for each solver
qpsolvers finds installed, ``casadi:<plugin>`` for each CasADi ``conic`` plugin that loads here. Every
backend is built once from a :class:`~gmt_mpc.qp.problem.ParametricQP`; ``solve(x)`` returns a
:class:`~gmt_mpc.qp.problem.QPResult` and ``solve_u(x)`` only the input sequence.
"""

from __future__ import annotations

import difflib
import functools
import importlib
from collections.abc import Callable, Mapping
from typing import Any, Protocol

import numpy as np

from ..errors import GmtMpcError, SolverError, UnknownNameError
from . import casadi_backend, qpsolvers_backend
from .exact import ExactSolver
from .problem import ParametricQP, QPResult

EXTRA = "pip install 'gmt-mpc[backends]'"


class Backend(Protocol):
    """What every QP backend provides."""

    name: str
    build_s: float

    def solve(self, x: np.ndarray) -> QPResult: ...

    def solve_u(self, x: np.ndarray) -> np.ndarray: ...


class BackendUnavailableError(UnknownNameError):
    """A known backend whose solver is not installed here (the message says how to install it)."""


Factory = Callable[[ParametricQP, Mapping[str, Any] | None], Backend]
_CUSTOM: dict[str, Factory] = {}


def register(name: str, factory: Factory) -> None:
    """Make ``factory(qp, settings)`` available as backend ``name`` (for your own solvers and tests)."""
    _CUSTOM[name] = factory


@functools.cache
def _casadi_installed() -> tuple[str, ...]:
    return casadi_backend.installed()


def _importable(module: str) -> bool:
    try:
        __import__(module)
    except ImportError:
        return False
    return True


#: Solvers driven through their own API: name -> (module to import, backend module, class).
DIRECT = {"osqp": ("osqp", "osqp_backend", "OsqpBackend"), "daqp": ("daqp", "daqp_backend", "DaqpBackend")}


def available() -> tuple[str, ...]:
    """Every backend name usable here."""
    names = ["exact", *(n for n, (mod, _, _) in DIRECT.items() if _importable(mod))]
    names += [f"qpsolvers:{s}" for s in qpsolvers_backend.installed()]
    names += [f"casadi:{p}" for p in _casadi_installed()]
    return (*names, *sorted(_CUSTOM))


def known() -> tuple[str, ...]:
    """Every backend name gmt-mpc can drive, installed or not."""
    names = ["exact", *DIRECT, *(f"qpsolvers:{s}" for s in qpsolvers_backend.known())]
    return (*names, *(f"casadi:{p}" for p in casadi_backend.PLUGINS), *sorted(_CUSTOM))


def check(name: object) -> str:
    """``name`` if it is usable here; otherwise an error that lists the options or says what to install."""
    if not isinstance(name, str):
        raise UnknownNameError(f"solver ({name!r}) must be a backend name such as 'exact' or 'qpsolvers:daqp'")
    if name == "exact" or name in _CUSTOM:
        return name
    family, _, solver = name.partition(":")
    if name in DIRECT:
        if _importable(DIRECT[name][0]):
            return name
        raise BackendUnavailableError(f"solver {name!r} is not installed: {EXTRA}")
    if family == "qpsolvers" and solver in qpsolvers_backend.known():
        if solver in qpsolvers_backend.installed():
            return name
        pkg = qpsolvers_backend.PACKAGES.get(solver)
        how = EXTRA if pkg else f"install the solver's Python package (qpsolvers backend {solver!r})"
        raise BackendUnavailableError(f"solver {name!r} is known but not installed: {how}")
    if family == "casadi" and solver in casadi_backend.PLUGINS:
        if solver in _casadi_installed():
            return name
        raise BackendUnavailableError(f"solver {name!r} is known but its CasADi plugin does not load here "
                                      "(it ships with CasADi's own builds; pip's casadi wheel may lack it)")
    options = available()
    near = difflib.get_close_matches(name, options, n=1)
    hint = f" (did you mean {near[0]!r}?)" if near else ""
    raise UnknownNameError(f"solver ({name!r}) is unknown{hint}; available: {', '.join(options)}")


def make_backend(name: str, qp: ParametricQP, settings: Mapping[str, Any] | None = None) -> Backend:
    """Build backend ``name`` for ``qp`` with solver ``settings`` (names as the solver spells them)."""
    check(name)
    try:
        return _build(name, qp, settings)
    except GmtMpcError:
        raise
    except Exception as exc:  # a solver that rejects its settings or the problem: one clear error
        raise SolverError(f"solver {name!r} could not be set up (settings {dict(settings or {})}): "
                          f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from exc


def _build(name: str, qp: ParametricQP, settings: Mapping[str, Any] | None) -> Backend:
    if name in _CUSTOM:
        return _CUSTOM[name](qp, settings)
    if name == "exact":
        if settings:
            raise SolverError(f"solver 'exact' takes no settings (got {dict(settings)})")
        return ExactSolver(qp)
    if name in DIRECT:
        _, module, cls = DIRECT[name]
        return getattr(importlib.import_module(f".{module}", __package__), cls)(qp, settings)
    family, _, solver = name.partition(":")
    if family == "qpsolvers":
        return qpsolvers_backend.QpsolversBackend(solver, qp, settings)
    return casadi_backend.CasadiBackend(solver, qp, settings)
