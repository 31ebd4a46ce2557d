"""Registry of QP backends, by name.

A backend is a class built once from a :class:`~gmt_mpc.qp.problem.ParametricQP` whose ``solve(x)``
returns a :class:`~gmt_mpc.qp.problem.QPResult` and ``solve_u(x)`` only the input sequence. Backends
register a factory under a name (``"exact"``; the multi-backend layer adds names such as
``"qpsolvers:daqp"`` or ``"osqp"``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from .. import _validate as v
from .exact import ExactSolver
from .problem import ParametricQP, QPResult


class Backend(Protocol):
    """What every QP backend provides."""

    name: str

    def solve(self, x: np.ndarray) -> QPResult: ...

    def solve_u(self, x: np.ndarray) -> np.ndarray: ...


_FACTORIES: dict[str, Callable[[ParametricQP], Backend]] = {"exact": ExactSolver}


def register(name: str, factory: Callable[[ParametricQP], Backend]) -> None:
    """Make ``factory`` available as backend ``name``."""
    _FACTORIES[name] = factory


def available() -> tuple[str, ...]:
    """Names of the registered backends."""
    return tuple(sorted(_FACTORIES))


def make_backend(name: str, qp: ParametricQP) -> Backend:
    """Build backend ``name`` for ``qp``; an unknown name raises listing the known ones."""
    v.choice("solver", name, _FACTORIES)
    return _FACTORIES[name](qp)
