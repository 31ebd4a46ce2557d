"""CasADi's ``conic`` plugins as backends ``casadi:<plugin>``, each one CasADi Function from x to u.

``x = [e, lower]`` enters symbolically: ``f = F_q x`` and ``b = B_q x`` are part of the graph, so
:attr:`CasadiBackend.function` maps the error state (and bound) straight to the input sequence and the
multipliers. It is evaluated through a zero-copy ``FunctionBuffer``; the plugin's own success flag and
iteration count come from the buffer's stats. A plugin that reports failure gives status ``"failed"``,
with its answer kept, so that validation can tell a false alarm from a real failure. With
``warm_start=True`` the previous answer and multipliers go in as conic's ``x0``, ``lam_a0`` and ``lam_x0``
(whether a plugin uses them is the plugin's choice).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np

from ..stops import retake_sigint
from .base import Answer, ExternalBackend, silent_stdout
from .problem import ParametricQP

#: Plugins tried by :func:`installed` (hpipm needs the problem's structure, given below). fatrop also
#: loads here, but as a conic it printed its matrices on every call and gave wrong answers: left out.
PLUGINS = ("qpoases", "osqp", "daqp", "proxqp", "piqp", "highs", "qrqp", "ipqp", "hpipm", "superscs")

#: Options that only make each plugin quiet (tolerances stay the plugin's own unless settings say otherwise).
QUIET: dict[str, dict[str, Any]] = {
    "qpoases": {"printLevel": "none"},
    "osqp": {"osqp": {"verbose": False}},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
    "ipqp": {"print_iter": False, "print_header": False, "print_info": False},
    "highs": {"highs": {"output_flag": False}},
    "superscs": {"superscs": {"verbose": 0}},
}


def give_back_sigint(exc: RuntimeError, stats: Mapping[str, Any]) -> None:
    """Send SIGINT again if a plugin's error and ``stats`` say it took one: CasADi's OSQP plugin ends a solve
    that OSQP's own handler interrupted with a RuntimeError from ``osqp_solve`` and ``return_status``
    "interrupted" (:func:`gmt_mpc.stops.retake_sigint`; the stats of an error raised before the solve are
    the last solve's). SuperSCS reports no status: a Ctrl-C it takes is lost."""
    if "osqp_solve" in str(exc) and stats.get("return_status") == "interrupted":
        retake_sigint()


def _structure(plugin: str, n: int, m: int) -> dict[str, Any]:
    """hpipm solves optimal-control QPs: this QP is one stage with ``n`` inputs and ``m`` constraints."""
    if plugin == "hpipm":
        return {"N": 1, "nx": [0, 0], "nu": [n, 0], "ng": [m, 0]}
    return {}


def known() -> tuple[str, ...]:
    """Every plugin this family can drive, loadable here or not."""
    return PLUGINS


def missing(solver: str) -> str:
    """Why a known plugin is not offered here."""
    return "its CasADi plugin does not load here (it ships with CasADi's own builds; pip's casadi wheel may lack it)"


@functools.cache
def installed() -> tuple[str, ...]:
    """The plugins that load and solve a tiny QP here (probed once per process)."""
    out = []
    h, a = ca.DM([[2.0, 0.0], [0.0, 2.0]]), ca.DM([[1.0, 1.0]])
    with silent_stdout():
        for plugin in PLUGINS:
            try:
                opts = {"print_time": False, "error_on_fail": True, **QUIET.get(plugin, {}),
                        **_structure(plugin, 2, 1)}
                solver = ca.conic("probe", plugin, {"h": h.sparsity(), "a": a.sparsity()}, opts)
                solver(h=h, g=ca.DM([-2.0, -2.0]), a=a, lba=-ca.inf, uba=1.0)
                out.append(plugin)
            except Exception:  # a plugin that is missing or broken here is simply not offered
                continue
    return tuple(out)


class CasadiBackend(ExternalBackend):
    """One ``conic`` plugin. ``settings`` are the plugin's options; a dict-valued option (the solver's own
    table, e.g. ``{"osqp": {"eps_abs": 1e-9}}``) is merged into :data:`QUIET`'s."""

    def __init__(self, plugin: str, qp: ParametricQP, settings: Mapping[str, Any] | None = None) -> None:
        self.plugin = plugin
        self.name = f"casadi:{plugin}"
        super().__init__(qp, settings)

    def _setup(self) -> None:
        n, m = self.H.shape[0], self.general.size
        h = ca.DM(self.H)
        a = ca.DM(self.A_general) if m else ca.DM(1, n)
        opts: dict[str, Any] = {"print_time": False, "error_on_fail": False, **QUIET.get(self.plugin, {}),
                                **_structure(self.plugin, n, a.shape[0])}
        for key, val in self.settings.items():
            opts[key] = {**opts[key], **val} if isinstance(val, dict) and isinstance(opts.get(key), dict) else val
        with silent_stdout():
            solver = ca.conic(self.plugin, self.plugin, {"h": h.sparsity(), "a": a.sparsity()}, opts)
        fq, bq = self._fbq[:n], self._fbq[n:]
        x = ca.MX.sym("x", fq.shape[1])
        b = ca.mtimes(ca.DM(bq), x)  # the kept rows' b
        uba = b[self.general.tolist()] if m else ca.inf
        lbx, ubx = self._symbolic_box(b)
        starts = [ca.MX.sym("x0", n), ca.MX.sym("lam_a0", a.shape[0]), ca.MX.sym("lam_x0", n)] if self.warm else []
        warm = dict(zip(("x0", "lam_a0", "lam_x0"), starts, strict=True)) if self.warm else {}
        sol = solver(h=h, g=ca.mtimes(ca.DM(fq), x), a=a, lba=-ca.inf, uba=uba, lbx=lbx, ubx=ubx, **warm)
        #: e (and the bounds; warm: the previous answer) -> (u, the general rows' and the bounds' multipliers).
        self.function = ca.Function(f"qp_{self.plugin}", [x, *starts], [sol["x"], sol["lam_a"], sol["lam_x"]],
                                    ["x", *warm], ["u", "lam", "lam_x"])
        self._x = np.zeros(x.shape[0])
        self._u = np.zeros(n)
        self._lam = np.zeros(a.shape[0])
        self._lam_x = np.zeros(n)
        self._m = m
        self._buf, self._eval = self.function.buffer()
        self._buf.set_arg(0, memoryview(self._x))
        self._starts = [np.zeros(n), np.zeros(a.shape[0]), np.zeros(n)] if self.warm else []
        for i, start in enumerate(self._starts, 1):
            self._buf.set_arg(i, memoryview(start))
        self._buf.set_res(0, memoryview(self._u))
        self._buf.set_res(1, memoryview(self._lam))
        self._buf.set_res(2, memoryview(self._lam_x))

    def _call(self) -> None:
        """CasADi's call of the plugin on the bound buffers (warm: the answer kept as the next start)."""
        self._eval()
        if self._starts:
            for start, out in zip(self._starts, (self._u, self._lam, self._lam_x), strict=True):
                start[:] = out

    def own_call(self, x: np.ndarray) -> Any:
        """The CasADi Function's evaluation, ``x`` already in its input buffer."""
        self._x[:] = x
        return self._call

    def _symbolic_box(self, b: ca.MX) -> tuple[ca.MX | float, ca.MX | float]:
        """``lbx``, ``ubx`` from the bound rows of ``b`` (the tighter of two rows on one side; +-inf if none)."""
        if not self.has_bounds:
            return -ca.inf, ca.inf
        lower: list[Any] = [-ca.inf] * self._n
        upper: list[Any] = [ca.inf] * self._n
        for row, var in zip(self._up_rows.tolist(), self._up_vars.tolist(), strict=True):
            upper[var] = b[row] if isinstance(upper[var], float) else ca.fmin(upper[var], b[row])
        for row, var in zip(self._lo_rows.tolist(), self._lo_vars.tolist(), strict=True):
            lower[var] = -b[row] if isinstance(lower[var], float) else ca.fmax(lower[var], -b[row])
        return ca.vertcat(*lower), ca.vertcat(*upper)

    def _solve(self, x: np.ndarray, f: np.ndarray, b: np.ndarray) -> Answer:
        if self.crossed(b):  # conic raises on lbx > ubx; as rows it was an infeasible QP
            return self.failure("crossed bounds (lbx > ubx)")
        self._x[:] = x
        try:
            self._call()
        except RuntimeError as exc:
            give_back_sigint(exc, self._buf.stats())
            raise
        stats = self._buf.stats()
        ok = self._buf.ret() == 0 and bool(stats.get("success", False))
        lam = None
        if self.kept.size:
            lam = self.kept_multipliers(b, self._lam if self._m else None, self._lam_x if self.has_bounds else None)
        iterations = stats.get("iter_count")
        message = str(stats.get("return_status", "success" if ok else "failed"))
        known_iter = isinstance(iterations, int) and iterations >= 0  # plugins without a count give -1
        return self._u.copy(), lam, ok, iterations if known_iter else None, message


# -- the family interface (the same in every backend module; see gmt_mpc.qp.registry) ------------------
def make(solver: str, qp: ParametricQP, settings: Mapping[str, Any] | None) -> CasadiBackend:
    """The backend ``casadi:<solver>`` for ``qp``."""
    return CasadiBackend(solver, qp, settings)
