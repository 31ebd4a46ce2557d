"""DAQP used directly through its reusable workspace (``daqp.Model``), without qpsolvers' problem checks."""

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
    """DAQP's reusable workspace: ``daqp.Model.setup`` once, then ``update(f, bupper, blower)`` and ``solve()``.

    The only setting is ``warm_start`` (default False): warm, each solve starts from the previous solve's
    working set (DAQP keeps it when ``update`` gets no ``sense``); cold, ``sense`` is reset to zeros, so every
    solve starts from the empty working set, as the one-shot ``daqp.solve`` does.

    With simple-bound rows, ``b_upper`` and ``b_lower`` start with the ``n`` bounds on ``u`` (DAQP's simple
    bounds) and ``A`` holds only the general rows. DAQP's multipliers are signed (positive: upper bound
    active, negative: lower), one per bound and one per general row.
    """

    name = "daqp"

    def _setup(self) -> None:
        import daqp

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
        self._upper[:] = INF
        self._model = daqp.Model()
        self._model.setup(self.H, np.zeros(n), self._a, self._upper, self._lower, self._sense.copy())

    def _bounds(self, b: np.ndarray) -> None:
        """Fill DAQP's upper and lower bounds from the kept rows' ``b``."""
        nb = self._nb
        if nb:
            lb, ub = self.box(b)
            self._upper[:nb] = ub  # DAQP reads +-inf as no bound (as its own +-1e30)
            self._lower[:nb] = lb
        if self.general.size:
            self._upper[nb:] = b[self.general]

    def _call(self, f: np.ndarray) -> tuple[np.ndarray, float, int, dict[str, Any]]:
        """DAQP's own call: update the workspace and solve."""
        if self.warm:
            self._model.update(f=f, bupper=self._upper, blower=self._lower)
        else:
            self._model.update(f=f, bupper=self._upper, blower=self._lower, sense=self._sense)
        return self._model.solve()

    def arguments(self, x: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(H, f, A, bupper, blower, sense)`` of ``x`` in DAQP's form (new arrays): the one-shot
        ``daqp.solve``'s arguments, the same problem as the workspace's."""
        fb = self._fbq @ x
        self._bounds(fb[self._n :])
        return self.H, fb[: self._n], self._a, self._upper.copy(), self._lower.copy(), np.zeros_like(self._sense)

    def own_call(self, x: np.ndarray) -> Any:
        """``update`` and ``solve`` of DAQP's workspace, the bounds already in DAQP's form."""
        fb = self._fbq @ x
        self._bounds(fb[self._n :])
        f = fb[: self._n]
        return lambda: self._call(f)

    def _solve(self, x: np.ndarray, f: np.ndarray, b: np.ndarray) -> Answer:
        nb = self._nb
        self._bounds(b)
        u, _, flag, info = self._call(f)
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
