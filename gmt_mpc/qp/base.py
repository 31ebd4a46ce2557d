"""What the external backends share: the kept rows, the data for a parameter, and the result record.

A backend subclasses :class:`ExternalBackend` and implements ``_setup()`` (once, timed as ``build_s``)
and ``_solve(x, f, b)`` for ``min 1/2 u'Hu + f'u  s.t.  A_kept u <= b``, returning ``(u, lam, ok, iterations,
message)``. Rows with no input in them are left out as the exact solver does, and reported as slack.

The kept rows are split once into *bound rows* (``sign * u[j] <= b``, :attr:`ParametricQP.bounds`) and
*general rows*: a backend whose solver takes bounds passes :attr:`ExternalBackend.A_general` with
``b[general]`` as rows and :meth:`ExternalBackend.box` as ``lb <= u <= ub``, then maps the solver's signed
box multipliers back to the bound rows with :meth:`ExternalBackend.kept_multipliers`. ``lam`` is always in
the kept rows' order.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np

from .problem import VALIDATION_TOL, ParametricQP, QPResult, QPStatus

#: What ``_solve`` returns: u, the kept rows' multipliers (or None), success, iterations, message.
Answer = tuple[np.ndarray, np.ndarray | None, bool, int | None, str]

#: Relative tolerance for calling a row active in a backend's answer.
ACTIVE_TOL = 1e-7


def importable(module: str) -> bool:
    """Whether ``module`` imports here (a solver's guarded import)."""
    try:
        __import__(module)
    except ImportError:
        return False
    return True


def one_solver(module: str) -> tuple[Callable[[], tuple[str, ...]], Callable[[], tuple[str, ...]]]:
    """``installed`` and ``known`` of a family with one solver, named by the family alone (``""``).

    ``installed()`` is ``("",)`` when the solver's Python ``module`` imports here, else ``()``.
    """

    def installed() -> tuple[str, ...]:
        return ("",) if importable(module) else ()

    def known() -> tuple[str, ...]:
        return ("",)

    return installed, known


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
        Solver options passed through to the solver (names as the solver spells them), except
        ``warm_start`` (bool), taken here: start each solve from the previous answer, where the solver can.

    Attributes
    ----------
    name : str
        The registry name (``"qpsolvers:daqp"``, ``"osqp"``, ``"casadi:qpoases"`` ...).
    build_s : float
        Set-up time, seconds, measured once.
    warm : bool
        Whether the backend warm-starts from its previous answer.
    A : numpy.ndarray
        The kept rows of ``qp.A`` (bound rows included), in the order of ``b`` and of ``lam`` in ``_solve``.
    general, bound_rows : numpy.ndarray
        Positions in the kept rows of the general rows and of the simple-bound rows.
    A_general : numpy.ndarray
        ``A[general]``: what a backend that takes bounds passes as rows (with ``b[general]``).
    """

    name = "external"
    warm = False

    def __init__(self, qp: ParametricQP, settings: Mapping[str, Any] | None = None) -> None:
        self.qp = qp
        self.settings = dict(settings or {})
        self.warm = bool(self.settings.pop("warm_start", self.warm))
        self.kept = np.array(qp.kept, dtype=int)
        self.dropped = np.array(qp.dropped, dtype=int)
        self.H = np.ascontiguousarray(qp.H)
        self.A = np.ascontiguousarray(qp.A[self.kept])
        self._n = qp.H.shape[0]
        self._fbq = np.vstack([qp.F_q, qp.B_q[self.kept]])  # [f; b] = _fbq x in one product
        self._dropped_violation = -qp.B_q[self.dropped]
        self._split_bounds(qp)
        t0 = time.perf_counter()
        self._setup()
        self.build_s = time.perf_counter() - t0
        self._first = True

    def _split_bounds(self, qp: ParametricQP) -> None:
        """Split the kept rows into simple bounds and general rows (see :meth:`box`)."""
        position = {int(row): i for i, row in enumerate(self.kept)}
        sides = qp.simple_bounds(position)
        lower, upper = (np.array([(position[row], var) for row, var in side], dtype=int).reshape(-1, 2)
                        for side in sides)
        is_bound = np.zeros(self.kept.size, dtype=bool)
        is_bound[lower[:, 0]] = is_bound[upper[:, 0]] = True
        self.general = np.flatnonzero(~is_bound)
        self.bound_rows = np.flatnonzero(is_bound)
        self.A_general = np.ascontiguousarray(self.A[self.general])
        self._up_rows, self._up_vars = upper[:, 0], upper[:, 1]
        self._lo_rows, self._lo_vars = lower[:, 0], lower[:, 1]
        # Two rows bounding one variable on one side: the tighter holds, and takes the multiplier.
        self._repeated = (np.unique(self._up_vars).size < self._up_vars.size
                          or np.unique(self._lo_vars).size < self._lo_vars.size)
        # The fast path (no repeats): [lb; ub] = sign * b[take], then the absent ones set to -+inf ...
        n = self._n
        take, sign = np.zeros(2 * n, dtype=int), np.ones(2 * n)
        take[self._lo_vars], sign[:n] = self._lo_rows, -1.0
        take[n + self._up_vars] = self._up_rows
        present = np.zeros(2 * n, dtype=bool)
        present[self._lo_vars] = present[n + self._up_vars] = True
        self._box_take, self._box_sign = take, sign
        self._box_absent = np.flatnonzero(~present)
        self._box_fill = np.where(self._box_absent < n, -np.inf, np.inf)
        # ... and the kept rows' multipliers = [lam_general; max(z, 0); max(-z, 0)][source].
        source = np.zeros(self.kept.size, dtype=int)
        source[self.general] = np.arange(self.general.size)
        source[self._up_rows] = self.general.size + self._up_vars
        source[self._lo_rows] = self.general.size + n + self._lo_vars
        self._lam_source = source

    @property
    def has_bounds(self) -> bool:
        """Whether any kept row is a simple bound."""
        return self.bound_rows.size > 0

    def box(self, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The simple bounds ``lb <= u <= ub`` (length n, +-inf where absent) for the kept rows' ``b``.

        Parameters
        ----------
        b : numpy.ndarray
            Right-hand sides of the kept rows (the ``b`` of ``_solve``).

        Returns
        -------
        lb, ub : numpy.ndarray
            The tightest bound on each input from its bound rows (new arrays each call; they may be two
            halves of one buffer).
        """
        if self._repeated:
            lb = np.full(self._n, -np.inf)
            ub = np.full(self._n, np.inf)
            np.minimum.at(ub, self._up_vars, b[self._up_rows])
            np.maximum.at(lb, self._lo_vars, -b[self._lo_rows])
            return lb, ub
        both = b.take(self._box_take)
        both *= self._box_sign
        if self._box_absent.size:
            both[self._box_absent] = self._box_fill
        return both[: self._n], both[self._n :]

    def crossed(self, b: np.ndarray) -> bool:
        """Whether some input's lower bound exceeds its upper one (no input meets the bound rows).

        For solvers that would raise on, or wrongly report as solved, a box with ``lb > ub``.
        """
        if not (self._up_rows.size and self._lo_rows.size):
            return False
        lb, ub = self.box(b)
        return bool(np.any(lb > ub))

    def failure(self, message: str) -> Answer:
        """The answer of a solve that was not attempted: NaN inputs, no multipliers, failed."""
        return np.full(self._n, np.nan), None, False, None, message

    def kept_multipliers(self, b: np.ndarray, lam_general: np.ndarray | None, z_box: np.ndarray | None
                         ) -> np.ndarray:
        """Multipliers of the kept rows from the general rows' and the signed box multipliers.

        Parameters
        ----------
        b : numpy.ndarray
            Right-hand sides of the kept rows (to tell which of repeated bound rows is the tight one).
        lam_general : numpy.ndarray or None
            One multiplier ``>= 0`` per general row (None: no general rows).
        z_box : numpy.ndarray or None
            One signed multiplier per input: ``> 0`` when its upper bound is active, ``< 0`` for the lower
            (stationarity ``H u + f + A_general' lam + z_box = 0``). None: no bounds.

        Returns
        -------
        numpy.ndarray
            The upper-bound row (``sign = +1``) gets ``max(z, 0)``, the lower-bound row ``max(-z, 0)``.
        """
        z = None if z_box is None or not self.has_bounds else np.asarray(z_box, dtype=float).reshape(-1)
        if z is not None and not self._repeated:
            general = (np.zeros(self.general.size) if lam_general is None
                       else np.asarray(lam_general, dtype=float).reshape(-1))
            return np.concatenate((general, np.maximum(z, 0.0), np.maximum(-z, 0.0))).take(self._lam_source)
        lam = np.zeros(self.kept.size)
        if lam_general is not None and self.general.size:
            lam[self.general] = np.asarray(lam_general, dtype=float).reshape(-1)
        if z is None:
            return lam
        up, lo = np.maximum(z, 0.0), np.maximum(-z, 0.0)
        lb, ub = self.box(b)
        for rows, vars_, bound, value, side in ((self._up_rows, self._up_vars, ub, up, 1.0),
                                                (self._lo_rows, self._lo_vars, lb, lo, -1.0)):
            taken = np.zeros(self._n, dtype=bool)
            for row, var in zip(rows, vars_, strict=True):
                if not taken[var] and side * b[row] == bound[var]:
                    lam[row] = value[var]
                    taken[var] = True
        return lam

    def _setup(self) -> None:
        """Build what can be built once (factorisations, solver objects)."""

    def _solve(self, x: np.ndarray, f: np.ndarray, b: np.ndarray) -> Answer:
        raise NotImplementedError

    def own_call(self, x: np.ndarray) -> Callable[[], object]:
        """The solver's own call on the QP of ``x``, its arguments already in the solver's form.

        What ``gmt-mpc bench qp`` times as ``solver_us``: nothing of this package runs inside the returned
        function. The default is the whole :meth:`_solve` (a backend with no cheaper own call).
        """
        fb = self._fbq @ x
        f, b = fb[: self._n], fb[self._n :]
        return lambda: self._solve(x, f, b)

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
        broken = False
        if self.kept.size:
            g = self.A @ u - b
            scale = np.abs(b)
            scale += 1.0
            active = tuple(self.kept[np.abs(g) <= ACTIVE_TOL * scale].tolist())
            slack = max(float(g.max()), 0.0)
            # "solved" with a kept row broken beyond the validation tolerance is no solution
            broken = not (g <= VALIDATION_TOL * scale).all()
        if self.dropped.size:
            slack_dropped = max(float((self._dropped_violation @ x).max()), 0.0)
            slack = max(slack, slack_dropped)
        if not ok or broken:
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
