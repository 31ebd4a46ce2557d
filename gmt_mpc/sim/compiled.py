"""The compiled engine: one guidance period of every vehicle as one CasADi Function.

The graph holds, per vehicle, :func:`~gmt_mpc.sim.vehicle.guidance_law` built on CasADi symbols (the same
definitions the Python engine runs on floats: eq. 10, 9, 20/29, z_0, the reference filter, gamma, lambda,
the input bounds, eq. 52 and anti-windup), each loop's MPC with §4.2's decision rule, and the inner loop
(:func:`~gmt_mpc.sim.inner.period_function`), then the divergence test.

**The QP inside.** Each loop's eq. (50) is solved in the graph by explicit MPC over every critical region
of the QP (:func:`_enumeration`): the regions are built by the :class:`~gmt_mpc.qp.exact.ExactSolver` of
the same QP (its KKT maps, scaled checks and tolerance), so a region the graph takes is one the exact
solver accepts. The enumeration sits behind a ``Function.conditional``: it is evaluated only on the steps
where the closed form breaks a bound. When no region holds (the QP has no feasible point, the soft phase
is needed) or the QP has too many regions to enumerate, the graph raises a flag; Python then solves that
loop's QP with the exact solver (:class:`~gmt_mpc.mpc.ConstrainedMPC`) and evaluates the period again with
that command given (``override``). Those steps are counted (:attr:`SimResult.python_qp_steps`).

**Periods in chunks.** :data:`CHUNK` periods run in one call (``mapaccum``); a chunk stops being used at
the first period that raised a flag (an unresolved QP, or a divergence), which is then evaluated alone;
after a QP solved in Python the periods go one by one until :data:`ALONE` in a row needed none (such QPs
come in runs, and each would otherwise throw a chunk away).

**Compilation.** :mod:`gmt_mpc.sim.jit`: with a C compiler the graph is generated as C, compiled once and
cached on disk under a hash of the generated source, so a change to the graph gives a new binary and a
sweep compiles once. Without one the same graph runs in CasADi's virtual machine. Each process builds a
scenario's graph once (:func:`graph_key`) and reuses it for every seed.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ..build import translational_mpc
from ..config import Scenario
from ..errors import SimulationError
from ..models.quadrotor import PHI, PSI, THETA, X, Y, Z
from ..mpc import ConstrainedMPC
from ..qp.kernels import TOL
from ..qp.problem import QPStatus
from . import jit
from . import vehicle as veh
from .inner import initial_state as inner_initial_state
from .inner import period_function
from .record import GUIDANCE_COLUMNS, RunLogs, status_code
from .vehicle import VehicleGuidance

#: Most critical regions put in the graph; a larger QP goes to Python on every step that needs it.
MAX_REGIONS = 4096
#: Periods per chunk call.
CHUNK = 32
#: Periods of exogenous inputs prepared at a time (about 0.9 kB each).
INPUT_PERIODS = 4096
#: After a period whose QP Python solved, periods run one by one until this many in a row needed none.
ALONE = 4
#: The loops in the order they are solved (the altitude loop's bounds depend on the x-y commands).
LOOPS = ("x", "y", "z")
#: Per loop and vehicle, the override of a QP answer: ``[given, e_a, status code, slack, us]``.
OVERRIDE = 5
#: Longest QP parameter of a loop (``[e, de, int e, lower, u_min, u_max]``).
PARAM = 6
#: Exogenous values of a period besides W, TP and the end: t, target[6], a_mt[3], nu[3], nm[3], da[3].
HEAD = 19
OPTIMAL_CODE = status_code(QPStatus.OPTIMAL)


def supports(scenario: Scenario) -> bool:
    """Whether the compiled engine runs this scenario: the exact QP solver without settings, and vehicles the
    graph knows (``proposed``, ``fixed-altitude``)."""
    tr = scenario.translational
    return tr.qp_solver == "exact" and not tr.qp_settings and set(scenario.vehicles) <= {"proposed", "fixed-altitude"}


# -- the QP of one loop, in the graph ------------------------------------------------------------------
def _enumeration(loop: ConstrainedMPC) -> ca.Function:
    """``p -> (e_a(k), ok)``: every critical region of ``loop``'s QP, first move only (explicit MPC).

    The regions are the exact solver's own (:meth:`ExactSolver.explicit <gmt_mpc.qp.exact.ExactSolver>`: the
    KKT maps of an active set, its checks scaled row by row, an active hard bound's value copied), one
    per set of at most ``n`` kept rows. A region holds when each check ``c_r p`` is >= ``-TOL`` times the
    size of its terms ``sum_j |c_rj p_j|``, and finite: the online test's rule
    (:func:`gmt_mpc.qp._regions.evaluate`), so a region the graph takes is one the exact solver accepts at
    any scale of ``p``. Of the regions that hold, the one whose worst check is largest is taken (numpy's
    argmax: the first); for a strictly convex QP it is the optimum. The sizes of the terms are computed
    only when the largest worst check is negative (a region's boundary, or no region holding): when it is
    >= 0 its region holds by either rule, and it is the one taken. ``e_a`` is then clipped into its hard
    bounds, as the solver does. ``ok`` is 0 when the QP needs the soft phase (no region holds, or a row
    with no input in it is broken), when ``p`` or ``e_a`` is not finite, or when the QP has more than
    :data:`MAX_REGIONS` regions.
    """
    law = loop.exact.explicit(MAX_REGIONS)
    p = ca.MX.sym("p", loop.qp.B_q.shape[1])
    if law is None or not law.u:
        return ca.Function("qp_python", [p], [ca.MX(np.nan), ca.MX(0.0)])
    nc, ncand = law.checks[0].shape[0], len(law.u)
    first = ca.DM(np.array([u[0] for u in law.u]))  # each region's e_a(k) as a map of p
    w, u = ca.SX.sym("w", ncand), ca.SX.sym("u", ncand)
    best, pick = w[0], u[0]
    for c in range(1, ncand):  # numpy's argmax: the first largest
        better = w[c] > best
        best, pick = ca.if_else(better, w[c], best), ca.if_else(better, u[c], pick)
    argmax = ca.Function("argmax", [w, u], [best, pick])
    if nc:
        checks = np.vstack(law.checks)
        v, s = ca.SX.sym("v", nc), ca.SX.sym("s", nc)
        worst = ca.Function("worst", [v], [ca.mmin(v)]).map(ncand)
        holds = ca.mmin(ca.logic_and(v >= -TOL * s, v - v == 0))  # the online test's rule, finite checks
        worst_held = ca.Function("worst_held", [v, s], [ca.if_else(holds, ca.mmin(v), -ca.inf)]).map(ncand)
        vals = ca.reshape(ca.mtimes(ca.DM(checks), p), nc, ncand)
        best, e_a = argmax(ca.transpose(worst(vals)), ca.mtimes(first, p))
        q, c, b, e = ca.MX.sym("p", p.shape[0]), ca.MX.sym("vals", nc, ncand), ca.MX.sym("best"), ca.MX.sym("e_a")
        terms = ca.reshape(ca.mtimes(ca.DM(np.abs(checks)), ca.fabs(q)), nc, ncand)  # sum_j |c_rj p_j|
        strict = ca.Function("strict", [q, c, b, e], argmax(ca.transpose(worst_held(c, terms)), ca.mtimes(first, q)))
        keep = ca.Function("keep", [q, c, b, e], [b, e])
        best, e_a = ca.Function.conditional("relative", [keep], strict)(best < 0.0, p, vals, best, e_a)
    else:
        best, e_a = argmax(ca.MX.zeros(ncand), ca.mtimes(first, p))
    for vars_, maps, op in ((law.upper_vars, law.upper_map, ca.fmin), (law.lower_vars, law.lower_map, ca.fmax)):
        for var, row in zip(vars_.tolist(), np.atleast_2d(maps), strict=False):
            if var == 0:
                e_a = op(e_a, ca.mtimes(ca.DM(row[None, :]), p))
    ok = ca.logic_and(ca.logic_and(best > -ca.inf, e_a - e_a == 0), ca.mmin(ca.fabs(p) < ca.inf))  # finite p too
    if law.dropped_map.size:
        ok = ca.logic_and(ok, ca.mmax(ca.mtimes(ca.DM(law.dropped_map), p)) <= 0.0)
    return ca.Function("qp_regions", [p], [e_a, ok])


def _loop_function(loop: ConstrainedMPC, name: str) -> ca.Function:
    """``(p, override[5]) -> (e_a, code, slack, us, unresolved, called)``: §4.2's rule and the QP of one loop.

    As :meth:`~gmt_mpc.mpc.ConstrainedMPC.first_move`: the closed form (eq. 51) when it meets every checked
    bound, else the QP (status OPTIMAL when the graph settles it; QP time NaN, it is not timed apart). A
    given override replaces the answer; ``unresolved`` asks Python for one.
    """
    p = ca.MX.sym("p", loop.qp.B_q.shape[1])
    ovr = ca.vertsplit(ca.MX.sym("override", OVERRIDE))
    given = ca.vertcat(*ovr)
    closed = ca.mtimes(ca.DM(loop._k[:1]), p)  # eq. (51), first move
    needs = ca.mmax(ca.mtimes(ca.DM(loop._check), p)) >= 0.0 if loop._check.shape[0] else ca.MX(0.0)
    cf = ca.Function(f"{name}_closed", [p], [closed, ca.MX(1.0)])
    branch = ca.Function.conditional(f"{name}_qp", [cf], _enumeration(loop))
    e_a, ok = branch(needs * (1 - ovr[0]), p)
    code = ca.if_else(needs, OPTIMAL_CODE, veh.NONE_CODE)
    outs = [ca.if_else(ovr[0], ovr[1], e_a), ca.if_else(ovr[0], ovr[2], code), ca.if_else(ovr[0], ovr[3], 0.0),
            ca.if_else(ovr[0], ovr[4], ca.if_else(needs, np.nan, 0.0)),
            ca.logic_and(ca.logic_and(needs, ca.logic_not(ok)), ca.logic_not(ovr[0])),
            ca.if_else(ovr[0], ovr[2] != veh.NONE_CODE, needs)]
    return ca.Function(f"{name}_loop", [p, given], outs)


# -- the period ----------------------------------------------------------------------------------------
@dataclass
class PeriodLayout:
    """Sizes and offsets of the period Function's vectors (per vehicle unless said otherwise)."""

    nv: int
    n: int  #: control steps per period
    ns: int  #: inner-loop state
    ng: int  #: guidance state

    @property
    def width(self) -> int:
        """State per vehicle: plant, inner loop, guidance."""
        return 12 + self.ns + self.ng

    @property
    def aux(self) -> int:
        """``[alert, diverged[nv], unresolved[nv, 3], called[nv, 3], param[nv, 3, PARAM]]``."""
        return 1 + self.nv * (1 + 6 + 3 * PARAM)

    def offsets(self) -> tuple[int, int, int, int]:
        """Start of ``diverged``, ``unresolved``, ``called`` and ``param`` in the aux vector."""
        d = 1
        u = d + self.nv
        c = u + 3 * self.nv
        return d, u, c, c + 3 * self.nv


def _period(scenario: Scenario, guid: list[VehicleGuidance]) -> tuple[ca.Function, PeriodLayout]:
    """``(state, head, W, TP, target_end, override) -> (state_end, control_v..., guidance_v..., aux)``.

    ``head`` is ``[t, target(k0)[6], a_mt(k0)[3], nu[3], nm[3], da[3]]``, ``W`` and ``TP`` the period's
    disturbances and true target positions (as :func:`~gmt_mpc.sim.inner.period_function`), ``target_end``
    the true target position at the period's end (for the divergence test). Each vehicle's logs are an
    output of their own, so that a chunk writes them straight into the run's log arrays.
    """
    n = scenario.rates.steps_per_guidance
    inner = period_function(scenario, scenario.quadrotor)
    lay = PeriodLayout(len(guid), n, inner.size1_in(1), len(veh.state_names(guid[0].filter.order)))
    S = ca.MX.sym("state", lay.nv * lay.width)
    H = ca.MX.sym("head", HEAD)
    W = ca.MX.sym("W", 6, n)
    TP = ca.MX.sym("TP", 3, n)
    T_end = ca.MX.sym("target_end", 3)
    O = ca.MX.sym("override", lay.nv * 3 * OVERRIDE)
    head = ca.vertsplit(H)
    t, target, a_mt, nu, nm, da = head[0], head[1:7], head[7:10], head[10:13], head[13:16], head[16:19]
    t_end = ca.vertsplit(T_end)
    loops: dict[int, ca.Function] = {}
    states, ctrl, rows, diverged, unresolved, called, params = [], [], [], [], [], [], []
    for v, k in enumerate(guid):
        base = v * lay.width
        x = S[base:base + 12]
        s = S[base + 12:base + 12 + lay.ns]
        g = ca.vertsplit(S[base + 12 + lay.ns:base + lay.width])
        flags: dict[str, tuple[Any, Any, Any]] = {}

        def solve(name: str, p: list[Any], v: int = v, k: VehicleGuidance = k,
                  flags: dict[str, tuple[Any, Any, Any]] = flags) -> tuple[Any, Any, Any, Any]:
            loop = k.loop(name)
            if id(loop) not in loops:
                loops[id(loop)] = _loop_function(loop, f"loop{len(loops)}")
            i = LOOPS.index(name)
            o = O[(v * 3 + i) * OVERRIDE:(v * 3 + i + 1) * OVERRIDE]
            pv = ca.vertcat(*p)
            e_a, code, slack, us, unres, call = loops[id(loop)](pv, o)
            flags[name] = (unres, call, ca.vertcat(pv, ca.MX.zeros(PARAM - len(p))))
            return e_a, code, slack, us

        new, values, (a_x, a_y, a_z) = veh.guidance_law(k, g, (t, ca.vertsplit(x), target, a_mt, nu, nm, da), solve)
        x_end, s_end, log = inner(x, s, ca.vertcat(a_x, a_y, a_z, 0.0), W, TP)
        states.append(ca.vertcat(x_end, s_end, *new))
        ctrl.append(ca.vec(log))
        rows.append(ca.vertcat(*(values[c] for c in GUIDANCE_COLUMNS)))
        diverged.append(veh.diverged(ca.vertsplit(x_end), *t_end))
        for name in LOOPS:
            unresolved.append(flags[name][0])
            called.append(flags[name][1])
            params.append(flags[name][2])
    alert = ca.logic_or(ca.mmax(ca.vertcat(*diverged)), ca.mmax(ca.vertcat(*unresolved)))
    aux = ca.vertcat(alert, *diverged, *unresolved, *called, *params)
    fn = ca.Function("gmt_period", [S, H, W, TP, T_end, O], [ca.vertcat(*states), *ctrl, *rows, aux],
                     ["state", "head", "W", "TP", "target_end", "override"],
                     ["state_end", *(f"control{v}" for v in range(lay.nv)), *(f"guidance{v}" for v in range(lay.nv)),
                      "aux"])
    return fn, lay


# -- building and compiling ----------------------------------------------------------------------------
@dataclass
class Engine:
    """A scenario's compiled period: the single-period and chunk Functions, the vehicles' constants."""

    period: ca.Function
    chunk: ca.Function
    layout: PeriodLayout
    guid: list[VehicleGuidance]
    binary: Path | None  #: the shared library, or None when the graph runs uncompiled
    compile_s: float  #: time spent compiling for this engine (0 when the binary was cached)
    build_s: float  #: time to build the graph and generate its code
    _calls: tuple[_Call, _Call] | None = None
    #: Held for a whole run: the buffers of :meth:`calls` and the exact solvers of ``guid`` are the engine's,
    #: so runs on several threads of a process (a Dask worker's) take turns.
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    def calls(self) -> tuple[_Call, _Call]:
        """The single-period and chunk Functions bound to their buffers (once per engine)."""
        if self._calls is None:
            self._calls = (_Call(self.period), _Call(self.chunk))
        return self._calls


_ENGINES: dict[str, Engine] = {}


def graph_key(scenario: Scenario) -> str:
    """What the graph depends on: the scenario without its seed, duration, world and sensors."""
    plain = replace(scenario, name="", description="", seed=0, duration_s=1.0, target=Scenario.target,
                    terrain=Scenario.terrain, disturbance=Scenario.disturbance, sensors=Scenario.sensors,
                    initial=Scenario.initial)
    return repr(plain)


#: Held while an engine is built: threads asking for the same engine at once build it once, and no two
#: graphs are built or compiled at the same time.
_BUILDING = threading.Lock()


def engine(scenario: Scenario) -> Engine:
    """The compiled engine of a scenario, built (and compiled) once per process and graph."""
    key = graph_key(scenario)
    if key not in _ENGINES:
        with _BUILDING:
            if key not in _ENGINES:  # another thread may have built it while this one waited
                _ENGINES[key] = _build(scenario)
    return _ENGINES[key]


def graph(scenario: Scenario) -> tuple[ca.Function, ca.Function, PeriodLayout, list[VehicleGuidance]]:
    """The scenario's period and chunk Functions (uncompiled), their layout and the vehicles' constants."""
    mpc = translational_mpc(scenario)
    guid = [VehicleGuidance(scenario, name == "proposed", mpc) for name in scenario.vehicles]
    period, lay = _period(scenario, guid)
    return period, period.mapaccum("gmt_chunk", CHUNK), lay, guid


def _build(scenario: Scenario) -> Engine:
    t0 = time.perf_counter()
    period, chunk, lay, guid = graph(scenario)
    (period, chunk), binary, compile_s = jit.compiled(period, chunk)
    return Engine(period, chunk, lay, guid, binary, compile_s, time.perf_counter() - t0 - compile_s)


# -- running -------------------------------------------------------------------------------------------
class _Call:
    """A Function bound once to numpy buffers (CasADi's FunctionBuffer); inputs may be re-pointed."""

    def __init__(self, fn: ca.Function) -> None:
        self.args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.res = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self._buf, self._eval = fn.buffer()
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self.res):
            self._buf.set_res(i, memoryview(a))

    def point(self, i: int, a: np.ndarray) -> None:
        """Read input ``i`` from ``a`` (C-contiguous, the input's size) from now on."""
        self._buf.set_arg(i, _memory(a))

    def point_res(self, i: int, a: np.ndarray) -> None:
        """Write output ``i`` into ``a`` (C-contiguous, the output's size) from now on."""
        self._buf.set_res(i, _memory(a))

    def __call__(self) -> None:
        self._eval()
        if self._buf.ret() != 0:
            raise SimulationError(f"the compiled period failed to evaluate (CasADi code {self._buf.ret()})")


