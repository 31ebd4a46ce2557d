"""OSQP used directly: set up once, then ``update(q, u)`` and a warm-started solve each step."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import scipy.sparse as sp

from .base import Answer, ExternalBackend
from .problem import ParametricQP

#: Settings unless the caller overrides them: quiet and warm-started; tolerances are OSQP's own (1e-3,
#: which misses the 1e-6 validation: pass e.g. {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True}).
DEFAULTS = {"verbose": False, "warm_starting": True}


class OsqpBackend(ExternalBackend):
    """OSQP's own API. ``settings`` override :data:`DEFAULTS`; ``warm_starting=False`` solves cold."""

    name = "osqp"

    def __init__(self, qp: ParametricQP, settings: Mapping[str, Any] | None = None) -> None:
        super().__init__(qp, {**DEFAULTS, **(settings or {})})

    def _setup(self) -> None:
        import osqp

        self.warm = bool(self.settings.get("warm_starting", True))
        n, m = self.H.shape[0], self.A.shape[0]
        a = self.A if m else np.zeros((1, n))  # OSQP needs a constraint row; a zero row with u = +inf
        self._m = m
        self._solver = osqp.OSQP()
        self._solver.setup(P=sp.csc_matrix(np.triu(self.H)), q=np.zeros(n), A=sp.csc_matrix(a),
                           l=np.full(a.shape[0], -np.inf), u=np.full(a.shape[0], np.inf), **self.settings)
        self._solved = osqp.SolverStatus.OSQP_SOLVED

    def _solve(self, x: np.ndarray, f: np.ndarray, b: np.ndarray) -> Answer:
        if self._m:
            self._solver.update(q=f, u=b)
        else:
            self._solver.update(q=f)
        res = self._solver.solve(raise_error=False)
        ok = res.info.status_val == self._solved
        lam = res.y if self._m else None
        return res.x, lam, ok, int(res.info.iter), str(res.info.status)
