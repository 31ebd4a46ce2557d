"""The NLP solvers of the ``nmpc-fov`` vehicle by name, with warm start, a deadline and an optional cached JIT.

Names (``nmpc.solver``):

* ``"ipopt"``: CasADi's interface to IPOPT, exact Hessian;
* ``"sqpmethod:<qp>"``: CasADi's SQP with the Hessian of :attr:`FovOCP.hess_lag`, its QP
  subproblems solved by the CasADi ``conic`` plugin ``<qp>``. ``<qp>`` is a plugin name (``qrqp``,
  ``osqp``...) or a QP-backend name of :mod:`gmt_mpc.qp.registry` that has one (``osqp``, ``daqp``,
  ``casadi:<plugin>``, ``qpsolvers:<solver>`` where CasADi has a plugin of that name), so that swapping
  QP backends applies to the SQP too;
* ``"sqp-rti:<qp>"``: the real-time iteration (acados' ``SQP_RTI``): one SQP step per guidance
  step from the shifted previous plan, its QP solved by the conic plugin ``<qp>`` (:class:`RealTimeIteration`);
* ``"fatrop"``: a known name, refused for this OCP with the reason (:data:`REFUSED`).

On every guidance step the solver starts from the shifted previous solution (primal, and the multipliers
for the SQPs), rotated to the current yaw (the plan is in the yaw frame, :mod:`.ocp`). The fallback chain
(:class:`NMPCSolver`, counted by :class:`Outcome`): a failed solve (the solver's own success flag, or an
exception) is retried by the fallback solvers, in order, while the deadline has not passed (``sqp-rti``
first retries its QP on a fresh solver itself); a step with no answer in time applies the shifted previous
plan while it is at most ``max_age`` steps old, and the safe input after that.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import re
import subprocess
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .. import stops
from ..errors import BackendUnavailableError, SolverError, UnknownNameError
from ..qp import casadi_backend
from ..qp.base import silent_stdout
from . import Outcome
from .ocp import ROWS, FovOCP, inputs_of

NLP_SOLVERS = ("ipopt", "sqpmethod", "sqp-rti", "fatrop")
#: The names that take a QP plugin after the colon.
WITH_QP = ("sqpmethod", "sqp-rti")
#: Conic options for this problem beyond quietness: qpOASES starting with the bounds active (its default)
#: meets a degenerate working set (its "TQ factorisation" failure) from far starts, where the slacks' and
#: ``w_z``'s bounds are active together; started inactive, it solves them.
QP_OPTIONS: dict[str, dict[str, Any]] = {"qpoases": {"initialStatusBounds": "inactive"}}
#: QP-backend families of gmt_mpc.qp whose solver CasADi also has as a conic plugin of the same name.
_SAME_NAME = ("osqp", "daqp")
#: Conic plugins refused as an NLP solver's QP, with the reason (found by a review of this OCP).
UNSUITABLE: dict[tuple[str, str], str] = {
    ("sqpmethod", "superscs"): "its QPs from sqpmethod never return here (a run that ignores Ctrl-C and SIGTERM)",
    ("sqpmethod", "hpipm"): "it needs the OCP's stage structure, which this formulation does not give",
    ("sqp-rti", "hpipm"): "it needs the OCP's stage structure, which this formulation does not give",
}


#: NLP solvers refused for this OCP, with the reason (docs/nmpc.md, "Solvers"; tests/test_nmpc.py shows both).
REFUSED: dict[str, str] = {
    "fatrop": ("the OCP is condensed (no state variables), so fatrop's structure_detection='auto' finds no "
               "stages (it needs the dynamics as equality constraints), and as one dense stage it did not "
               "converge where the footprint binds (3 of 3 such states in 1000 iterations, the exact penalty's "
               "multipliers reaching nmpc.slack_penalty); use 'ipopt' or 'sqpmethod:<qp>'"),
}


def qp_plugin(name: str, key: str = "nmpc.solver") -> str:
    """The CasADi conic plugin behind a QP name (a plugin name or a :mod:`gmt_mpc.qp` backend name); ``key``
    names the setting in the errors."""
    family, _, solver = name.partition(":")
    if family == "casadi" or (family == "qpsolvers" and solver in casadi_backend.PLUGINS):
        plugin = solver
    elif not solver and (family in _SAME_NAME or family in casadi_backend.PLUGINS):
        plugin = family
    else:
        raise UnknownNameError(f"{key}'s QP ({name!r}) has no CasADi conic plugin; use one of "
                               f"{', '.join(casadi_backend.PLUGINS)} (or 'casadi:<plugin>')")
    if plugin not in casadi_backend.PLUGINS:
        raise UnknownNameError(f"{key}'s QP ({name!r}): {plugin!r} is not a CasADi conic plugin gmt-mpc "
                               f"drives; use one of {', '.join(casadi_backend.PLUGINS)}")
    return plugin


def parse(solver: str, key: str = "nmpc.solver") -> tuple[str, str | None]:
    """``(nlp_solver, qp_plugin or None)`` of a name; a one-line :class:`UnknownNameError` naming ``key`` if it
    is none."""
    nlp, colon, qp = solver.partition(":")
    if nlp not in NLP_SOLVERS or (nlp in WITH_QP) != bool(qp) or (colon and not qp):  # 'ipopt:' too
        raise UnknownNameError(f"{key} ({solver!r}) must be 'ipopt', 'sqpmethod:<qp>' or "
                               f"'sqp-rti:<qp>' with <qp> a CasADi conic plugin ({', '.join(casadi_backend.PLUGINS)})")
    if nlp in REFUSED:
        raise UnknownNameError(f"{key} ({solver!r}) cannot solve this OCP: {REFUSED[nlp]}")
    plugin = qp_plugin(qp, key) if qp else None
    if plugin is not None and (nlp, plugin) in UNSUITABLE:
        raise UnknownNameError(f"{key} ({solver!r}) cannot use {plugin!r}: {UNSUITABLE[nlp, plugin]}")
    return nlp, plugin


def check(solver: str, key: str = "nmpc.solver") -> None:
    """Raise a one-line error naming ``key`` unless ``solver`` is a valid name whose plugins load and solve
    here."""
    nlp, qp = parse(solver, key)
    if qp is not None and qp not in casadi_backend.installed():
        raise BackendUnavailableError(f"{key} ({solver!r}): the QP {qp!r}: {casadi_backend.missing(qp)}")
    if nlp not in WITH_QP and nlp not in nlp_installed():
        raise BackendUnavailableError(f"{key} ({solver!r}): CasADi's {nlp!r} plugin does not load or "
                                      "solve a probe NLP here")


@functools.cache
def nlp_installed() -> tuple[str, ...]:
    """The NLP plugins (other than sqpmethod and :data:`REFUSED`) that load and solve a tiny bounded NLP here."""
    x = ca.SX.sym("x", 2)
    out = []
    with silent_stdout():
        for name in (n for n in NLP_SOLVERS if n not in WITH_QP and n not in REFUSED):
            try:
                opts = _base_options(name, None, 50, 1e-8)
                s = ca.nlpsol("probe", name, {"x": x, "f": ca.sumsqr(x - 1), "g": x[0] + x[1]}, opts)
                res = s(x0=0, lbx=-5, ubx=5, lbg=-ca.inf, ubg=1.0)
                if s.stats()["success"] and np.allclose(np.array(res["x"]).ravel(), 0.5, atol=1e-5):
                    out.append(name)
            except Exception:  # a plugin missing or broken here is simply not offered
                continue
    return tuple(out)


def _base_options(nlp: str, qp: str | None, max_iter: int, tol: float) -> dict[str, Any]:
    """Quiet options with the iteration cap and tolerance (the solver's own names)."""
    if nlp == "ipopt":
        return {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "max_iter": max_iter, "tol": tol}}
    assert qp is not None
    return {"print_time": False, "print_iteration": False, "print_header": False, "print_status": False,
            "max_iter": max_iter, "tol_pr": tol, "tol_du": tol, "qpsol": qp,
            "qpsol_options": _qp_options(qp)}