def _memory(a: np.ndarray) -> memoryview:
    """``a``'s own memory (never a copy: the Function keeps only the pointer)."""
    if not a.flags["C_CONTIGUOUS"]:
        raise SimulationError("internal error: a buffer of the compiled period is not C-contiguous")
    return memoryview(a.reshape(-1))


class _Inputs:
    """The exogenous inputs of periods ``j0 .. j0 + size - 1``, each a C-contiguous block whose rows are the
    columns the chunk Function reads (the last rows repeated past the run's end, as the Python engine pads
    a short period)."""

    def __init__(self, exo: Any, n: int, j0: int, size: int) -> None:
        n_c, n_g = exo.n_c, exo.uav_error.shape[0]
        j = np.minimum(np.arange(j0, j0 + size), n_g - 1)
        k0 = j * n
        k1 = np.minimum(k0 + n, n_c)
        a, b = j0 * n, (j0 + size) * n
        rows = exo.rows(a, min(b, n_c))
        real = min(b, n_c) - a  # the block's control steps inside the run
        self.head = np.ascontiguousarray(np.concatenate(
            [rows.t[k0 - rows.k0, None], rows.target[k0 - rows.k0], rows.target_accel[k0 - rows.k0],
             exo.uav_error[j], exo.mt_error[j], exo.accel_error[j]], axis=1))
        # the last step repeated past the run's end; w is a view of the sequence unless padded
        self.w = rows.w[:real] if real == b - a else np.concatenate(
            [rows.w[:real], np.repeat(rows.w[real - 1:real], b - a - real, axis=0)])
        self.tp = np.empty((b - a, 3))
        for c, col in enumerate((X, Y, Z)):
            self.tp[:real, c] = rows.target[:real, col]
        self.tp[real:] = self.tp[real - 1]
        self.end = np.ascontiguousarray(rows.target[k1 - rows.k0][:, [X, Y, Z]])
        self.j0, self.n, self.size = j0, n, size

    def point(self, call: _Call, j: int, count: int) -> None:
        """Bind ``call``'s inputs 1-4 to periods ``j .. j + count - 1``."""
        a, n = j - self.j0, self.n
        for i, arr in enumerate((self.head[a:a + count], self.w[a * n:(a + count) * n],
                                 self.tp[a * n:(a + count) * n], self.end[a:a + count]), start=1):
            call.point(i, arr)


