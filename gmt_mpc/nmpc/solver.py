"""The NLP solvers of the ``nmpc-fov`` vehicle by name, with warm start, a deadline and an optional cached JIT.

Names (``nmpc.solver``):

* ``"ipopt"``: CasADi's interface to IPOPT, exact Hessian;
* ``"sqpmethod:<qp>"``: CasADi's SQP with a Gauss-Newton Hessian (:meth:`FovOCP.gauss_newton`), its QP
  subproblems solved by the CasADi ``conic`` plugin ``<qp>``. ``<qp>`` is a plugin name (``qrqp``,
  ``osqp``...) or a QP-backend name of :mod:`gmt_mpc.qp.registry` that has one (``osqp``, ``daqp``,
  ``casadi:<plugin>``, ``qpsolvers:<solver>`` where CasADi has a plugin of that name), so that swapping
  QP backends applies to the SQP too;
* ``"fatrop"``: offered only where its plugin loads and solves a probe (:func:`check`).

On every guidance step the solver starts from the shifted previous solution (primal, and the multipliers
for the SQP). A solve that fails (the solver's own success flag, or an exception) or takes longer than the
deadline is not applied: the shifted previous plan is, and the step is counted (:class:`Outcome`).
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import re
import subprocess
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ..errors import BackendUnavailableError, SolverError, UnknownNameError
from ..qp import casadi_backend
from ..qp.base import silent_stdout
from . import Outcome
from .ocp import FovOCP

NLP_SOLVERS = ("ipopt", "sqpmethod", "fatrop")
#: QP-backend families of gmt_mpc.qp whose solver CasADi also has as a conic plugin of the same name.
_SAME_NAME = ("osqp", "daqp")


def qp_plugin(name: str) -> str:
    """The CasADi conic plugin behind a QP name (a plugin name or a :mod:`gmt_mpc.qp` backend name)."""
    family, _, solver = name.partition(":")
    if family == "casadi" or (family == "qpsolvers" and solver in casadi_backend.PLUGINS):
        plugin = solver
    elif not solver and (family in _SAME_NAME or family in casadi_backend.PLUGINS):
        plugin = family
    else:
        raise UnknownNameError(f"nmpc.solver's QP ({name!r}) has no CasADi conic plugin; use one of "
                               f"{', '.join(casadi_backend.PLUGINS)} (or 'casadi:<plugin>')")
    if plugin not in casadi_backend.PLUGINS:
        raise UnknownNameError(f"nmpc.solver's QP ({name!r}): {plugin!r} is not a CasADi conic plugin gmt-mpc "
                               f"drives; use one of {', '.join(casadi_backend.PLUGINS)}")
    return plugin


def parse(solver: str) -> tuple[str, str | None]:
    """``(nlp_solver, qp_plugin or None)`` of a name; a one-line :class:`UnknownNameError` if it is none."""
    nlp, _, qp = solver.partition(":")
    if nlp not in NLP_SOLVERS or (nlp == "sqpmethod") != bool(qp):
        raise UnknownNameError(f"nmpc.solver ({solver!r}) must be 'ipopt', 'fatrop' or 'sqpmethod:<qp>' with <qp> "
                               f"a CasADi conic plugin ({', '.join(casadi_backend.PLUGINS)})")
    return nlp, qp_plugin(qp) if qp else None


def check(solver: str) -> None:
    """Raise a one-line error unless ``solver`` is a valid name whose plugins load and solve here."""
    nlp, qp = parse(solver)
    if qp is not None and qp not in casadi_backend.installed():
        raise BackendUnavailableError(f"nmpc.solver ({solver!r}): the CasADi conic plugin {qp!r} "
                                      f"{casadi_backend.missing(qp)}")
    if nlp != "sqpmethod" and nlp not in nlp_installed():
        raise BackendUnavailableError(f"nmpc.solver ({solver!r}): CasADi's {nlp!r} plugin does not load or "
                                      "solve a probe NLP here")


@functools.cache
def nlp_installed() -> tuple[str, ...]:
    """The NLP plugins (other than sqpmethod) that load and solve a tiny bounded NLP here."""
    x = ca.SX.sym("x", 2)
    out = []
    with silent_stdout():
        for name in ("ipopt", "fatrop"):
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
    if nlp == "fatrop":
        return {"print_time": False, "structure_detection": "none", "fatrop": {"print_level": 0,
                                                                              "max_iter": max_iter, "tol": tol}}
    assert qp is not None
    return {"print_time": False, "print_iteration": False, "print_header": False, "print_status": False,
            "max_iter": max_iter, "tol_pr": tol, "tol_du": tol, "qpsol": qp,
            "qpsol_options": {"error_on_fail": False, **casadi_backend.QUIET.get(qp, {})}}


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


class NMPCSolver:
    """A :class:`FovOCP` solved by name, receding horizon.

    Parameters
    ----------
    ocp : FovOCP
    solver : str
        A name (module docstring).
    settings : mapping
        The solver's own options, merged over the quiet defaults (``{"ipopt": {"mu_init": 1e-3}}``).
    deadline_s : float
        A solve that takes longer is not applied (the shifted previous plan is).
    max_iter : int
    tol : float
    jit : bool
        Compile the NLP's functions to C (:func:`compiled`, cached by content).
    """

    def __init__(self, ocp: FovOCP, solver: str, settings: Mapping[str, Any], deadline_s: float, max_iter: int,
                 tol: float, jit: bool = False) -> None:
        check(solver)
        self.ocp, self.name, self.deadline_s = ocp, solver, deadline_s
        nlp, qp = parse(solver)
        opts = _base_options(nlp, qp, max_iter, tol)
        if nlp == "sqpmethod":
            opts["hess_lag"] = ocp.gauss_newton()
        if nlp == "ipopt" and math.isfinite(deadline_s):
            opts["ipopt"]["max_wall_time"] = max(deadline_s, 1e-6)  # no point in going on past it
        opts = _merge(opts, settings)
        self._dual = nlp == "sqpmethod"
        try:
            with silent_stdout():
                self.solver = ca.nlpsol("nmpc", nlp, ocp.nlp, opts)
                if jit:
                    self.solver = ca.nlpsol("nmpc", nlp, compiled(self.solver), opts)
        except (RuntimeError, OSError, subprocess.CalledProcessError) as exc:  # e.g. hpipm wants stage structure
            found = re.findall(r"\.cpp:\d+: (.+)", str(exc))  # CasADi's innermost message last
            why = found[-1] if found else (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise SolverError(f"nmpc.solver ({solver!r}) could not be built with these settings: {why}") from None
        P = ocp.P
        self.plan = np.tile(ocp.hover, (P, 1))  #: row 0 is applied at the coming step
        self.slack = np.zeros((P, 2))
        self.lam_x = np.zeros(ocp.nx)
        self.lam_g = np.zeros(4 * P)
        self.last_x = ocp.guess(self.plan)  #: the last accepted solution (inputs then slacks)

    def step(self, p: np.ndarray) -> Move:
        """Solve for parameter ``p`` (:data:`~gmt_mpc.nmpc.ocp.N_PARAM` values) and advance the plan one step."""
        ocp = self.ocp
        x0 = np.concatenate([self.plan.reshape(-1), self.slack.reshape(-1)])
        args: dict[str, Any] = {"x0": x0, "p": p, "lbx": ocp.lbx, "ubx": ocp.ubx, "ubg": ocp.ubg}
        if self._dual:
            args.update(lam_x0=self.lam_x, lam_g0=self.lam_g)
        t0 = time.perf_counter()
        try:
            with np.errstate(all="ignore"):
                res = self.solver(**args)
            us = (time.perf_counter() - t0) * 1e6
            stats = self.solver.stats()
            ok = bool(stats.get("success", False))
            iterations = int(stats.get("iter_count", -1))
        except RuntimeError:  # CasADi raises on NaN in the problem's functions, e.g. from a NaN parameter
            us, ok, iterations, res = (time.perf_counter() - t0) * 1e6, False, -1, None
        if us > self.deadline_s * 1e6:  # late whatever it returned (IPOPT stops itself at the deadline)
            outcome = Outcome.LATE
        elif not ok or res is None:
            outcome = Outcome.FAILED
        else:
            outcome = Outcome.OK
        if outcome == Outcome.OK:
            x = np.array(res["x"]).ravel()
            self.last_x = x
            self.plan = x[: 3 * ocp.P].reshape(ocp.P, 3)
            self.slack = x[3 * ocp.P:].reshape(ocp.P, 2)
            self.lam_x = _shift(np.array(res["lam_x"]).ravel(), ocp.P, (3, 2))
            self.lam_g = _shift(np.array(res["lam_g"]).ravel(), ocp.P, (4,))
        u = self.plan[0].copy()
        self.plan = np.vstack([self.plan[1:], self.plan[-1:]])  # the shifted plan: next step's start
        self.slack = np.vstack([self.slack[1:], self.slack[-1:]])
        return Move(u, outcome, us, iterations)


def _shift(values: np.ndarray, P: int, widths: tuple[int, ...]) -> np.ndarray:
    """Shift each block of per-stage values (stage-major, ``widths`` per stage) by one stage, last repeated."""
    out, start = [], 0
    for w in widths:
        block = values[start: start + w * P].reshape(P, w)
        out.append(np.vstack([block[1:], block[-1:]]).reshape(-1))
        start += w * P
    return np.concatenate(out)