def _qp_options(plugin: str) -> dict[str, Any]:
    """The conic plugin's options here: no exception on failure (it is counted), quiet, :data:`QP_OPTIONS`."""
    return {"error_on_fail": False, **casadi_backend.QUIET.get(plugin, {}), **QP_OPTIONS.get(plugin, {})}


def _merge(opts: dict[str, Any], settings: Mapping[str, Any]) -> dict[str, Any]:
    """``settings`` over ``opts``; a dict-valued setting is merged into the default table of that name."""
    out = dict(opts)
    for key, val in settings.items():
        out[key] = {**out[key], **val} if isinstance(val, dict) and isinstance(out.get(key), dict) else val
    return out


def cache_dir() -> Path:
    """Where compiled NLPs are kept: ``$GMT_MPC_CACHE`` or ``~/.cache/gmt-mpc``."""
    return Path(os.environ.get("GMT_MPC_CACHE", Path.home() / ".cache" / "gmt-mpc")) / "nmpc"


def compiled(solver: ca.Function) -> str:
    """The NLP's functions (objective, constraints and their derivatives) as a shared library, compiled once
    per content: the C source's hash names the file, so a second build of the same problem reuses it."""
    folder = cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    name = f"nmpc_src_{os.getpid()}"
    cwd = os.getcwd()
    try:  # CasADi writes the file into the working directory
        os.chdir(folder)
        solver.generate_dependencies(f"{name}.c", {"with_header": False})
    finally:
        os.chdir(cwd)
    src = folder / f"{name}.c"
    lib = folder / f"nmpc_{hashlib.sha256(src.read_bytes()).hexdigest()[:16]}.so"
    if not lib.exists():
        part = folder / f"{name}.so"
        cc = os.environ.get("CC", "cc")
        subprocess.run([cc, "-O2", "-fPIC", "-shared", str(src), "-o", str(part), "-lm"], check=True,
                       capture_output=True)
        os.replace(part, lib)  # atomic: a concurrent build sees the whole library or none
    src.unlink()
    return str(lib)


