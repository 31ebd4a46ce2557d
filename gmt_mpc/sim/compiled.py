"""The compiled engine: one guidance period of a vehicle as one CasADi Function, one per vehicle.

A vehicle's graph holds :func:`~gmt_mpc.sim.vehicle.guidance_law` built on CasADi's SX symbols (the same
definitions the Python engine runs on floats: eq. 10, 9, 20/29, z_0, the reference filter, gamma, lambda,
the input bounds, eq. 52 and anti-windup; :func:`_stages`), each loop's MPC with §4.2's decision rule, and
the inner loop (:func:`~gmt_mpc.sim.inner.period_function`), then the divergence test. The vehicles of a
scenario never interact (they share the wind, the target and the sensors' sequences), so each has its own.

**The QP inside.** Each loop's eq. (50) is solved in the graph by explicit MPC over every critical region
of the QP (:func:`_enumeration`): the regions are built by the :class:`~gmt_mpc.qp.exact.ExactSolver` of
the same QP (its KKT maps, scaled checks and tolerance), so a region the graph takes is one the exact
solver accepts. The enumeration sits behind a ``Function.conditional``: it is evaluated only on the steps
where the closed form breaks a bound. When no region holds (the QP has no feasible point, the soft phase
is needed) or the QP has too many regions to enumerate, the graph raises a flag; Python then solves that
loop's QP with the exact solver (:class:`~gmt_mpc.mpc.ConstrainedMPC`) and evaluates the period again with
that command given (``override``). Those steps are counted (:attr:`SimResult.python_qp_steps`).

**Periods in chunks.** :data:`CHUNK` periods of each vehicle run in one call: with a compiled library, a
driver of our own compiled into it (:func:`_driver_source`: in place, no copies, it stops at the first
period that raised a flag); without one, CasADi's ``mapaccum``. The run keeps every vehicle's periods
before the first flag of any (an unresolved QP, or a divergence); that period is then evaluated alone;
after a QP solved in Python the periods go one by one until :data:`ALONE` in a row needed none (such QPs
come in runs, and each would otherwise throw a chunk away). With the library, the vehicles' chunks run on
threads at once (:func:`threads`, ``$GMT_MPC_THREADS``; sweep workers use one): the same run, bit for bit.

**Compilation.** :mod:`gmt_mpc.sim.jit`: with a C compiler the graph is generated as C, compiled once and
cached on disk under a hash of the generated source, so a change to the graph gives a new binary and a
sweep compiles once. Without one the same graph runs in CasADi's virtual machine. Each process builds a
scenario's graph once (:func:`graph_key`) and reuses it for every seed.
"""

from __future__ import annotations

import ctypes
import os
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ..build import translational_mpc
from ..config import Scenario
from ..errors import ParameterError, SimulationError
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
CHUNK = 128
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
#: The environment variable that caps the threads of a compiled run (:func:`threads`).
THREADS_VARIABLE = "GMT_MPC_THREADS"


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
    """Sizes and offsets of a vehicle's period Function's vectors."""

    n: int  #: control steps per period
    ns: int  #: inner-loop state
    ng: int  #: guidance state

    @property
    def width(self) -> int:
        """The state: plant, inner loop, guidance."""
        return 12 + self.ns + self.ng

    #: Start of ``diverged``, ``unresolved[3]``, ``called[3]`` and ``param[3, PARAM]`` in the aux vector
    #: (``aux[0]`` is the alert: a divergence or an unresolved QP).
    DIVERGED, UNRESOLVED, CALLED, PARAMS = 1, 2, 5, 8


