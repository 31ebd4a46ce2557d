"""The QP benchmark's reports: Markdown tables with every column explained, the ECDF plot, raw times, machine."""

from __future__ import annotations

import math
import os
import platform
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

#: Every column of :func:`markdown`'s table and what it means (printed above the table).
COLUMNS = {
    "backend [start]": "registry name; [warm]: each solve starts from the previous answer (exact: always, from "
                       "the previous call's active set and its cached regions), [cold]: from scratch; "
                       "@tight: tight tolerances (bench.TIGHT)",
    "solver us": "median wall time of the solver's own call (column 'solver API'), arguments formed beforehand",
    "call us": "median wall time of the toolkit's call backend.solve(x): forms f and b, calls the solver, "
               "builds the QPResult with its residuals",
    "wrapper us": "call us - solver us: the toolkit's share of each call",
    "p99 call": "99th percentile of call us",
    "max call": "slowest call, us",
    "shgeom call": f"shifted geometric mean of call us (shift {10:g} us, as qpbenchmark)",
    "call / exact call": "median call us over exact's median call us, same run (> 1: slower than exact)",
    "success": "fraction of instances with exact's status, rows holding to 1e-6 and u within 1e-6 of exact's",
    "max viol": "largest violation of a kept row over all answers",
    "max dev": "largest |u - u_exact| over all answers",
    "failures": "instances that were not a success",
    "in budget": "fraction of toolkit calls within the budget",
    "warnings": "warnings and printed lines of the solver, counted (not shown; the JSON lists them)",
    "build ms": "median set-up time of one backend object (once per QP, not per solve)",
    "solver API": "what 'solver us' times",
}


def markdown(result: dict[str, Any]) -> str:
    """The benchmark as a Markdown table, fastest median call first, with every column explained."""
    backends = result["backends"]
    base = next((b["call_median_us"] for b in backends.values() if b["backend"] == "exact"), None)
    sets = ", ".join(f"{k}: {v['instances']}" for k, v in result["sets"].items())
    lines = [f"{result['instances']} instances ({sets})",
             f"reference: exact; budget {result['budget_us']:g} us; times in microseconds, medians unless named", "",
             "Columns:", *[f"- **{k}**: {v}" for k, v in COLUMNS.items()], "",
             "| " + " | ".join(COLUMNS) + " |", "|---" * len(COLUMNS) + "|"]

    def speed(item: tuple[str, dict]) -> float:
        med = item[1]["call_median_us"]
        return med if med is not None else math.inf

    for label, b in sorted(backends.items(), key=speed):
        ratio = f"{b['call_median_us'] / base:.2f}" if base and b["call_median_us"] is not None else "-"
        times = " | ".join(_fmt(b[k], spec) for k, spec in (("solver_median_us", ".2f"), ("call_median_us", ".2f"),
                                                            ("wrapper_us", ".2f"), ("call_p99_us", ".1f"),
                                                            ("call_max_us", ".0f"), ("call_shgeom_us", ".1f")))
        lines.append(f"| {label} | {times} | {ratio} | "
                     f"{b['success_rate']:.3f} | {_fmt(b['max_violation'])} | {_fmt(b['max_deviation'])} | "
                     f"{b['failures']} | {b['within_budget']:.3f} | {b['warning_count']} | "
                     f"{_fmt(b['build_ms'], '.2f')} | {b['solver_api']} |")
    return "\n".join(lines)


def sizes_markdown(rows: list[dict[str, Any]]) -> str:
    """Issue 11's table: exact's bare solve against DAQP's own call at each (P, N), with the same-run ratio."""
    lines = ["exact against DAQP's own call, same run, same instances (closed-loop sequences of eq. (50) in full, "
             "bench.trajectories, as benchmarks/mpc_solve.py; the instances exact solves as optimal), medians in us. "
             "exact keeps the critical regions it meets: its first pass meets them, later passes find them cached "
             "(as a closed loop revisiting its active sets does).", "",
             "| P | N | exact.solve_u, first pass | exact.solve_u | exact.solve | public call | daqp.Model cold | "
             "daqp.Model warm | daqp.solve (one-shot) | exact.solve_u / daqp.Model cold | public / daqp.solve |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['P']} | {r['N']} | {r['exact_first_pass_us']:.2f} | {r['exact_solve_u_us']:.2f} | "
                     f"{r['exact_solve_us']:.2f} | {r['exact_public_us']:.2f} | "
                     f"{r['daqp_model_cold_us']:.2f} | {r['daqp_model_warm_us']:.2f} | {r['daqp_solve_us']:.2f} | "
                     f"{r['ratio']:.2f} | {r['public_ratio']:.2f} |")
    return "\n".join(lines)


