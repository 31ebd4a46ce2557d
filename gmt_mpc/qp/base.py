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

from .problem import ParametricQP, QPResult, QPStatus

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
        self._n = qp.H.shape[0]
        self._fbq = np.vstack([qp.F_q, qp.B_q[self.kept]])  # [f; b] = _fbq x in one product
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
        fb = self._fbq @ x
        f, b = fb[: self._n], fb[self._n :]
        if self._first:  # the first solve loads the library, and some print a banner then
            self._first = False
            with silent_stdout():
                u, lam, ok, iterations, message = self._solve(x, f, b)
        else:
            u, lam, ok, iterations, message = self._solve(x, f, b)
        u = np.asarray(u, dtype=float)
        if u.ndim != 1:
            u = u.reshape(-1)
        multipliers = None
        if lam is not None:
            lam = np.asarray(lam, dtype=float).reshape(-1)
            if self.dropped.size:
                multipliers = np.zeros(self.qp.A.shape[0])
                multipliers[self.kept] = lam
            else:
                multipliers = lam
        slack = slack_dropped = 0.0
        active: tuple[int, ...] = ()
        if self.kept.size:
            g = self.A @ u - b
            active = tuple(self.kept[np.abs(g) <= ACTIVE_TOL * (1.0 + np.abs(b))].tolist())
            slack = max(float(g.max()), 0.0)
        if self.dropped.size:
            slack_dropped = max(float((self._dropped_violation @ x).max()), 0.0)
            slack = max(slack, slack_dropped)
        if not ok:
            status = QPStatus.FAILED
        elif slack_dropped > 0.0:
            status = QPStatus.SOFTENED
        else:
            status = QPStatus.OPTIMAL
        return QPResult(u=u, status=status, slack=slack, active=active, multipliers=multipliers, solver=self.name,
                        dropped=self.qp.dropped, iterations=iterations, message=message)

    def solve_u(self, x: np.ndarray) -> np.ndarray:
        """Only the input sequence: the solver call and nothing else (no record, no checks)."""
        fb = self._fbq @ x
        return np.asarray(self._solve(x, fb[: self._n], fb[self._n :])[0], dtype=float)