def _stages(k: VehicleGuidance, ng: int) -> tuple[list[ca.Function], ca.Function]:
    """One vehicle's :func:`~gmt_mpc.sim.vehicle.guidance_law` as SX Functions around its QP calls.

    The law is traced once on SX symbols, each QP answer ``[e_a, code, slack, us]`` a symbol of its own.
    Returns, per loop of :data:`LOOPS`, ``(g, x, head, answers of the loops before) -> p`` (the loop's QP
    parameter; the altitude loop's bounds depend on the x-y commands), and ``(g, x, head, answers...) ->
    (new guidance state, log row, (a_x, a_y, a_z))``. SX Functions are straight-line code: the guidance law
    costs a fraction of what it does as scalar MX operations. A parameter that depends on a later loop's
    answer cannot be built (CasADi refuses a Function with free symbols).
    """
    g, x, h = ca.SX.sym("g", ng), ca.SX.sym("x", 12), ca.SX.sym("head", HEAD)
    head = ca.vertsplit(h)
    answers: dict[str, ca.SX] = {}
    params: dict[str, ca.SX] = {}

    def solve(name: str, p: list[Any]) -> tuple[Any, ...]:
        answers[name], params[name] = ca.SX.sym(f"qp_{name}", 4), ca.vertcat(*p)
        return tuple(ca.vertsplit(answers[name]))

    meas = (head[0], ca.vertsplit(x), head[1:7], head[7:10], head[10:13], head[13:16], head[16:19])
    new, values, cmd = veh.guidance_law(k, ca.vertsplit(g), meas, solve)
    given = [answers[name] for name in LOOPS]
    stage = [ca.Function(f"params_{name}", [g, x, h, *given[:i]], [params[name]]) for i, name in enumerate(LOOPS)]
    out = ca.Function("guidance", [g, x, h, *given],
                      [ca.vertcat(*new), ca.vertcat(*(values[c] for c in GUIDANCE_COLUMNS)), ca.vertcat(*cmd)])
    return stage, out


def _diverged() -> ca.Function:
    """``(x, target position) -> 0/1``: :func:`~gmt_mpc.sim.vehicle.diverged` as an SX Function."""
    x, tp = ca.SX.sym("x", 12), ca.SX.sym("target", 3)
    return ca.Function("diverged", [x, tp], [veh.diverged(ca.vertsplit(x), *ca.vertsplit(tp))])


def _period(scenario: Scenario, k: VehicleGuidance, name: str, inner: ca.Function,
            shared: dict[Any, ca.Function]) -> tuple[ca.Function, PeriodLayout]:
    """One vehicle's period: ``(state, head, W, TP, target_end, override) -> (state_end, control, guidance, aux)``.

    ``head`` is ``[t, target(k0)[6], a_mt(k0)[3], nu[3], nm[3], da[3]]``, ``W`` and ``TP`` the period's
    disturbances and true target positions (as :func:`~gmt_mpc.sim.inner.period_function`), ``target_end``
    the true target position at the period's end (for the divergence test), ``override`` the three loops'
    (:data:`OVERRIDE` each). The logs are outputs of their own, so that a chunk writes them straight into
    the run's log arrays. The vehicles of a scenario never interact: each has a period of its own. They share
    ``inner`` (:func:`~gmt_mpc.sim.inner.period_function`) and the Functions in ``shared`` (the loops', by
    their QP: the MPC and the layout of its bounds; the divergence test), so the library holds one of each.
    """
    n = scenario.rates.steps_per_guidance
    lay = PeriodLayout(n, inner.size1_in(1), len(veh.state_names(k.filter.order)))
    S = ca.MX.sym("state", lay.width)
    H = ca.MX.sym("head", HEAD)
    W = ca.MX.sym("W", 6, n)
    TP = ca.MX.sym("TP", 3, n)
    T_end = ca.MX.sym("target_end", 3)
    O = ca.MX.sym("override", 3 * OVERRIDE)
    x, s = S[:12], S[12:12 + lay.ns]
    ins = [S[12 + lay.ns:], x, H]
    stage, out = _stages(k, lay.ng)
    given, unresolved, called, params = [], [], [], []
    for i, loop_name in enumerate(LOOPS):
        loop = k.loop(loop_name)
        key = (id(loop.mpc), loop.layout)
        if key not in shared:
            shared[key] = _loop_function(loop, f"loop{len(shared)}")
        pv = stage[i](*ins, *given)
        e_a, code, slack, us, unres, call = shared[key](pv, O[i * OVERRIDE:(i + 1) * OVERRIDE])
        given.append(ca.vertcat(e_a, code, slack, us))
        unresolved.append(unres)
        called.append(call)
        params.append(ca.vertcat(pv, ca.MX.zeros(PARAM - pv.shape[0])))
    new, row, cmd = out(*ins, *given)
    x_end, s_end, log = inner(x, s, ca.vertcat(cmd, 0.0), W, TP)
    diverged = shared.setdefault("diverged", _diverged())(x_end, T_end)
    aux = ca.vertcat(ca.logic_or(diverged, ca.mmax(ca.vertcat(*unresolved))), diverged, *unresolved, *called,
                     *params)
    fn = ca.Function(name, [S, H, W, TP, T_end, O], [ca.vertcat(x_end, s_end, new), ca.vec(log), row, aux],
                     ["state", "head", "W", "TP", "target_end", "override"],
                     ["state_end", "control", "guidance", "aux"])
    return fn, lay


