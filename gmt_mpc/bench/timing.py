"""Timing and scoring of the QP backends on the instance sets, against the exact solver.

Times are measured here and reported; tests never assert on them. Every answer is validated and
compared with the exact solver's.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..qp import available, make_backend, validate
from ..qp.base import silent_stdout
from ..qp.problem import QPResult, QPStatus
from .instances import random_sets, recorded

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
#: Backends that warm-start from their previous answer, and the setting that turns it off.
COLD = {"osqp": {"warm_starting": False}}
SUCCESS_TOL = 1e-6
SHIFT_US = 10.0  # shift of the shifted geometric mean, as qpbenchmark


def _stats(t_us: np.ndarray) -> dict[str, float]:
    return {"median_us": float(np.median(t_us)), "p95_us": float(np.percentile(t_us, 95)),
            "p99_us": float(np.percentile(t_us, 99)), "max_us": float(np.max(t_us)),
            "shgeom_us": float(np.exp(np.mean(np.log(t_us + SHIFT_US))) - SHIFT_US)}


def _variants(solvers: Sequence[str], warm: bool, cold: bool, tight: bool) -> list[tuple[str, str, dict]]:
    """(row label, backend name, settings) for each backend, start (warm/cold) and tolerance profile."""
    rows = []
    for name in solvers:
        both = [("", {})] * warm + [("[cold]", COLD.get(name, {}))] * cold
        starts = (both or [("", {})]) if name in COLD else [("", {})]
        for suffix, start in starts:
            rows.append((f"{name}{suffix}", name, dict(start)))
            if tight and name in TIGHT:
                rows.append((f"{name}{suffix}@tight", name, {**start, **TIGHT[name]}))
    return rows


def _solve_all(backend: Any, xs: np.ndarray) -> tuple[np.ndarray, list[QPResult | Exception]]:
    """Time each solve; the solvers' printing and warnings are silenced (failures are counted instead)."""
    with silent_stdout(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return _timed(backend, xs)


def _timed(backend: Any, xs: np.ndarray) -> tuple[np.ndarray, list[QPResult | Exception]]:
    times, results = np.zeros(len(xs)), []
    for i, x in enumerate(xs):
        t0 = time.perf_counter_ns()
        try:
            res: QPResult | Exception = backend.solve(x)
        except Exception as exc:  # a backend that raises is a failure, never a crash of the benchmark
            res = exc
        times[i] = (time.perf_counter_ns() - t0) / 1e3
        results.append(res)
    return times, results


def qp_benchmark(solvers: Sequence[str] | None = None, quick: bool = False, budget_us: float = 1000.0,
                 warm: bool = True, cold: bool = True, tight: bool = True, seed: int = 0) -> dict[str, Any]:
    """Solve every instance with every backend; the result has the JSON shape of ``gmt-mpc bench qp``.

    Success of one solve: status as the exact solver's, the kept rows hold to 1e-6, and ``u`` agrees with
    the exact solution to 1e-6 (absolute). ``within_budget`` is the fraction of solves under
    ``budget_us``; ``deadline_misses`` counts solves over the guidance period (0.1 s).
    """
    names = list(solvers) if solvers else list(available())
    sets = recorded([0] if quick else list(range(5))) + random_sets(100 if quick else 500, seed)
    rows = _variants(names, warm, cold, tight)
    acc: dict[str, dict[str, Any]] = {label: {"t": [], "ok": 0, "n": 0, "viol": 0.0, "dev": 0.0, "failures": 0,
                                              "errors": [], "build_s": [], "solver": name}
                                      for label, name, _ in rows}
    deadline_us = 1e5
    for iset in sets:
        qp = iset.loop.qp
        exact = make_backend("exact", qp)
        refs = [exact.solve(x) for x in iset.xs]
        datas = [qp.instance(x) for x in iset.xs]
        for label, name, settings in rows:
            a = acc[label]
            try:
                backend = make_backend(name, qp, settings)
            except Exception as exc:  # unusable with these settings: every instance fails
                a["errors"].append(f"build: {exc}")
                a["n"] += len(iset.xs)
                a["failures"] += len(iset.xs)
                continue
            a["build_s"].append(backend.build_s)
            times, results = _solve_all(backend, iset.xs)
            a["t"].append(times)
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
    out: dict[str, Any] = {"instances": int(sum(len(s.xs) for s in sets)), "reference": "exact",
                           "budget_us": budget_us, "success_tol": SUCCESS_TOL,
                           "sets": {s.label: {"source": s.source, "instances": len(s.xs),
                                              "active_fraction": float(np.mean([s.loop.needs_qp(x)
                                                                                for x in s.xs]))}
                                    for s in sets},
                           "backends": {}}
    for label, a in acc.items():
        t = np.concatenate(a["t"]) if a["t"] else np.array([math.nan])
        entry = {**_stats(t), "success_rate": a["ok"] / a["n"] if a["n"] else 0.0,
                 "max_violation": _finite(a["viol"]), "max_deviation": _finite(a["dev"]), "failures": a["failures"],
                 "within_budget": float(np.mean(t <= budget_us)), "deadline_misses": int(np.sum(t > deadline_us)),
                 "build_ms": float(np.median(a["build_s"]) * 1e3) if a["build_s"] else None,
                 "errors": sorted(set(a["errors"]))[:3]}
        out["backends"][label] = entry
    out["_times"] = {label: np.concatenate(a["t"]).tolist() for label, a in acc.items() if a["t"]}
    return out


def wrapper_overhead(repeat: int = 5, seed: int = 0) -> dict[str, dict[str, float]]:
    """Median time of each wrapper against the solver's own API on the same QPs (P=3, N=2, exact ZOH).

    ``own_us``: the solver's API on precomputed (H, f, A, b); ``solve_u_us``: our backend's ``solve_u``
    (which also forms f and b from x); ``solve_us``: ``solve`` (the full record). Ratios are same-run.
    """
    import daqp
    import osqp
    import qpsolvers
    import quadprog
    import scipy.sparse as sp

    iset = next(s for s in random_sets(200, seed) if s.label == "random (exact, P=3, N=2)")
    qp = iset.mpc.constraint_qp
    datas = [qp.instance(x) for x in iset.xs]
    m = qp.A.shape[0]
    lower, sense = np.full(m, -1e30), np.zeros(m, dtype=np.int32)
    prob = osqp.OSQP()
    prob.setup(P=sp.csc_matrix(np.triu(qp.H)), q=np.zeros(qp.H.shape[0]), A=sp.csc_matrix(qp.A),
               l=np.full(m, -np.inf), u=np.full(m, np.inf), verbose=False)

    def own_osqp(d: Any) -> Any:
        prob.update(q=d.f, u=d.b)
        return prob.solve()

    own = {"daqp": lambda d: daqp.solve(d.H, d.f, d.A, d.b, lower, sense),
           "qpsolvers:daqp": lambda d: qpsolvers.solve_problem(qpsolvers.Problem(d.H, d.f, d.A, d.b), solver="daqp"),
           "qpsolvers:quadprog": lambda d: quadprog.solve_qp(d.H, -d.f, -d.A.T, -d.b, 0),
           "osqp": own_osqp}
    out = {}
    for name, fn in own.items():
        backend = make_backend(name, qp)
        fn(datas[0]), backend.solve(iset.xs[0])
        t_own = _median_us(fn, datas, repeat)
        t_u = _median_us(backend.solve_u, iset.xs, repeat)
        t_full = _median_us(backend.solve, iset.xs, repeat)
        out[name] = {"own_us": t_own, "solve_u_us": t_u, "solve_us": t_full, "solve_u_overhead": t_u / t_own - 1,
                     "solve_overhead": t_full / t_own - 1}
    exact = make_backend("exact", qp)
    out["exact"] = {"solve_u_us": _median_us(exact.solve_u, iset.xs, repeat),
                    "solve_us": _median_us(exact.solve, iset.xs, repeat)}
    return out


def call_times_us(fn: Any, args: Sequence[Any], repeat: int) -> np.ndarray:
    """Per-call wall times of ``fn(a)`` in microseconds, one call per argument, ``repeat`` passes."""
    times = []
    for _ in range(repeat):
        for a in args:
            t0 = time.perf_counter_ns()
            fn(a)
            times.append(time.perf_counter_ns() - t0)
    return np.array(times) / 1e3


def _median_us(fn: Any, args: Sequence[Any], repeat: int) -> float:
    return float(np.median(call_times_us(fn, args, repeat)))


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None