@dataclass
class Outcome:
    """What a compiled run adds to the logs: how far it got and what Python solved."""

    periods: int = 0  #: guidance periods done
    diverged: list[int] | None = None  #: vehicles that diverged in the last period
    python_qp_steps: int = 0  #: loop-steps whose QP the graph could not settle (solved in Python)


def initial_vector(eng: Engine, x0: np.ndarray) -> np.ndarray:
    """The state vector at the start: every vehicle at ``x0``, the inner loop at rest, no fix yet."""
    lay = eng.layout
    one = np.concatenate([x0, inner_initial_state((x0[PHI], x0[THETA], x0[PSI])),
                          veh.initial_state(eng.guid[0].filter.order)])
    return np.tile(one, lay.nv)


def run(eng: Engine, exo: Any, x0: np.ndarray, logs: RunLogs, qp_calls: list[list[np.ndarray]], outcome: Outcome,
        bar: Any = None) -> None:
    """Fill the logs period by period (in chunks); stops at a divergence. ``outcome`` and ``logs`` are kept
    current, so an interruption (Ctrl-C) leaves them saying how far the run got. ``logs`` must allow
    :data:`CHUNK` periods of slack. Holds ``eng.lock`` throughout (one run at a time per engine)."""
    with eng.lock:
        _run(eng, exo, x0, logs, qp_calls, outcome, bar)