# -- building and compiling ----------------------------------------------------------------------------
@dataclass
class Engine:
    """A scenario's compiled periods, one per vehicle: the single-period and chunk Functions, the constants."""

    periods: list[ca.Function]
    chunks: list[ca.Function]  #: the periods' mapaccum (their shapes; run by CasADi when uncompiled)
    layout: PeriodLayout
    guid: list[VehicleGuidance]
    binary: Path | None  #: the shared library, or None when the graph runs uncompiled
    compile_s: float  #: time spent compiling for this engine (0 when the binary was cached)
    build_s: float  #: time to build the graph and generate its code
    _calls: list[tuple[_Call, _Call]] | None = None
    #: Held for a whole run: the buffers of :meth:`calls` and the exact solvers of ``guid`` are the engine's,
    #: so runs on several threads of a process (a Dask worker's) take turns.
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)
    _pool: tuple[tuple[int, int], ThreadPoolExecutor] | None = field(default=None, repr=False, compare=False)

    def calls(self) -> list[tuple[_Call, _Call]]:
        """Each vehicle's single-period and chunk Functions bound to their buffers (once per engine)."""
        if self._calls is None:
            self._calls = [(_Call(p), _Call(c, self.binary)) for p, c in zip(self.periods, self.chunks, strict=True)]
        return self._calls

    def pool(self) -> ThreadPoolExecutor | None:
        """Threads for the vehicles' chunks beyond the first (:func:`threads`), or None to run them in turn."""
        want = min(threads(), len(self.periods))
        if want <= 1 or self.binary is None:  # CasADi's virtual machine holds the GIL: no use for threads
            return None
        if self._pool is None or self._pool[0] != (want, os.getpid()):  # a forked child has no threads
            self._pool = (want, os.getpid()), ThreadPoolExecutor(want - 1, thread_name_prefix="gmt-vehicle")
        return self._pool[1]


def threads() -> int:
    """Threads a compiled run may use for its vehicles: ``$GMT_MPC_THREADS``, else the cores this process may
    run on. Sweep workers set it to 1 (:func:`gmt_mpc.workers.one_thread`): they share the cores already."""
    asked = os.environ.get(THREADS_VARIABLE, "").strip()
    if not asked:
        return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    if not (asked.isascii() and asked.isdigit()) or int(asked) < 1:
        raise ParameterError(f"{THREADS_VARIABLE} ({asked!r}) must be a whole number >= 1")
    return int(asked)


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


def graph(scenario: Scenario) -> tuple[list[ca.Function], list[ca.Function], PeriodLayout, list[VehicleGuidance]]:
    """The scenario's period and chunk Functions per vehicle (uncompiled), their layout and the vehicles'
    constants."""
    mpc = translational_mpc(scenario)
    guid = [VehicleGuidance(scenario, name == "proposed", mpc) for name in scenario.vehicles]
    inner, shared = period_function(scenario, scenario.quadrotor), {}
    built = [_period(scenario, k, f"gmt_period{v}", inner, shared) for v, k in enumerate(guid)]
    periods = [fn for fn, _ in built]
    return periods, [p.mapaccum(f"{p.name()}_chunk", CHUNK) for p in periods], built[0][1], guid