def claims(result: dict[str, Any], sizes: list[dict[str, Any]]) -> list[str]:
    """The speed claims the command prints, each naming both sides and what was timed."""
    out = []
    for r in sizes:
        exact, daqp = r["exact_solve_u_us"], r["daqp_model_cold_us"]
        verdict = f"{daqp / exact:.2f}x faster" if exact < daqp else f"{exact / daqp:.2f}x slower"
        out.append(f"P={r['P']}, N={r['N']}: exact (exact.solve_u, regions cached, {exact:.2f} us; first pass "
                   f"{r['exact_first_pass_us']:.2f} us) is {verdict} than DAQP's own call (daqp.Model update + solve, "
                   f"cold, {daqp:.2f} us), same run")
        public, one_shot = r["exact_public_us"], r["daqp_solve_us"]
        verdict = f"{one_shot / public:.2f}x faster" if public < one_shot else f"{public / one_shot:.2f}x slower"
        out.append(f"P={r['P']}, N={r['N']}: the public call (LinearMPC.solve_constrained, {public:.2f} us) is "
                   f"{verdict} than daqp.solve ({one_shot:.2f} us, its data formed beforehand), same run")
    b = result["backends"]
    ex = next((v for v in b.values() if v["backend"] == "exact"), None)
    for start in ("warm", "cold"):
        dq = b.get(f"daqp [{start}]")
        if ex and dq and None not in (ex["call_median_us"], dq["call_median_us"]):
            out.append(f"all instances: exact's toolkit call (exact.solve) {ex['call_median_us']:.2f} us against "
                       f"daqp's toolkit call ({start}) {dq['call_median_us']:.2f} us, medians; their own calls: "
                       f"exact.solve_u {ex['solver_median_us']:.2f} us against daqp.Model ({start}) "
                       f"{dq['solver_median_us']:.2f} us")
    return out


def _fmt(v: float | None, spec: str = ".1e") -> str:
    return "-" if v is None else format(v, spec)


def machine() -> dict[str, Any]:
    """CPU model, cores, Python, BLAS threads and the version of every solver package."""
    from threadpoolctl import threadpool_info

    from ..qp.qpsolvers_backend import PACKAGES

    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            cpu = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), cpu)
    except OSError:
        pass
    versions = {}
    for pkg in sorted({"casadi", "numpy", "scipy", "qpsolvers", "osqp", "daqp", "gmt-mpc", *PACKAGES.values()}):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = "not installed"
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"cpu": cpu, "cores": os.cpu_count(), "usable_cores": usable, "python": platform.python_version(),
            "platform": platform.platform(), "blas_threads_during_timing": 1,
            "blas": [{k: i.get(k) for k in ("internal_api", "version", "num_threads")} for i in threadpool_info()],
            "versions": versions}


def save_raw(result: dict[str, Any], path: Path) -> None:
    """The per-instance times (``<row>.call_us``, ``<row>.solver_us``; ``set``: each instance's set index,
    ``set_labels``: the sets in that order) as NPZ, written atomically."""
    from ..output import atomic_write

    arrays = {k: np.asarray(v) for k, v in result["_raw"].items()}
    arrays["set_labels"] = np.array(list(result["sets"]))
    atomic_write(path, lambda p: np.savez(p, **arrays))


#: ECDF panels: backend family -> title.
FAMILY_TITLES = {"exact": "exact (ours)", "daqp": "DAQP (own API)", "osqp": "OSQP (own API)",
                 "qpsolvers": "qpsolvers", "casadi": "CasADi conic plugins"}


