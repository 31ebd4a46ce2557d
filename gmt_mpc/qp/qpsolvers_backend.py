"""Every solver that ``qpsolvers`` finds installed, as backend ``qpsolvers:<name>``."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..stops import reclaim_sigint, retake_sigint
from .base import Answer, ExternalBackend
from .osqp_backend import interrupted as osqp_interrupted
from .problem import ParametricQP

try:  # qpsolvers is a core dependency, but keep the registry importable without it
    import qpsolvers
except ImportError:  # pragma: no cover - only without the dependency
    qpsolvers = None

#: qpsolvers names -> the PyPI package that provides the solver (installed by the ``backends`` extra).
PACKAGES = {"clarabel": "clarabel", "cvxopt": "cvxopt", "daqp": "daqp", "ecos": "ecos", "highs": "highspy",
            "osqp": "osqp", "piqp": "piqp", "proxqp": "proxsuite", "qpalm": "qpalm", "quadprog": "quadprog",
            "scs": "scs"}


#: Where the solvers' extras keep an iteration count.
ITERATION_KEYS = ("iter", "iterations", "num_iter", "iters")

#: The solvers that install their own SIGINT handler during a solve, and how their extras report a Ctrl-C they
#: took: OSQP's status OSQP_SIGINT (read as by the ``osqp`` backend), SCS's status_val SCS_SIGINT (-5),
#: ECOS's exitFlag ECOS_SIGINT (-4). ECOS reports an interrupted solve as a reduced-accuracy answer when it
#: has one (its exit flag 10 + k): that stop is lost (docs/reliability.md).
INTERRUPTED: dict[str, Callable[[Mapping[str, Any]], bool]] = {
    "osqp": lambda extras: osqp_interrupted(extras.get("info")),
    "scs": lambda extras: extras.get("status_val") == -5,
    "ecos": lambda extras: extras.get("exitFlag") == -4,
}


def installed() -> tuple[str, ...]:
    """qpsolvers' installed solvers."""
    return tuple(sorted(qpsolvers.available_solvers)) if qpsolvers else ()


def known() -> tuple[str, ...]:
    """Every solver qpsolvers can drive, installed or not."""
    if qpsolvers is None:
        return tuple(PACKAGES)
    import qpsolvers.solvers as mod

    return tuple(sorted(n[: -len("_solve_problem")] for n in dir(mod) if n.endswith("_solve_problem")))


class QpsolversBackend(ExternalBackend):
    """``qpsolvers.solve_problem`` with one solver; dense matrices.

    With ``warm_start=True`` each solve passes the previous answer as ``initvals`` (solvers that cannot use
    it say so in a warning, which the benchmark counts).

    Simple-bound rows go in as ``lb``/``ub`` (qpsolvers passes them to solvers that take bounds and turns
    them into rows for the others), the other kept rows as ``G u <= h``. The multipliers come back as
    ``sol.z`` (``G``'s, ``>= 0``) and ``sol.z_box`` (signed: ``> 0`` upper bound active, ``< 0`` lower).
    """

    def __init__(self, solver: str, qp: ParametricQP, settings: Mapping[str, Any] | None = None) -> None:
        self.solver = solver
        self.name = f"qpsolvers:{solver}"
        super().__init__(qp, settings)

    def _setup(self) -> None:
        self._G: np.ndarray | sp.csc_matrix | None = self.A_general if self.general.size else None
        # Sparse solvers get CSC matrices once (qpsolvers would convert, and warn, on every call).
        if self.solver in qpsolvers.sparse_solvers and self.solver not in qpsolvers.dense_solvers:
            self.H = sp.csc_matrix(self.H)
            if self._G is not None:
                self._G = sp.csc_matrix(self._G)
        self._has_lb, self._has_ub = self._lo_rows.size > 0, self._up_rows.size > 0
        self._previous: np.ndarray | None = None

    def problem(self, f: np.ndarray, b: np.ndarray) -> Any:
        """The ``qpsolvers.Problem`` for ``f`` and the kept rows' ``b``."""
        h = b[self.general] if self._G is not None else None
        lb = ub = None
        if self.has_bounds:
            lb, ub = self.box(b)
            lb, ub = (lb if self._has_lb else None), (ub if self._has_ub else None)
        return qpsolvers.Problem(self.H, f, self._G, h, lb=lb, ub=ub)

    def _call(self, problem: Any) -> Any:
        """qpsolvers' call, from the previous answer when warm-started (and kept for the next)."""
        if not self.warm:
            return qpsolvers.solve_problem(problem, solver=self.solver, **self.settings)
        sol = qpsolvers.solve_problem(problem, solver=self.solver, initvals=self._previous, **self.settings)
        self._previous = sol.x if sol.found and sol.x is not None and np.all(np.isfinite(sol.x)) else None
        return sol

    def problem_at(self, x: np.ndarray) -> Any:
        """The ``qpsolvers.Problem`` of parameter ``x`` (its kept rows; the bound rows as ``lb``/``ub``)."""
        fb = self._fbq @ x
        return self.problem(fb[: self._n], fb[self._n :])

    def own_call(self, x: np.ndarray) -> Any:
        """``qpsolvers.solve_problem`` on the problem already built (the solver through qpsolvers' API)."""
        problem = self.problem_at(x)
        return lambda: self._call(problem)

    def _solve(self, x: np.ndarray, f: np.ndarray, b: np.ndarray) -> Answer:
        problem = self.problem(f, b)
        if problem.lb is not None and problem.ub is not None and np.any(problem.lb > problem.ub):
            return self.failure("crossed bounds (lb > ub)")  # OSQP and SCS raise on them, as the CasADi plugins
        sol = self._call(problem)
        if self.solver in INTERRUPTED:
            reclaim_sigint()  # ECOS may have left its own handler installed
            if INTERRUPTED[self.solver](sol.extras or {}):  # the library took a Ctrl-C
                retake_sigint()
        ok = bool(sol.found) and sol.x is not None
        u = sol.x if sol.x is not None else np.full(self.H.shape[0], np.nan)
        lam = None
        if ok and self.kept.size and (self._G is None or sol.z is not None) and (
                not self.has_bounds or sol.z_box is not None):
            lam = self.kept_multipliers(b, sol.z if self._G is not None else None,
                                        sol.z_box if self.has_bounds else None)
        iterations = next((int(v) for k, v in (sol.extras or {}).items()
                           if k in ITERATION_KEYS and isinstance(v, int | np.integer)), None)
        return u, lam, ok, iterations, "found" if ok else "not found"


# -- the family interface (the same in every backend module; see gmt_mpc.qp.registry) ------------------
def missing(solver: str) -> str:
    """How to install a known solver that is not installed here."""
    if solver in PACKAGES:
        return "pip install 'gmt-mpc[backends]'"
    return f"install the solver's Python package (qpsolvers backend {solver!r})"


def make(solver: str, qp: ParametricQP, settings: Mapping[str, Any] | None) -> QpsolversBackend:
    """The backend ``qpsolvers:<solver>`` for ``qp``."""
    return QpsolversBackend(solver, qp, settings)
