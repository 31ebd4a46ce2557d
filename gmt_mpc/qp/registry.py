"""QP backends by name: one lazy lookup table of families, one module per family (as qpsolvers does).

Names: ``exact`` (ours), ``osqp`` (OSQP's own API, warm-started), ``daqp`` (DAQP's own API),
``qpsolvers:<solver>`` for each solver qpsolvers finds installed, ``casadi:<plugin>`` for each CasADi
``conic`` plugin that loads here. Every family module has the same shape: ``installed()`` and ``known()``
(solver names; ``("",)`` for a one-solver family, named by the family alone), ``make(solver, qp,
settings)`` and, where a solver can be missing, ``missing(solver)`` (how to install it). A module is
imported on first use, and one whose import fails offers no solver. Every backend is built once from a
:class:`~gmt_mpc.qp.problem.ParametricQP`; ``solve(x)`` returns a :class:`~gmt_mpc.qp.problem.QPResult`
and ``solve_u(x)`` only the input sequence.
"""

from __future__ import annotations

import difflib
import functools
import importlib
from collections.abc import Callable, Mapping
from types import ModuleType
from typing import Any, Protocol

import numpy as np

from ..errors import BackendUnavailableError, GmtMpcError, SolverError, UnknownNameError
from .problem import ParametricQP, QPResult

EXTRA = "pip install 'gmt-mpc[backends]'"

#: Backend family -> its module in this package, imported on first use.
FAMILIES = {"exact": "exact", "osqp": "osqp_backend", "daqp": "daqp_backend", "qpsolvers": "qpsolvers_backend",
            "casadi": "casadi_backend"}


class Backend(Protocol):
    """What every QP backend provides."""

    name: str
    build_s: float

    def solve(self, x: np.ndarray) -> QPResult: ...

    def solve_u(self, x: np.ndarray) -> np.ndarray: ...


Factory = Callable[[ParametricQP, Mapping[str, Any] | None], Backend]
_CUSTOM: dict[str, Factory] = {}


def register(name: str, factory: Factory) -> None:
    """Make ``factory(qp, settings)`` available as backend ``name`` (for your own solvers and tests)."""
    _CUSTOM[name] = factory


@functools.cache
def _module(family: str) -> ModuleType | None:
    """The family's module, or None when it cannot be imported here (its solver library is missing)."""
    try:
        return importlib.import_module(f".{FAMILIES[family]}", __package__)
    except ImportError:
        return None


def _name(family: str, solver: str) -> str:
    return f"{family}:{solver}" if solver else family


def _split(name: str) -> tuple[str, str]:
    family, _, solver = name.partition(":")
    return family, solver


def available() -> tuple[str, ...]:
    """Every backend name usable here."""
    names = [_name(f, s) for f in FAMILIES if (mod := _module(f)) for s in mod.installed()]
    return (*names, *sorted(_CUSTOM))


def known() -> tuple[str, ...]:
    """Every backend name gmt-mpc can drive, installed or not."""
    names = [_name(f, s) for f in FAMILIES if (mod := _module(f)) for s in mod.known()]
    return (*names, *sorted(_CUSTOM))


def check(name: object) -> str:
    """``name`` if it is usable here; otherwise an error that lists the options or says what to install."""
    if not isinstance(name, str):
        raise UnknownNameError(f"solver ({name!r}) must be a backend name such as 'exact' or 'qpsolvers:daqp'")
    if name in _CUSTOM:
        return name
    family, solver = _split(name)
    mod = _module(family) if family in FAMILIES else None
    if mod is not None and solver in mod.known():
        if solver in mod.installed():
            return name
        how = mod.missing(solver) if hasattr(mod, "missing") else EXTRA
        raise BackendUnavailableError(f"solver {name!r} is known but not installed: {how}")
    if family in FAMILIES and mod is None:
        raise BackendUnavailableError(f"solver {name!r} is not installed: {EXTRA}")
    options = available()
    near = difflib.get_close_matches(name, options, n=1)
    hint = f" (did you mean {near[0]!r}?)" if near else ""
    raise UnknownNameError(f"solver ({name!r}) is unknown{hint}; available: {', '.join(options)}")


def make_backend(name: str, qp: ParametricQP, settings: Mapping[str, Any] | None = None) -> Backend:
    """Build backend ``name`` for ``qp`` with solver ``settings`` (names as the solver spells them)."""
    check(name)
    try:
        if name in _CUSTOM:
            return _CUSTOM[name](qp, settings)
        family, solver = _split(name)
        return _module(family).make(solver, qp, settings)  # type: ignore[union-attr]
    except GmtMpcError:
        raise
    except Exception as exc:  # a solver that rejects its settings or the problem: one clear error
        raise SolverError(f"solver {name!r} could not be set up (settings {dict(settings or {})}): "
                          f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from exc