@dataclass
class Move:
    """One guidance step's answer: the applied input, its outcome, the solve time and iterations."""

    u: np.ndarray  #: [f, phi, theta] applied
    outcome: Outcome
    solve_us: float
    iterations: int
    #: ``|x_new - x_start|_inf`` of the step (the real-time iteration's convergence error; NaN for others)
    step_norm: float = math.nan


class Deadline(ca.Callback):
    """The step's deadline, shared by every solver of a chain: ``t_end`` (``time.perf_counter()`` seconds).

    As CasADi's ``iteration_callback`` (an :func:`casadi.nlpsol` option of every NLP plugin; CasADi 3.8's
    ``sqpmethod`` has no time limit of its own) it stops IPOPT and ``sqpmethod`` at the first iteration that
    ends after ``t_end`` (a nonzero return is CasADi's ``User_Requested_Stop``, a failed solve): a late
    solve overruns by at most one iteration. The real-time iteration's one QP is not cut
    (:meth:`RealTimeIteration.solve_qp` only skips its retry once ``t_end`` has passed). Its inputs, nlpsol's
    outputs, are declared empty (CasADi then passes none), so a call costs about 10-20 us.

    A signal's handler runs at the next Python code, which during a solve is this callback, and CasADi
    swallows the KeyboardInterrupt it raises: raised in :meth:`eval_buffer`, it is caught there
    (:attr:`stopped`) and the solve stopped; raised in SWIG's code around it, IPOPT returns
    ``NonIpopt_Exception_Thrown`` and ``sqpmethod`` raises a RuntimeError naming it; raised as
    :meth:`eval_buffer` is entered, IPOPT stops as asked by the callback (:func:`interrupted` reads the
    stop's record). :meth:`NMPCSolver._attempts` raises KeyboardInterrupt again in each case.
    """

    def __init__(self) -> None:
        ca.Callback.__init__(self)
        self.t_end = math.inf
        self.stopped = False  #: a stop signal's KeyboardInterrupt was caught in the callback since the last take
        self.construct("nmpc_deadline", {})

    def take_stop(self) -> bool:
        """Whether a stop signal arrived in the callback since the last call (and forget it)."""
        stopped, self.stopped = self.stopped, False
        return stopped

    def passed(self) -> bool:
        return time.perf_counter() > self.t_end

    def get_n_in(self) -> int:
        return int(ca.nlpsol_n_out())

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return str(ca.nlpsol_out(i))

    def get_name_out(self, i: int) -> str:
        return "stop"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity(0, 0)

    def has_eval_buffer(self) -> bool:
        return True

    def eval_buffer(self, arg: Sequence[Any], res: Sequence[Any]) -> int:
        """Writes 1 (stop) once the deadline has passed or a stop signal arrived (the buffer form: no
        matrices built per call)."""
        try:
            memoryview(res[0]).cast("d")[0] = float(self.passed())
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM (gmt_mpc.stops): stop the solve, then the run
            self.stopped = True
            memoryview(res[0]).cast("d")[0] = 1.0
        return 0


