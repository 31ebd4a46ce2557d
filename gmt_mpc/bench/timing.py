"""Timing and scoring of the QP backends on the instance sets, against the exact solver.

Times are measured here and reported; tests never assert on them. Every answer is validated and
compared with the exact solver's. For each backend and start profile two times are taken on the same
instances, in the same order, by two objects of the backend built alike (so both see the same warm
starts):

* ``solver_us``: the solver's own call (:meth:`~gmt_mpc.qp.base.ExternalBackend.own_call`: DAQP's
  ``Model.update`` + ``solve``, OSQP's ``update`` + ``solve``, ``qpsolvers.solve_problem`` on a built
  problem, the CasADi Function's evaluation; for ``exact``, its bare ``solve_u``), its arguments formed
  beforehand, outside the clock;
* ``call_us``: the toolkit's call ``backend.solve(x)`` (forming ``f`` and ``b`` from ``x``, the solver
  call, the record with its residuals).

BLAS runs on one thread (``threadpoolctl``), the solvers' printing is captured, and their warnings and
printed lines are counted instead of shown.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import tempfile
import time
import warnings
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np

from ..qp import available, make_backend, validate
from ..qp.problem import QPStatus
from .instances import InstanceSet, random_sets, recorded
from .trajectories import BOUNDS, SIZES, trajectory

#: Tight solver settings, for the backends whose defaults miss 1e-6 (names as each solver spells them).
TIGHT: dict[str, dict[str, Any]] = {
    "osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True, "max_iter": 20000},
    "qpsolvers:osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True, "max_iter": 20000},
    "qpsolvers:proxqp": {"eps_abs": 1e-10, "eps_rel": 0.0},
    "qpsolvers:qpalm": {"eps_abs": 1e-10, "eps_rel": 1e-10},
    "qpsolvers:scs": {"eps_abs": 1e-10, "eps_rel": 1e-10},
    "qpsolvers:ecos": {"abstol": 1e-10, "reltol": 1e-10, "feastol": 1e-10},
    "qpsolvers:cvxopt": {"abstol": 1e-12, "reltol": 1e-12, "feastol": 1e-12},
    "qpsolvers:clarabel": {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12},
    "qpsolvers:piqp": {"eps_abs": 1e-12, "eps_rel": 1e-12},
    "casadi:osqp": {"osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True}},
    "casadi:proxqp": {"proxqp": {"eps_abs": 1e-10}},
    "casadi:superscs": {"superscs": {"eps": 1e-10}},
}
#: Backends that always start from their previous call (exact: the previous call's active set and its
#: cached critical regions); they have only the warm profile.
ALWAYS_WARM = ("exact",)
#: qpsolvers solvers whose qpsolvers interface passes ``initvals`` on (the others warn that they ignore it;
#: scs takes it but solved a closed-loop sequence in the same iterations warm as cold: left out).
WARM_QPSOLVERS = ("cvxopt", "daqp", "osqp", "proxqp", "qpalm")
#: CasADi plugins that start from conic's ``x0``/``lam_a0``/``lam_x0`` (on a closed-loop sequence the
#: others, qpoases, hpipm, highs, piqp, ipqp and superscs, took the same iterations or only longer).
WARM_CASADI = ("daqp", "osqp", "proxqp", "qrqp")
#: Backends left out of the default list (name them in ``solvers`` to include them), and why.
SLOW = {"casadi:superscs": "about 30 ms per solve here and short of 1e-6 (docs/paper-notes.md)"}
SUCCESS_TOL = 1e-6
SHIFT_US = 10.0  # shift of the shifted geometric mean, as qpbenchmark
DEADLINE_US = 1e5  # the guidance period


def can_warm_start(name: str) -> bool:
    """Whether backend ``name`` takes a warm start (its ``warm_start`` setting changes what it does)."""
    family, _, solver = name.partition(":")
    return (family in ("osqp", "daqp") or (family == "qpsolvers" and solver in WARM_QPSOLVERS)
            or (family == "casadi" and solver in WARM_CASADI))


def solver_api(name: str) -> str:
    """What ``solver_us`` times for backend ``name``."""
    family = name.partition(":")[0]
    return {"exact": "exact.solve_u", "daqp": "daqp.Model update + solve",
            "osqp": "osqp.OSQP update + solve", "qpsolvers": "qpsolvers.solve_problem (built Problem)",
            "casadi": "casadi Function (conic) evaluation"}.get(family, "backend._solve")


def _stats(t_us: np.ndarray, prefix: str) -> dict[str, float]:
    return {f"{prefix}_median_us": float(np.median(t_us)), f"{prefix}_p95_us": float(np.percentile(t_us, 95)),
            f"{prefix}_p99_us": float(np.percentile(t_us, 99)), f"{prefix}_max_us": float(np.max(t_us)),
            f"{prefix}_shgeom_us": float(np.exp(np.mean(np.log(t_us + SHIFT_US))) - SHIFT_US)}


def variants(solvers: Sequence[str], warm: bool, cold: bool, tight: bool) -> list[tuple[str, str, str, dict]]:
    """(row label, backend name, start, settings) for each backend, start profile and tolerance profile.

    A backend that cannot warm-start has only the cold profile (it is always cold); one that always does
    (:data:`ALWAYS_WARM`) only the warm one.
    """
    rows = []
    for name in solvers:
        starts = [s for s, on in (("warm", warm), ("cold", cold)) if on] if can_warm_start(name) else ["cold"]
        if name in ALWAYS_WARM:
            starts = ["warm"]
        for start in starts or ["cold"]:
            settings = {"warm_start": start == "warm"} if can_warm_start(name) else {}
            rows.append((f"{name} [{start}]", name, start, settings))
            if tight and name in TIGHT:
                rows.append((f"{name} [{start}] @tight", name, start, {**settings, **TIGHT[name]}))
    return rows


@contextlib.contextmanager
def captured(counts: Counter) -> Iterator[None]:
    """Count the warnings and the printed lines (stdout and stderr, C level included) instead of showing them."""
    import sys

    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with tempfile.TemporaryFile(mode="w+") as sink, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            os.dup2(sink.fileno(), 1)
            os.dup2(sink.fileno(), 2)
            with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
                yield
        finally:
            import ctypes

            sys.stdout.flush()
            ctypes.CDLL(None).fflush(None)
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            sink.seek(0)
            for line in sink.read().splitlines():
                if line.strip():
                    counts[f"printed: {line.strip()[:100]}"] += 1
            for w in caught:
                counts[f"{w.category.__name__}: {str(w.message).splitlines()[0][:100]}"] += 1


def _times(calls: Iterator[Callable[[], Any]]) -> tuple[np.ndarray, list[Any]]:
    """Wall time of each call (microseconds) and its result (an exception is a result)."""
    times, results = [], []
    for fn in calls:
        t0 = time.perf_counter_ns()
        try:
            res = fn()
        except Exception as exc:  # a backend that raises is a failure, never a crash of the benchmark
            res = exc
        times.append((time.perf_counter_ns() - t0) / 1e3)
        results.append(res)
    return np.array(times), results


def _own_calls(backend: Any, xs: np.ndarray) -> Iterator[Callable[[], Any]]:
    """The solver's own call for each instance, prepared (outside the clock) just before it runs."""
    own = getattr(backend, "own_call", None)
    for x in xs:
        yield own(x) if own is not None else (lambda x=x: backend.solve_u(x))