def _build(scenario: Scenario) -> Engine:
    t0 = time.perf_counter()
    periods, chunks, lay, guid = graph(scenario)
    compiled, binary, compile_s = jit.compiled(*periods, extra="".join(map(_driver_source, periods)))
    if binary is None:  # uncompiled: the chunk is CasADi's mapaccum in its virtual machine
        return Engine(periods, chunks, lay, guid, None, 0.0, time.perf_counter() - t0)
    return Engine(compiled, chunks, lay, guid, binary, compile_s, time.perf_counter() - t0 - compile_s)


def _driver_source(period: ca.Function) -> str:
    """C source of ``<period>_drive``: the chunk (:data:`CHUNK` periods of ``period`` in a row), compiled with
    the period.

    It reads and writes the chunk's blocks in place, as :meth:`ca.Function.mapaccum <casadi.Function>`'s
    Function does (the same inputs and outputs, period ``k``'s at offset ``k`` times a period's size, each
    period's state from the previous period's output), without the copies CasADi's generated mapaccum
    makes at each level of its tree (each period's logs were copied three times), and it stops after the
    first period that raises the alert (``aux[0]``, the last output): what comes after it is thrown away.
    It holds no state of its own, so vehicles' drivers may run on threads at once (each its own buffers).
    """
    name, n_in, n_out = period.name(), period.n_in(), period.n_out()
    sizes_in = ", ".join(str(period.nnz_in(i)) for i in range(n_in))
    sizes_out = ", ".join(str(period.nnz_out(i)) for i in range(n_out))
    return f"""
/* The chunk: {CHUNK} periods of {name} in a row, in place (gmt_mpc.sim.compiled._driver_source). */
CASADI_SYMBOL_EXPORT int {name}_drive(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w) {{
  static const casadi_int in[{n_in}] = {{{sizes_in}}}, out[{n_out}] = {{{sizes_out}}};
  const casadi_real* a[{max(period.sz_arg(), n_in)}];
  casadi_real* r[{max(period.sz_res(), n_out)}];
  casadi_int k, i;
  for (k = 0; k < {CHUNK}; ++k) {{
    a[0] = k ? res[0] + (k - 1) * out[0] : arg[0];
    for (i = 1; i < {n_in}; ++i) a[i] = arg[i] + k * in[i];
    for (i = 0; i < {n_out}; ++i) r[i] = res[i] + k * out[i];
    if ({name}(a, r, iw, w, 0)) return 1;
    if (r[{n_out - 1}][0] != 0) break;
  }}
  return 0;
}}
"""


class _Call:
    """A Function bound once to numpy buffers; inputs may be re-pointed.

    Through CasADi's FunctionBuffer, or, for the chunk of a compiled engine, through the library's
    ``<period>_drive`` (:func:`_driver_source`) called with ctypes on the same buffers: the shapes are
    ``fn``'s either way.
    """

    def __init__(self, fn: ca.Function, binary: Path | None = None) -> None:
        self.args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.res = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        if binary is None:
            self._buf, self._eval = fn.buffer()
            self._set_arg, self._set_res = self._buf.set_arg, self._buf.set_res
            self._ret = self._buf.ret
        else:
            self._drive_on(binary, fn.name().removesuffix("_chunk"))
        self.release()

    def _drive_on(self, binary: Path, period: str) -> None:
        lib = ctypes.CDLL(str(binary))
        sizes = [ctypes.c_longlong() for _ in range(4)]  # casadi_int: long long
        getattr(lib, f"{period}_work")(*(ctypes.byref(c) for c in sizes))
        self._iw = np.zeros(max(sizes[2].value, 1), dtype=np.int64)
        self._w = np.zeros(max(sizes[3].value, 1))
        arg, res = (ctypes.c_void_p * len(self.args))(), (ctypes.c_void_p * len(self.res))()
        drive, iw, w = getattr(lib, f"{period}_drive"), self._iw.ctypes.data, self._w.ctypes.data
        drive.restype = ctypes.c_int
        held: dict[tuple[str, int], np.ndarray] = {}  # the arrays pointed at, kept alive

        def set_arg(i: int, m: memoryview) -> None:
            held["a", i] = a = np.frombuffer(m)
            arg[i] = a.ctypes.data

        def set_res(i: int, m: memoryview) -> None:
            held["r", i] = a = np.frombuffer(m)
            res[i] = a.ctypes.data

        code = [0]

        def run() -> None:
            code[0] = drive(arg, res, ctypes.c_void_p(iw), ctypes.c_void_p(w))

        self._set_arg, self._set_res, self._eval, self._ret = set_arg, set_res, run, lambda: code[0]

    def point(self, i: int, a: np.ndarray) -> None:
        """Read input ``i`` from ``a`` (C-contiguous, at least the input's size) from now on."""
        self._set_arg(i, _memory(a, self.args[i].size))

    def point_res(self, i: int, a: np.ndarray) -> None:
        """Write output ``i`` into ``a`` (C-contiguous, at least the output's size) from now on."""
        self._set_res(i, _memory(a, self.res[i].size))

    def release(self) -> None:
        """Point every input and output back at the call's own arrays (what they pointed at may be freed)."""
        for i, a in enumerate(self.args):
            self.point(i, a)
        for i, a in enumerate(self.res):
            self.point_res(i, a)

    def __call__(self) -> None:
        self._eval()
        if self._ret() != 0:
            raise SimulationError(f"the compiled period failed to evaluate (CasADi code {self._ret()})")


