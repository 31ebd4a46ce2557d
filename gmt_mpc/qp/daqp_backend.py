"""DAQP used directly (``daqp.solve``), without qpsolvers' problem checks: the lean dual active-set path."""

from __future__ import annotations

import numpy as np

from .base import Answer, ExternalBackend

#: DAQP's exit flags that mean solved (1: optimal, 2: soft optimal).
SOLVED = (1, 2)


class DaqpBackend(ExternalBackend):
    """``daqp.solve(H, f, A, b_upper, b_lower, sense)`` on the kept rows; no settings."""

    name = "daqp"

    def _setup(self) -> None:
        import daqp

        self._daqp = daqp
        m = max(self.A.shape[0], 1)
        self._a = self.A if self.A.shape[0] else np.zeros((1, self.H.shape[0]))
        self._lower = np.full(m, -1e30)
        self._sense = np.zeros(m, dtype=np.int32)
        self._inf = np.full(1, 1e30)

    def _solve(self, x: np.ndarray, f: np.ndarray, b: np.ndarray) -> Answer:
        upper = b if b.size else self._inf
        u, _, flag, info = self._daqp.solve(self.H, f, self._a, upper, self._lower, self._sense)
        lam = info["lam"] if b.size else None
        return u, lam, flag in SOLVED, int(info["iterations"]), f"exitflag {flag}"