class RealTimeIteration:
    """One SQP step per call (acados' ``SQP_RTI``), with :func:`casadi.nlpsol`'s call signature.

    The QP at the start ``x0`` and multipliers ``lam_g0`` (:attr:`FovOCP.qp_data`): the cost and every row but
    the roll and thrust rows exactly (quadratic and linear in the lifted variables), those linearised at
    ``x0``, the Hessian the cost's plus the thrust rows' curvature (positive definite). The tangent plane of
    the thrust ball lets a step overshoot ``|w| <= f_max``; such rows are pulled back radially onto the
    ball, which keeps the tilt rows (homogeneous in ``w``) and ``w_z >= f_min`` (``w_z / |w|`` is at least
    the cosines of the tilt limits).
    Its sparsity is fixed, so the conic plugin is built once, and again only after a failed QP
    (:meth:`solve_qp`). Started from the shifted previous plan, the
    iteration's error along a trajectory is the step it takes (``stats()["step_norm"]``): it is zero at the
    NLP's solution, and one step is the solution itself whenever the nonlinear rows are inactive.

    Parameters
    ----------
    ocp : FovOCP
    plugin : str
        A CasADi conic plugin.
    settings : mapping
        The plugin's own options, merged over the quiet defaults.
    deadline : Deadline, optional
        Once it has passed, a failed QP is not retried.
    """

    def __init__(self, ocp: FovOCP, plugin: str, settings: Mapping[str, Any], deadline: Deadline | None = None
                 ) -> None:
        self.deadline = deadline
        self.qp_data, self.P, self.f_max = ocp.qp_data, ocp.P, ocp.limits.f_max
        self._sparsity = {"h": ocp.qp_data.sparsity_out("h"), "a": ocp.qp_data.sparsity_out("a")}
        self._plugin, self._opts = plugin, _merge(_qp_options(plugin), settings)
        self.conic = self._fresh()
        self._stats: dict[str, Any] = {}

    def _fresh(self) -> ca.Function:
        """A new conic solver: new memory, so no hot start from an earlier QP."""
        with silent_stdout():
            return ca.conic("nmpc_rti", self._plugin, self._sparsity, self._opts)

    def _solve(self, qp: dict[str, Any]) -> tuple[dict[str, Any], bool]:
        try:
            res = self.conic(**qp)
        except RuntimeError as exc:
            casadi_backend.give_back_sigint(exc, self.conic.stats())
            raise
        ok = bool(self.conic.stats().get("success", False)) and bool(np.all(np.isfinite(np.array(res["x"]))))
        return res, ok

    def solve_qp(self, qp: dict[str, Any]) -> tuple[dict[str, Any], bool, bool]:
        """``(result, success, retried)`` of one QP (``conic``'s arguments), retried once on a fresh solver.

        CasADi's qpOASES hot-starts every call from the previous QP and never starts afresh after a failed
        one, so a single failure (a "TQ factorisation" in the homotopy between two QPs that differ much) made
        every later call fail ("previous QP is not solved"): on a failure the same QP is solved again by a
        new solver, from a cold start (docs/nmpc.md, "The fallback chain").
        """
        res, ok = self._solve(qp)
        if ok or (self.deadline is not None and self.deadline.passed()):
            return res, ok, False
        self.conic = self._fresh()
        res, ok = self._solve(qp)
        return res, ok, True

    def __call__(self, *, x0: np.ndarray, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, ubg: np.ndarray,
                 lam_x0: np.ndarray, lam_g0: np.ndarray) -> dict[str, Any]:
        h, g, a, uba = self.qp_data(x0, p, lam_g0)
        res, ok, retried = self.solve_qp({"h": h, "g": g, "a": a, "lba": -ca.inf, "uba": uba, "lbx": lbx, "ubx": ubx,
                                          "x0": x0, "lam_x0": lam_x0, "lam_a0": lam_g0})
        x = np.array(res["x"]).ravel()
        w = x[: 3 * self.P].reshape(self.P, 3)  # a view: the rows pulled back onto the thrust ball in place
        w *= np.minimum(1.0, self.f_max / np.maximum(np.linalg.norm(w, axis=1), 1e-12))[:, None]
        self._stats = {"success": ok, "iter_count": 1, "retried": retried, "step_norm": float(np.max(np.abs(x - x0)))}
        return {"x": x, "lam_x": res["lam_x"], "lam_g": res["lam_a"]}

    def stats(self) -> dict[str, Any]:
        return self._stats


