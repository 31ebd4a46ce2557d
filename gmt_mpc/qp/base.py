"""What the external backends share: the kept rows, the data for a parameter, and the result record.

A backend subclasses :class:`ExternalBackend` and implements ``_setup()`` (once, timed as ``build_s``)
and ``_solve(x, f, b)`` for ``min 1/2 u'Hu + f'u  s.t.  A_kept u <= b``, returning ``(u, lam, ok, iterations,
message)``. Rows with no input in them are left out as the exact solver does, and reported as slack.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import sys
import time
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

from .problem import ParametricQP, QPResult

#: What ``_solve`` returns: u, the kept rows' multipliers (or None), success, iterations, message.
Answer = tuple[np.ndarray, np.ndarray | None, bool, int | None, str]

#: Relative tolerance for calling a row active in a backend's answer.
ACTIVE_TOL = 1e-7


@contextlib.contextmanager
def silent_stdout() -> Iterator[None]:
    """Silence stdout: some solvers print banners from C/C++ (qpOASES, HiGHS).

    Both the file descriptor (plain C output) and ``sys.stdout`` (CasADi routes its C++ output there).
    """
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null, contextlib.redirect_stdout(io.StringIO()):
            os.dup2(null.fileno(), 1)
            yield
    finally:
        ctypes.CDLL(None).fflush(None)
        os.dup2(saved, 1)
        os.close(saved)


class ExternalBackend:
    """Base of every backend other than ``exact``.

    Parameters
    ----------
    qp : ParametricQP
    settings : mapping, optional
        Solver options passed through to the solver (names as the solver spells them).

    Attributes
    ----------
    name : str
        The registry name (``"qpsolvers:daqp"``, ``"osqp"``, ``"casadi:qpoases"`` ...).
    build_s : float
        Set-up time, seconds, measured once.
    warm : bool
        Whether the backend warm-starts from its previous answer.
    """

    name = "external"
    warm = False

    def __init__(self, qp: ParametricQP, settings: Mapping[str, Any] | None = None) -> None:
        self.qp = qp
        self.settings = dict(settings or {})
        self.kept = np.array(qp.kept, dtype=int)
        self.dropped = np.array(qp.dropped, dtype=int)
        self.H = np.ascontiguousarray(qp.H)
        self.A = np.ascontiguousarray(qp.A[self.kept])
        self._fq = qp.F_q
        self._bq = qp.B_q[self.kept]
        self._dropped_violation = -qp.B_q[self.dropped]
        t0 = time.perf_counter()
        self._setup()
        self.build_s = time.perf_counter() - t0
        self._first = True

    def _setup(self) -> None:
        """Build what can be built once (factorisations, solver objects)."""

    def _solve(self, x: np.ndarray, f: np.ndarray, b: np.ndarray) -> Answer:
        raise NotImplementedError

    def solve(self, x: np.ndarray) -> QPResult:
        """Solve for parameter ``x``; the answer is not validated here (see :func:`~gmt_mpc.qp.validate`)."""
        f, b = self._fq @ x, self._bq @ x
        if self._first:  # the first solve loads the library, and some print a banner then
            self._first = False
            with silent_stdout():
                u, lam, ok, iterations, message = self._solve(x, f, b)
        else:
            u, lam, ok, iterations, message = self._solve(x, f, b)
        u = np.asarray(u, dtype=float).reshape(-1)
        m = self.qp.A.shape[0]
        multipliers = None
        if lam is not None:
            multipliers = np.zeros(m)
            multipliers[self.kept] = np.asarray(lam, dtype=float).reshape(-1)
        g = self.A @ u - b if self.kept.size else np.zeros(0)
        active = tuple(int(self.kept[i]) for i in np.flatnonzero(np.abs(g) <= ACTIVE_TOL * (1.0 + np.abs(b))))
        slack_dropped = float(np.max(self._dropped_violation @ x, initial=0.0)) if self.dropped.size else 0.0
        slack = max(slack_dropped, float(np.max(g, initial=0.0)), 0.0)
        status = "failed" if not ok else ("infeasible" if slack_dropped > 0.0 else "optimal")
        return QPResult(u=u, status=status, slack=slack, active=active, multipliers=multipliers, solver=self.name,
                        dropped=self.qp.dropped, iterations=iterations, message=message)

    def solve_u(self, x: np.ndarray) -> np.ndarray:
        """Only the input sequence."""
        return self.solve(x).u