def _memory(a: np.ndarray, size: int) -> memoryview:
    """``a``'s own memory (never a copy: the Function keeps only the pointer), of at least ``size`` numbers
    (the compiled driver, unlike CasADi's buffers, would write past a shorter one)."""
    if not a.flags["C_CONTIGUOUS"] or a.dtype != np.float64 or a.size < size:
        raise SimulationError(f"internal error: a buffer of the compiled period is not C-contiguous float64 of "
                              f"at least {size} numbers ({a.dtype}, {a.size}, contiguous: {a.flags['C_CONTIGUOUS']})")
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
    """A vehicle's state vector at the start: at ``x0``, the inner loop at rest, no fix yet."""
    return np.concatenate([x0, inner_initial_state((x0[PHI], x0[THETA], x0[PSI])),
                           veh.initial_state(eng.guid[0].filter.order)])


def run(eng: Engine, exo: Any, x0: np.ndarray, logs: RunLogs, qp_calls: list[list[np.ndarray]], outcome: Outcome,
        bar: Any = None) -> None:
    """Fill the logs period by period (in chunks); stops at a divergence. ``outcome`` and ``logs`` are kept
    current, so an interruption (Ctrl-C) leaves them saying how far the run got. ``logs`` must allow
    :data:`CHUNK` periods of slack. Holds ``eng.lock`` throughout (one run at a time per engine); with a
    compiled library the vehicles' chunks run on threads at once (:func:`threads`)."""
    with eng.lock:
        try:
            _run(eng, exo, x0, logs, qp_calls, outcome, bar)
        finally:  # the engine outlives the run: it must not keep the run's logs and inputs alive
            for call in (c for pair in eng.calls() for c in pair):
                call.release()


def _together(calls: list[_Call], pool: ThreadPoolExecutor | None) -> None:
    """Evaluate ``calls``: the first on this thread, the others on ``pool``'s threads at once (ctypes lets go
    of the GIL), or all in turn without a pool. Returns only when every call is done, an interruption
    (Ctrl-C) included, so no thread is still writing into the logs; then raises the first error."""
    if pool is None:
        for call in calls:
            call()
        return
    futures: list[Future[None]] = []
    interrupted: BaseException | None = None
    try:
        for call in calls[1:]:
            futures.append(pool.submit(call))
        calls[0]()
    except BaseException as exc:  # re-raised below, once the other threads are done
        interrupted = exc
    while True:
        try:
            wait(futures)
            break
        except KeyboardInterrupt as exc:  # a chunk takes well under a millisecond: wait for it
            interrupted = interrupted or exc
    if interrupted is not None:
        raise interrupted
    for f in futures:
        f.result()