def _score(a: dict[str, Any], results: list[Any], refs: list[Any], datas: list[Any]) -> None:
    """Add one set's answers to a row's accumulator: success, worst violation and deviation."""
    for res, ref, data in zip(results, refs, datas, strict=True):
        a["n"] += 1
        if isinstance(res, Exception):
            a["failures"] += 1
            a["errors"].append(f"{type(res).__name__}: {res}")
            continue
        # external backends get the hard QP: where it has no point (softened), "failed" is right,
        # and its u is not an answer (no deviation or violation is recorded for it)
        if ref.status == QPStatus.SOFTENED and res.status == QPStatus.FAILED and res.solver != "exact":
            a["ok"] += 1
            continue
        checked = validate(res, data, SUCCESS_TOL)
        dev = float(np.max(np.abs(res.u - ref.u))) if np.all(np.isfinite(res.u)) else math.inf
        viol = checked.max_violation if checked.max_violation is not None else math.inf
        a["viol"], a["dev"] = max(a["viol"], viol), max(a["dev"], dev)
        good = res.status == ref.status and viol <= SUCCESS_TOL and dev <= SUCCESS_TOL
        a["ok"] += good
        a["failures"] += not good


def instance_sets(quick: bool, seed: int) -> list[InstanceSet]:
    """The benchmark's instances: recorded closed-loop QPs and seeded random ones (quick: fewer)."""
    return recorded([0] if quick else list(range(5))) + random_sets(100 if quick else 500, seed)