#: At most this many backends share an ECDF panel (a larger family is split over several panels).
PER_PANEL = 5


def ecdf_panels(backends: dict[str, dict[str, Any]]) -> list[tuple[str, list[str]]]:
    """(title, row labels) of each ECDF panel: one per backend family, split by :data:`PER_PANEL` backends."""
    panels = []
    for family, title in FAMILY_TITLES.items():
        names = list(dict.fromkeys(b["backend"] for b in backends.values() if b["backend"].partition(":")[0] == family))
        chunks = [names[i:i + PER_PANEL] for i in range(0, len(names), PER_PANEL)]
        for k, chunk in enumerate(chunks):
            labels = [lb for lb, b in backends.items() if b["backend"] in chunk]
            panels.append((title if len(chunks) == 1 else f"{title} ({k + 1}/{len(chunks)})", labels))
    return panels


def ecdf_figure(result: dict[str, Any], fig: Any = None) -> Any:
    """Toolkit-call time ECDF, one panel per backend family, exact's curve in grey in each, the budget line.

    A family of more than :data:`PER_PANEL` backends gets several panels. Each backend has one colour,
    its profiles a line style (warm solid, cold dashed, tight tolerances dotted); the legend sits under each
    panel. ``fig``: an empty figure to draw into (e.g. ``plt.figure()`` in a notebook); default a new one.
    """
    from matplotlib.figure import Figure

    raw, backends = result["_raw"], result["backends"]
    panels = ecdf_panels(backends)
    cols = min(2, len(panels))
    rows = math.ceil(len(panels) / cols)
    size = (6.0 * cols, 4.8 * rows)
    if fig is None:
        fig = Figure(figsize=size, layout="constrained")
    else:
        fig.set_size_inches(*size)
        fig.set_layout_engine("constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, sharex=True, sharey=True, squeeze=False)).ravel()
    exact = next((lb for lb, b in backends.items() if b["backend"] == "exact"), None)
    times = [t for k, t in raw.items() if k.endswith(".call_us")]
    finite = np.concatenate([t[np.isfinite(t)] for t in times]) if times else np.array([1.0])
    lo, hi = max(float(np.min(finite)) * 0.8, 0.1), max(float(np.max(finite)) * 1.25, result["budget_us"] * 1.5)
    for ax, (title, labels) in zip(axes, panels, strict=False):
        if exact and exact not in labels:
            _ecdf(ax, raw[f"{exact}.call_us"], color="0.6", lw=2.2, label=f"{exact} (reference)")
        colours = {name: f"C{i % 10}" for i, name in enumerate(dict.fromkeys(backends[lb]["backend"] for lb in labels))}
        for label in labels:
            style = ":" if "@tight" in label else ("-" if "[warm]" in label else "--")
            _ecdf(ax, raw[f"{label}.call_us"], color=colours[backends[label]["backend"]], ls=style, lw=1.3,
                  label=label)
        ax.axvline(result["budget_us"], color="k", ls="-.", lw=1.0, label=f"budget {result['budget_us']:g} us")
        ax.set(xscale="log", xlim=(lo, hi), ylim=(0, 1.02), title=title)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, frameon=False)
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    fig.supxlabel("toolkit call time backend.solve(x) (us, log)")
    fig.supylabel("fraction of instances solved within")
    fig.suptitle("QP backends on the eq. (50) instances: call-time ECDF per family (solid warm, dashed cold, "
                 "dotted tight)")
    return fig


def _ecdf(ax: Any, t: np.ndarray, **kw: Any) -> None:
    ts = np.sort(t[np.isfinite(t)])
    if ts.size:
        ax.step(ts, np.arange(1, ts.size + 1) / t.size, where="post", **kw)


def ecdf_png(result: dict[str, Any], path: Path) -> None:
    """:func:`ecdf_figure` as a PNG, written atomically."""
    from ..output import atomic_write

    fig = ecdf_figure(result)
    atomic_write(path, lambda p: fig.savefig(p, dpi=130, format="png"))