class NMPCSolver:
    """A :class:`FovOCP` solved by name, receding horizon, with the fallback chain of the module docstring.

    Parameters
    ----------
    ocp : FovOCP
    solver : str
        A name (module docstring).
    settings : mapping
        The solver's own options, merged over the quiet defaults (``{"ipopt": {"mu_init": 1e-3}}``; for
        ``sqp-rti`` the conic plugin's). Not given to the fallback solvers.
    deadline_s : float
        A step whose solves take longer is not applied (the shifted previous plan is); IPOPT and sqpmethod
        are cut at it (:class:`Deadline`). Read at each step, so it may be changed between steps.
    max_iter : int
        (``sqp-rti``: one iteration by definition; ignored.)
    tol : float
    jit : bool
        Compile the NLP's functions to C (:func:`compiled`, cached by content; not for ``sqp-rti``, whose
        one function is small).
    fallback : sequence of str
        Solvers tried in order after a failed solve (not after a late one), from the same start, while the
        deadline has not passed.
    max_age : int, optional
        The oldest shifted plan applied (steps since it was solved; default ``P - 1``, its last input).
    safe : callable, optional
        ``p -> [f, phi, theta]``: the input applied when the plan is older (default: hover thrust, level).
    """

    def __init__(self, ocp: FovOCP, solver: str, settings: Mapping[str, Any], deadline_s: float, max_iter: int,
                 tol: float, jit: bool = False, fallback: Sequence[str] = (), max_age: int | None = None,
                 safe: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        self.ocp, self.name, self.deadline_s = ocp, solver, deadline_s
        if parse(solver)[0] == "sqp-rti" and jit:
            raise SolverError(f"nmpc.jit (true) applies to the NLP solvers, not to nmpc.solver ({solver!r})")
        #: the step's deadline, which cuts every solver of the chain (:class:`Deadline`)
        self.deadline = Deadline()
        #: ``(callable with nlpsol's signature, takes multipliers)`` of the solver, then of each fallback
        self.chain = [_build(ocp, name, settings if k == 0 else {}, self.deadline, max_iter, tol,
                             jit and parse(name)[0] != "sqp-rti", "nmpc.fallback" if k else "nmpc.solver")
                      for k, name in enumerate([solver, *fallback])]
        self.solver = self.chain[0][0]
        P = ocp.P
        self.max_age = P - 1 if max_age is None else max_age
        self.safe = safe if safe is not None else (lambda _p: inputs_of(ocp.hover))
        self.age = 0  #: guidance steps since the plan was solved
        self.plan = np.tile(ocp.hover, (P, 1))  #: yaw-frame thrust vectors; row 0 is applied at the coming step
        self.psi = 0.0  #: the yaw the plan's frame is at
        self.slack = np.zeros((P, 2))
        self.lam_x = np.zeros(ocp.nx)
        self.lam_g = np.zeros(ROWS * P)
        self.last_x = ocp.guess(self.plan)  #: the last accepted solution (thrust vectors then slacks)

    def _attempts(self, p: np.ndarray) -> tuple[dict[str, Any] | None, dict[str, Any], int, bool]:
        """The chain from the shifted plan: ``(result, its stats, iterations, recovered)``; ``result`` None if
        none solved (a fallback is not started once the deadline has passed)."""
        ocp = self.ocp
        x0 = np.concatenate([self.plan.reshape(-1), self.slack.reshape(-1)])
        args: dict[str, Any] = {"x0": x0, "p": p, "lbx": ocp.lbx, "ubx": ocp.ubx, "ubg": ocp.ubg}
        iterations = -1
        since = stops.stops_received()
        for k, (solver, dual) in enumerate(self.chain):
            if k and self.deadline.passed():
                break
            try:
                with np.errstate(all="ignore"):
                    res = solver(**(dict(args, lam_x0=self.lam_x, lam_g0=self.lam_g) if dual else args))
                stats = solver.stats()
            except RuntimeError as exc:  # CasADi raises on NaN in the problem's functions (a NaN parameter)...
                if self.deadline.take_stop() or interrupted(exc, since):  # ...and on a stop signal: stop the run
                    raise KeyboardInterrupt from exc
                continue
            if self.deadline.take_stop() or interrupted(stats, since):
                raise KeyboardInterrupt
            iterations = max(iterations, 0) + int(stats.get("iter_count", 0))
            if stats.get("success", False):
                return res, stats, iterations, k > 0 or bool(stats.get("retried", False))
        return None, {}, iterations, False

    def step(self, p: np.ndarray) -> Move:
        """Solve for parameter ``p`` (:data:`~gmt_mpc.nmpc.ocp.N_PARAM` values) and advance the plan one step."""
        ocp = self.ocp
        psi = float(p[12])
        if math.isfinite(psi) and psi != self.psi:  # the shifted plan in the new yaw frame
            self.plan = _rotated(self.plan, self.psi - psi)
            self.psi = psi
        t0 = time.perf_counter()
        self.deadline.t_end = t0 + self.deadline_s
        res, stats, iterations, recovered = self._attempts(p)
        us = (time.perf_counter() - t0) * 1e6
        if us > self.deadline_s * 1e6:  # late whatever it returned (an NLP solver is cut at the deadline)
            outcome = Outcome.LATE
        elif res is None:
            outcome = Outcome.FAILED
        else:
            outcome = Outcome.RECOVERED if recovered else Outcome.OK
        if outcome.solved:
            assert res is not None
            x = np.array(res["x"]).ravel()
            self.last_x = x
            self.plan = x[: 3 * ocp.P].reshape(ocp.P, 3)
            self.slack = x[3 * ocp.P:].reshape(ocp.P, 2)
            self.lam_x = _shift(np.array(res["lam_x"]).ravel(), ocp.P, (3, 2))
            self.lam_g = _shift(np.array(res["lam_g"]).ravel(), ocp.P, (ROWS,))
            self.age = 0
        else:
            self.age += 1
        if self.age <= self.max_age:
            u = inputs_of(self.plan[0])
        else:  # the plan is too old to use (docs/nmpc.md, "Fallback")
            u = np.asarray(self.safe(p), dtype=float)
            outcome = Outcome.LATE_SAFE if outcome == Outcome.LATE else Outcome.FAILED_SAFE
        self.plan = np.vstack([self.plan[1:], self.plan[-1:]])  # the shifted plan: next step's start
        self.slack = np.vstack([self.slack[1:], self.slack[-1:]])
        return Move(u, outcome, us, iterations, float(stats.get("step_norm", math.nan)))


def interrupted(failure: RuntimeError | Mapping[str, Any], since: int = 0) -> bool:
    """Whether a solve's exception or stats are CasADi's report of a stop signal (Ctrl-C, SIGTERM) whose
    KeyboardInterrupt was raised inside the solve: a stop recorded under
    :func:`gmt_mpc.stops.stopping_on_signals` after the first ``since`` (whatever the solver made of its
    KeyboardInterrupt; a stop a caller caught before the solve and went on from does not count), a
    RuntimeError naming it, or IPOPT's ``NonIpopt_Exception_Thrown``, which only an exception raised in
    the :class:`Deadline` callback (the one Python code of a solve) gives here.

    The record matters: a KeyboardInterrupt raised as the callback is entered, before its ``try``, is taken
    by CasADi for the callback's error and ends IPOPT's solve as a plain ``User_Requested_Stop``; without
    the record the step counted as failed and the run went on (CI, tests/test_nmpc_interrupt.py).
    """
    if stops.stops_received() > since:
        return True
    if isinstance(failure, RuntimeError):
        return "KeyboardInterrupt" in str(failure)
    return failure.get("return_status") == "NonIpopt_Exception_Thrown"


def _build(ocp: FovOCP, solver: str, settings: Mapping[str, Any], deadline: Deadline, max_iter: int, tol: float,
           jit: bool, key: str) -> tuple[Any, bool]:
    """One solver of the chain by name: ``(callable with nlpsol's signature, whether it takes multipliers)``;
    a one-line :class:`SolverError` naming ``key`` if it cannot be built."""
    check(solver, key)
    nlp, qp = parse(solver, key)
    try:
        with silent_stdout():
            if nlp == "sqp-rti":
                assert qp is not None
                return RealTimeIteration(ocp, qp, settings, deadline), True
            opts = _options(ocp, nlp, qp, settings, max_iter, tol)
            source = compiled(ca.nlpsol("nmpc", nlp, ocp.nlp, opts)) if jit else ocp.nlp
            return ca.nlpsol("nmpc", nlp, source, {**opts, "iteration_callback": deadline}), nlp in WITH_QP
    except (RuntimeError, OSError, subprocess.CalledProcessError) as exc:  # e.g. hpipm wants stage structure
        found = re.findall(r"\.cpp:\d+: (.+)", str(exc))  # CasADi's innermost message last
        why = found[-1] if found else (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise SolverError(f"{key} ({solver!r}) could not be built with these settings: {why}") from None


def _options(ocp: FovOCP, nlp: str, qp: str | None, settings: Mapping[str, Any], max_iter: int,
             tol: float) -> dict[str, Any]:
    """The nlpsol options of a name: quiet defaults, :attr:`FovOCP.hess_lag` for the SQP, then ``settings``
    (the deadline is :class:`Deadline`'s, added by :func:`_build`)."""
    opts = _base_options(nlp, qp, max_iter, tol)
    if nlp == "sqpmethod":
        opts["hess_lag"] = ocp.hess_lag
    return _merge(opts, settings)


def _rotated(plan: np.ndarray, angle: float) -> np.ndarray:
    """``R_z(angle)`` applied to each row: yaw-frame vectors at ``psi_old`` expressed at ``psi_old - angle``."""
    c, s = math.cos(angle), math.sin(angle)
    out = plan.copy()
    out[:, 0], out[:, 1] = c * plan[:, 0] - s * plan[:, 1], s * plan[:, 0] + c * plan[:, 1]
    return out


def _shift(values: np.ndarray, P: int, widths: tuple[int, ...]) -> np.ndarray:
    """Shift each block of per-stage values (stage-major, ``widths`` per stage) by one stage, last repeated."""
    out, start = [], 0
    for w in widths:
        block = values[start: start + w * P].reshape(P, w)
        out.append(np.vstack([block[1:], block[-1:]]).reshape(-1))
        start += w * P
    return np.concatenate(out)
