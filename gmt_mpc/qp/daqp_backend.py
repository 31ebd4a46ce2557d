"""DAQP used directly (``daqp.solve``), without qpsolvers' problem checks: the lean dual active-set path."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .base import Answer, ExternalBackend, one_solver
from .problem import ParametricQP

#: DAQP's exit flags that mean solved (1: optimal, 2: soft optimal).
SOLVED = (1, 2)

#: DAQP's infinity (its ``DAQP_INF``): bounds beyond it are absent.
INF = 1e30


class DaqpBackend(ExternalBackend):
    """``daqp.solve(H, f, A, b_upper, b_lower, sense)``; no settings.

    With simple-bound rows, ``b_upper`` and ``b_lower`` start with the ``n`` bounds on ``u`` (DAQP's simple
    bounds) and ``A`` holds only the general rows. DAQP's multipliers are signed (positive: upper bound
    active, negative: lower), one per bound and one per general row.
    """

    name = "daqp"

    def _setup(self) -> None:
        import daqp

        self._daqp = daqp
        n = self.H.shape[0]
        self._nb = n if self.has_bounds else 0
        mg = self.general.size
        if self._nb == 0 and mg == 0:  # DAQP needs a constraint: one zero row, never active
            self._a = np.zeros((1, n))
            self._upper = np.full(1, INF)
        else:
            self._a = self.A_general if mg else np.zeros((0, n))
            self._upper = np.empty(self._nb + mg)
        self._lower = np.full(self._upper.size, -INF)
        self._sense = np.zeros(self._upper.size, dtype=np.int32)

    def _solve(self, x: np.ndarray, f: np.ndarray, b: np.ndarray) -> Answer:
        nb = self._nb
        if nb:
            lb, ub = self.box(b)
            self._upper[:nb] = ub  # DAQP reads +-inf as no bound (as its own +-1e30)
            self._lower[:nb] = lb
        if self.general.size:
            self._upper[nb:] = b[self.general]
        u, _, flag, info = self._daqp.solve(self.H, f, self._a, self._upper, self._lower, self._sense)
        lam = None
        if b.size:
            z = np.asarray(info["lam"], dtype=float)
            lam = self.kept_multipliers(b, z[nb:], z[:nb] if nb else None)
        return u, lam, flag in SOLVED, int(info["iterations"]), f"exitflag {flag}"


# -- the family interface (the same in every backend module; see gmt_mpc.qp.registry) ------------------
#: ``("",)`` when DAQP is installed (a one-solver family: the backend is named ``daqp``).
installed, known = one_solver("daqp")


def make(solver: str, qp: ParametricQP, settings: Mapping[str, Any] | None) -> DaqpBackend:
    """The backend for ``qp``; DAQP takes no settings here."""
    return DaqpBackend(qp, settings)
