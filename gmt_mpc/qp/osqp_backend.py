"""OSQP used directly: set up once, then ``update(q, u)`` and a warm-started solve each step."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..stops import retake_sigint
from .base import Answer, ExternalBackend, one_solver
from .problem import ParametricQP

#: Settings unless the caller overrides them: quiet and warm-started; tolerances are OSQP's own (1e-3,
#: which misses the 1e-6 validation: pass e.g. {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True}).
DEFAULTS = {"verbose": False, "warm_starting": True}


def interrupted(info: Any) -> bool:
    """Whether an OSQP solve's ``info`` reports a Ctrl-C that OSQP's own SIGINT handler took (OSQP_SIGINT).

    Read by this backend and by ``qpsolvers:osqp``, whose ``extras["info"]`` is OSQP's info.
    """
    import osqp  # installed: an OSQP solve made the info

    return getattr(info, "status_val", None) == osqp.SolverStatus.OSQP_SIGINT


class OsqpBackend(ExternalBackend):
    """OSQP's own API. ``settings`` override :data:`DEFAULTS`; ``warm_starting=False`` solves cold.

    OSQP's constraints are ``l <= A u <= u``: the general rows have ``l = -inf``, and each input with bound
    rows gets one row ``lb_j <= u_j <= ub_j`` (its lower and upper bound rows merged). OSQP's ``y`` is
    ``>= 0`` on the general rows and signed on the merged ones (``> 0``: upper bound active, ``< 0``: lower).
    """

    name = "osqp"

    def __init__(self, qp: ParametricQP, settings: Mapping[str, Any] | None = None) -> None:
        merged = {**DEFAULTS, **(settings or {})}
        if "warm_start" in merged:  # the package's name for it, as every backend takes it
            merged["warm_starting"] = bool(merged.pop("warm_start"))
        super().__init__(qp, merged)

    def _setup(self) -> None:
        import osqp

        self.warm = bool(self.settings.get("warm_starting", True))
        n, mg = self.H.shape[0], self.general.size
        #: Inputs with a bound row, one merged OSQP row each (after the general rows).
        self.bounded = np.unique(np.concatenate([self._up_vars, self._lo_vars]))
        a = np.vstack([self.A_general, np.eye(n)[self.bounded]])
        if not a.shape[0]:  # OSQP needs a constraint row; a zero row with u = +inf
            a = np.zeros((1, n))
        self._m = mg + self.bounded.size
        self._l = np.full(a.shape[0], -np.inf)
        self._u = np.full(a.shape[0], np.inf)
        self._solver = osqp.OSQP()
        self._solver.setup(P=sp.csc_matrix(np.triu(self.H)), q=np.zeros(n), A=sp.csc_matrix(a), l=self._l.copy(),
                           u=self._u.copy(), **self.settings)
        self._solved = osqp.SolverStatus.OSQP_SOLVED

    def _args(self, f: np.ndarray, b: np.ndarray) -> dict[str, np.ndarray] | None:
        """OSQP's ``update`` arguments (``q`` and the bounds) for ``f`` and ``b``; None when some ``lb > ub``."""
        mg = self.general.size
        if not self._m:
            return {"q": f}
        self._u[:mg] = b[self.general]
        if not self.bounded.size:
            return {"q": f, "u": self._u}
        lb, ub = self.box(b)
        if np.any(lb > ub):  # OSQP would call l > u solved
            return None
        self._l[mg:] = lb[self.bounded]
        self._u[mg:] = ub[self.bounded]
        return {"q": f, "l": self._l, "u": self._u}

    def own_call(self, x: np.ndarray) -> Any:
        """OSQP's ``update`` and ``solve()``, the arguments already in OSQP's form (call it before the next)."""
        fb = self._fbq @ x
        args = self._args(fb[: self._n], fb[self._n :])
        solver = self._solver
        if args is None:
            return lambda: None
        return lambda: (solver.update(**args), solver.solve(raise_error=False))

    def _solve(self, x: np.ndarray, f: np.ndarray, b: np.ndarray) -> Answer:
        mg = self.general.size
        args = self._args(f, b)
        if args is None:
            return self.failure("crossed bounds (lb > ub)")
        self._solver.update(**args)
        res = self._solver.solve(raise_error=False)
        if interrupted(res.info):  # OSQP took a Ctrl-C with its own handler: give it back
            retake_sigint()
        ok = res.info.status_val == self._solved
        lam = None
        if self._m:
            z_box = np.zeros(self.H.shape[0])
            z_box[self.bounded] = res.y[mg:]
            lam = self.kept_multipliers(b, res.y[:mg], z_box)
        return res.x, lam, ok, int(res.info.iter), str(res.info.status)


# -- the family interface (the same in every backend module; see gmt_mpc.qp.registry) ------------------
#: ``("",)`` when OSQP is installed (a one-solver family: the backend is named ``osqp``).
installed, known = one_solver("osqp")


def make(solver: str, qp: ParametricQP, settings: Mapping[str, Any] | None) -> OsqpBackend:
    """The backend for ``qp`` with OSQP ``settings`` over :data:`DEFAULTS`."""
    return OsqpBackend(qp, settings)
