"""The fallback policy of the closed loop: a backend's answer is used only if it can be trusted.

A backend that raises, whose answer fails :func:`~gmt_mpc.qp.problem.validate`, that reports a failure,
or that takes longer than the deadline (the guidance period) is replaced by the exact solver for that
solve, and the outcome says which (:class:`~gmt_mpc.qp.problem.QPStatus`). External backends get the hard
QP; when it has no feasible point they report a failure (or raise), and the exact solver gives the softened
answer, recorded as softened.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np

from ..stops import stopped_by_signal, stops_received
from .exact import ExactSolver
from .problem import ParametricQP, QPResult, QPStatus, validate
from .registry import Backend


class Fallback:
    """Solve with ``backend``; replace an answer that cannot be trusted by ``exact``'s.

    Parameters
    ----------
    qp : ParametricQP
    backend : Backend
        The chosen backend.
    exact : ExactSolver
        The exact solver of the same QP (it may be ``backend`` itself).
    deadline_us : float
        An answer that takes longer than this, in microseconds, counts as late.
    """

    def __init__(self, qp: ParametricQP, backend: Backend, exact: ExactSolver, deadline_us: float = np.inf) -> None:
        self.qp = qp
        self.backend = backend
        self.exact = exact
        self.trusted = backend is exact  # exact by construction; every other answer is validated
        self.deadline_us = deadline_us
        if deadline_us < math.inf:  # the exact solver's first robust call must not be late for an import
            exact.warm_up()
        if self.trusted and deadline_us == math.inf:  # the policy could only replace its answer by its own
            self.answer = backend.solve  # type: ignore[method-assign]

    def answer(self, x: np.ndarray) -> QPResult:
        """The result alone, for callers that need no time (the exact solver with no deadline is then
        its own ``solve``)."""
        return self.solve(x)[0]

    def solve(self, x: np.ndarray) -> tuple[QPResult, QPStatus, float]:
        """``(result, outcome, backend time in us)`` for parameter ``x``.

        ``outcome`` is the result's status when the backend's answer is used, else RAISED, LATE, INVALID
        or FAILED (the backend said it failed), and ``result`` is then the exact solver's (a late answer of
        the exact solver itself is kept: solving again would give the same one, later).
        """
        t0 = time.perf_counter_ns()
        since = stops_received()
        try:
            if self.trusted:
                res: QPResult | None = self.backend.solve(x)
            else:  # a backend's own warnings (infeasible, inaccurate) are what validation counts
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    res = self.backend.solve(x)
        except Exception as exc:  # any backend error is reported, never a crash of the run...
            if stopped_by_signal(exc, since):  # ...but a stop (Ctrl-C) a C extension made an error of its own
                raise KeyboardInterrupt from exc
            res = None
        us = (time.perf_counter_ns() - t0) / 1e3
        if res is None:
            outcome = QPStatus.RAISED
        elif us > self.deadline_us:
            outcome = QPStatus.LATE
        elif self.trusted:
            return res, res.status, us
        elif res.status == QPStatus.FAILED:
            outcome = QPStatus.FAILED
        elif not validate(res, self.qp.instance(x)).validated:
            outcome = QPStatus.INVALID
        else:
            return res, res.status, us
        exact = res if res is not None and self.trusted else self.exact.solve(x)  # late exact: the same answer
        if outcome in (QPStatus.FAILED, QPStatus.RAISED) and exact.status == QPStatus.SOFTENED:
            outcome = QPStatus.SOFTENED  # the backend was right: the hard QP has no feasible point
        return exact, outcome, us