def qp_benchmark(solvers: Sequence[str] | None = None, quick: bool = False, budget_us: float = 1000.0,
                 warm: bool = True, cold: bool = True, tight: bool = True, seed: int = 0,
                 progress: bool | None = None, sets: Sequence[InstanceSet] | None = None) -> dict[str, Any]:
    """Solve every instance with every backend; the result has the JSON shape of ``gmt-mpc bench qp``.

    Success of one solve: status as the exact solver's, the kept rows hold to 1e-6, and ``u`` agrees with
    the exact solution to 1e-6 (absolute). ``within_budget`` is the fraction of toolkit calls under
    ``budget_us``; ``deadline_misses`` counts those over the guidance period (0.1 s). Without ``solvers``,
    every available backend but the :data:`SLOW` ones. The raw times are in
    ``result["_raw"]`` (per row, ``call_us`` and ``solver_us`` in instance order; ``set`` gives each
    instance's set).
    """
    from threadpoolctl import threadpool_limits
    from tqdm.auto import tqdm

    names = list(solvers) if solvers else [n for n in available() if n not in SLOW]
    sets = list(sets) if sets is not None else instance_sets(quick, seed)
    rows = variants(names, warm, cold, tight)
    acc: dict[str, dict[str, Any]] = {
        label: {"call": [], "own": [], "ok": 0, "n": 0, "viol": 0.0, "dev": 0.0, "failures": 0, "errors": [],
                "build_s": [], "solver": name, "start": start, "warnings": Counter()}
        for label, name, start, _ in rows}
    bar = tqdm(total=len(sets) * len(rows), desc="bench qp", unit="backend-set", disable=progress is False,
               leave=False)
    with threadpool_limits(limits=1), bar:
        for iset in sets:
            qp = iset.loop.qp
            exact = make_backend("exact", qp)
            refs = [exact.solve(x) for x in iset.xs]
            datas = [qp.instance(x) for x in iset.xs]
            for label, name, _start, settings in rows:
                bar.set_postfix_str(f"{label} on {iset.label}", refresh=False)
                a = acc[label]
                with captured(a["warnings"]):
                    try:
                        backend, own = make_backend(name, qp, settings), make_backend(name, qp, settings)
                    except Exception as exc:  # unusable with these settings: every instance fails
                        backend = None
                        a["errors"].append(f"build: {exc}")
                    if backend is not None:
                        a["build_s"].append(backend.build_s)
                        own_t, _ = _times(_own_calls(own, iset.xs))
                        call_t, results = _times(functools.partial(backend.solve, x) for x in iset.xs)
                if backend is None:
                    a["n"] += len(iset.xs)
                    a["failures"] += len(iset.xs)
                    a["call"].append(np.full(len(iset.xs), math.nan))
                    a["own"].append(np.full(len(iset.xs), math.nan))
                else:
                    a["call"].append(call_t)
                    a["own"].append(own_t)
                    _score(a, results, refs, datas)
                bar.update()
    out: dict[str, Any] = {"instances": int(sum(len(s.xs) for s in sets)), "reference": "exact",
                           "budget_us": budget_us, "success_tol": SUCCESS_TOL, "quick": quick, "seed": seed,
                           "sets": {s.label: {"source": s.source, "family": s.family, "instances": len(s.xs),
                                              "layout": s.layout_name,
                                              "active_fraction": float(np.mean([s.loop.needs_qp(x)
                                                                                for x in s.xs]))}
                                    for s in sets},
                           "backends": {}}
    for label, a in acc.items():
        call, own = np.concatenate(a["call"]), np.concatenate(a["own"])
        timed = np.isfinite(call)
        c, o = (call[timed], own[timed]) if timed.any() else (np.array([math.nan]), np.array([math.nan]))
        entry = {"backend": a["solver"], "start": a["start"], "solver_api": solver_api(a["solver"]),
                 **_stats(o, "solver"), **_stats(c, "call"),
                 "wrapper_us": float(np.median(c) - np.median(o)),
                 "success_rate": a["ok"] / a["n"] if a["n"] else 0.0,
                 "max_violation": _finite(a["viol"]), "max_deviation": _finite(a["dev"]), "failures": a["failures"],
                 "within_budget": float(np.mean(c <= budget_us)), "deadline_misses": int(np.sum(c > DEADLINE_US)),
                 "build_ms": float(np.median(a["build_s"]) * 1e3) if a["build_s"] else None,
                 "warnings": dict(a["warnings"].most_common()), "warning_count": int(sum(a["warnings"].values())),
                 "errors": sorted(set(a["errors"]))[:3]}
        out["backends"][label] = {k: _finite(v) if isinstance(v, float) else v for k, v in entry.items()}
    out["_raw"] = {"set": np.concatenate([np.full(len(s.xs), i) for i, s in enumerate(sets)]),
                   **{f"{label}.call_us": np.concatenate(a["call"]) for label, a in acc.items()},
                   **{f"{label}.solver_us": np.concatenate(a["own"]) for label, a in acc.items()}}
    return out