def _run(eng: Engine, exo: Any, x0: np.ndarray, logs: RunLogs, qp_calls: list[list[np.ndarray]], outcome: Outcome,
         bar: Any) -> None:
    lay = eng.layout
    n, nv = lay.n, len(eng.guid)
    n_g = exo.uav_error.shape[0]
    calls = eng.calls()
    singles, chunks = [c[0] for c in calls], [c[1] for c in calls]
    pool = eng.pool()
    states = [initial_vector(eng, x0) for _ in range(nv)]
    P, C, U, D = lay.PARAMS, lay.CALLED, lay.UNRESOLVED, lay.DIVERGED

    def inputs_from(j: int) -> _Inputs:
        """The inputs of :data:`INPUT_PERIODS` periods from ``j``, or of the chunks left in the run."""
        return _Inputs(exo, n, j, min(INPUT_PERIODS, -(-(n_g - j) // CHUNK) * CHUNK))

    inputs = inputs_from(0)
    width = [k.z_loop.qp.B_q.shape[1] for k in eng.guid]

    def commit(j: int, auxes: list[np.ndarray]) -> None:
        """Periods ``j ..`` (the rows of each vehicle's ``aux``) are done: their logs are in place; keep their
        altitude QP calls."""
        for v, aux in enumerate(auxes):
            for i in np.flatnonzero(aux[:, C + 2]):
                qp_calls[v].append(aux[i, P + 2 * PARAM:P + 2 * PARAM + width[v]].copy())
        outcome.periods = j + auxes[0].shape[0]
        logs.done(outcome.periods)

    def logs_at(cs: list[_Call], j: int, count: int) -> None:
        c, g = logs.control(j, count), logs.guidance(j, count)
        for v, call in enumerate(cs):
            inputs.point(call, j, count)
            call.point_res(1, c[v])
            call.point_res(2, g[v])

    j, alone = 0, 0
    while j < n_g:
        if j + CHUNK > inputs.j0 + inputs.size:
            inputs = inputs_from(j)
        if not alone:
            for v, chunk in enumerate(chunks):
                chunk.args[0][:] = states[v]
            logs_at(chunks, j, CHUNK)
            _together(chunks, pool)
            auxes = [chunk.res[-1].reshape(CHUNK, -1) for chunk in chunks]
            m = min(CHUNK, n_g - j)
            alerts = np.flatnonzero(np.any([aux[:m, 0] for aux in auxes], axis=0))
            good = m if alerts.size == 0 else int(alerts[0])
            if good:
                commit(j, [aux[:good] for aux in auxes])
                states = [chunk.res[0].reshape(CHUNK, -1)[good - 1].copy() for chunk in chunks]
                j += good
            if bar is not None:
                bar.update(good)
            if good == m:
                continue
        # one period alone: Python settles the QPs the graph could not, then it is evaluated again
        logs_at(singles, j, 1)
        before = outcome.python_qp_steps
        for v, single in enumerate(singles):
            single.args[0][:] = states[v]
            o = single.args[5]
            o[:] = 0.0
            for _ in range(len(LOOPS) + 1):
                single()
                a = single.res[-1]
                unres = a[U:U + 3]
                if not unres.any():
                    break
                par = a[P:].reshape(3, PARAM)
                todo = [i for i in (0, 1) if unres[i]] or [2]  # x-y first: the altitude loop's bounds need them
                for i in todo:
                    loop = eng.guid[v].loop(LOOPS[i])
                    u, status, slack, us = loop.first_move(par[i, :loop.qp.B_q.shape[1]].copy())
                    o[i * OVERRIDE:(i + 1) * OVERRIDE] = [1.0, u, status_code(status), slack, us]
                    outcome.python_qp_steps += 1
            else:
                raise SimulationError("the compiled period kept asking for QP answers it was given")
        # Python's QPs come in runs (a manoeuvre the bounds cannot follow): periods go alone until ALONE in a
        # row needed none, rather than a chunk being thrown away at each
        alone = ALONE if outcome.python_qp_steps > before else alone - 1 if alone else 0
        commit(j, [single.res[-1][None, :] for single in singles])
        states = [single.res[0].copy() for single in singles]
        j += 1
        if bar is not None:
            bar.update(1)
        div = [single.res[-1][D] for single in singles]
        if any(div):
            outcome.diverged = [v for v in range(nv) if div[v]]
            return