def _run(eng: Engine, exo: Any, x0: np.ndarray, logs: RunLogs, qp_calls: list[list[np.ndarray]], outcome: Outcome,
         bar: Any) -> None:
    lay = eng.layout
    n, nv = lay.n, lay.nv
    n_g = exo.uav_error.shape[0]
    single, chunk = eng.calls()
    state = initial_vector(eng, x0)
    d_off, u_off, c_off, p_off = lay.offsets()

    def inputs_from(j: int) -> _Inputs:
        """The inputs of :data:`INPUT_PERIODS` periods from ``j``, or of the chunks left in the run."""
        return _Inputs(exo, n, j, min(INPUT_PERIODS, -(-(n_g - j) // CHUNK) * CHUNK))

    inputs = inputs_from(0)

    width = [k.z_loop.qp.B_q.shape[1] for k in eng.guid]

    def commit(j: int, aux: np.ndarray) -> None:
        """Periods ``j ..`` (the rows of ``aux``) are done: their logs are in place; keep their QP calls."""
        m = aux.shape[0]
        calls = aux[:, c_off:c_off + 3 * nv].reshape(m, nv, 3)[:, :, 2]
        if calls.any():
            par = aux[:, p_off:].reshape(m, nv, 3, PARAM)[:, :, 2]
            for i, v in zip(*np.nonzero(calls), strict=True):
                qp_calls[v].append(par[i, v, :width[v]].copy())
        outcome.periods = j + m
        logs.done(j + m)

    def logs_at(call: _Call, j: int, count: int) -> None:
        c, g = logs.control(j, count), logs.guidance(j, count)
        for v in range(nv):
            call.point_res(1 + v, c[v])
            call.point_res(1 + nv + v, g[v])

    j, alone = 0, 0
    while j < n_g:
        if j + CHUNK > inputs.j0 + inputs.size:
            inputs = inputs_from(j)
        if not alone:
            chunk.args[0][:] = state
            inputs.point(chunk, j, CHUNK)
            logs_at(chunk, j, CHUNK)
            chunk()
            aux = chunk.res[-1].reshape(CHUNK, -1)
            m = min(CHUNK, n_g - j)
            alerts = np.flatnonzero(aux[:m, 0])
            good = m if alerts.size == 0 else int(alerts[0])
            if good:
                commit(j, aux[:good])
                state = chunk.res[0].reshape(CHUNK, -1)[good - 1].copy()
                j += good
            if bar is not None:
                bar.update(good)
            if good == m:
                continue
        # one period alone: Python settles the QPs the graph could not, then it is evaluated again
        single.args[0][:] = state
        inputs.point(single, j, 1)
        logs_at(single, j, 1)
        o = single.args[5]
        o[:] = 0.0
        before = outcome.python_qp_steps
        for _ in range(len(LOOPS) + 1):
            single()
            a = single.res[-1]
            unres = a[u_off:u_off + 3 * nv].reshape(nv, 3)
            if not unres.any():
                break
            par = a[p_off:].reshape(nv, 3, PARAM)
            for v in range(nv):
                todo = [i for i in (0, 1) if unres[v, i]] or ([2] if unres[v, 2] else [])
                for i in todo:  # the x-y loops first: the altitude loop's bounds depend on them
                    loop = eng.guid[v].loop(LOOPS[i])
                    p = par[v, i, :loop.qp.B_q.shape[1]]
                    u, status, slack, us = loop.first_move(p.copy())
                    o[(v * 3 + i) * OVERRIDE:(v * 3 + i + 1) * OVERRIDE] = [1.0, u, status_code(status), slack, us]
                    outcome.python_qp_steps += 1
        else:
            raise SimulationError("the compiled period kept asking for QP answers it was given")
        # Python's QPs come in runs (a manoeuvre the bounds cannot follow): periods go alone until ALONE in a
        # row needed none, rather than a chunk being thrown away at each
        alone = ALONE if outcome.python_qp_steps > before else alone - 1 if alone else 0
        commit(j, single.res[-1][None, :])
        state = single.res[0].copy()
        j += 1
        if bar is not None:
            bar.update(1)
        div = single.res[-1][d_off:d_off + nv]
        if div.any():
            outcome.diverged = [int(v) for v in np.flatnonzero(div)]
            return