def exact_against_daqp(quick: bool = False, sizes: Sequence[tuple[int, int]] = SIZES) -> list[dict[str, Any]]:
    """Issue 11's comparison: exact against DAQP's own call at each (P, N), same run, same instances.

    Instances: the closed-loop sequences of eq. (50) in full of :mod:`.trajectories` (output bounds [-2, 3],
    input bounds [-4, 4]; the ones ``benchmarks/mpc_solve.py`` uses), in order. Per size, medians in
    microseconds over the instances exact solves as optimal (DAQP calls the softened ones infeasible):
    ``exact.solve_u`` on its first pass (``exact_first_pass_us``: its regions not met yet) and over the next
    passes; ``exact.solve`` (the record); DAQP's reusable workspace (``daqp.Model`` ``update`` + ``solve``,
    the data in DAQP's form beforehand) cold and warm; the one-shot ``daqp.solve``; and the public call
    ``LinearMPC.solve_constrained(e, **BOUNDS)`` (``exact_public_us``: the checks, the parameter and the
    record included) on the same sequence, its solver warm from the earlier passes. ``ratio`` is exact's
    ``solve_u`` over DAQP's cold ``Model`` call, ``public_ratio`` the public call over ``daqp.solve``
    (< 1: exact faster).
    """
    from threadpoolctl import threadpool_limits

    steps, repeat = (100, 3) if quick else (500, 5)
    with threadpool_limits(limits=1), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return [_size_row(P, N, steps, repeat) for P, N in sizes]


def _size_row(P: int, N: int, steps: int, repeat: int) -> dict[str, Any]:
    """One row of :func:`exact_against_daqp`."""
    import daqp

    traj = trajectory(P, N, steps=steps)
    layout, values = traj.mpc.bounds(**BOUNDS)
    qp = traj.mpc.qp(layout)
    xs = [np.concatenate([e, values]) for e in traj.states]
    exact = make_backend("exact", qp)
    ok = np.array([exact.solve(x).status == QPStatus.OPTIMAL for x in xs])
    cold, warm = make_backend("daqp", qp, {"warm_start": False}), make_backend("daqp", qp, {"warm_start": True})
    one_shot = [cold.arguments(x) for x in xs]  # the one-shot daqp.solve's arguments, the workspace's problem
    first_solver = make_backend("exact", qp)
    first = _times(functools.partial(first_solver.solve_u, x) for x in xs)[0]

    def median(calls: Callable[[], Iterator[Callable[[], Any]]]) -> float:
        return float(np.median(np.concatenate([_times(calls())[0][ok] for _ in range(repeat)])))

    row = {"P": P, "N": N, "instances": len(xs), "softened": int(np.sum(~ok)),
           "exact_first_pass_us": float(np.median(first[ok])),
           "exact_solve_u_us": median(lambda: (functools.partial(first_solver.solve_u, x) for x in xs)),
           "exact_solve_us": median(lambda: (functools.partial(exact.solve, x) for x in xs)),
           "daqp_model_cold_us": median(lambda: _own_calls(cold, np.array(xs))),
           "daqp_model_warm_us": median(lambda: _own_calls(warm, np.array(xs))),
           "daqp_solve_us": median(lambda: (functools.partial(daqp.solve, *a) for a in one_shot)),
           "exact_public_us": median(lambda: (functools.partial(traj.mpc.solve_constrained, e, **BOUNDS)
                                              for e in traj.states))}
    row["ratio"] = row["exact_solve_u_us"] / row["daqp_model_cold_us"]
    row["public_ratio"] = row["exact_public_us"] / row["daqp_solve_us"]
    return row


def call_times_us(fn: Any, args: Sequence[Any], repeat: int) -> np.ndarray:
    """Per-call wall times of ``fn(a)`` in microseconds, one call per argument, ``repeat`` passes."""
    times = []
    for _ in range(repeat):
        for a in args:
            t0 = time.perf_counter_ns()
            fn(a)
            times.append(time.perf_counter_ns() - t0)
    return np.array(times) / 1e3


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None
