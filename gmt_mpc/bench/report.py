"""The QP benchmark's reports: Markdown tables and the solve-time ECDF plot."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np


def overhead_markdown(table: dict[str, dict[str, float]]) -> str:
    """The wrapper-overhead table."""
    lines = ["| backend (P=3, N=2) | own API us | solve_u us | +% | solve us | +% |", "|---|---|---|---|---|---|"]
    for name, r in table.items():
        if "own_us" in r:
            lines.append(f"| {name} | {r['own_us']:.2f} | {r['solve_u_us']:.2f} | {100 * r['solve_u_overhead']:.0f} | "
                         f"{r['solve_us']:.2f} | {100 * r['solve_overhead']:.0f} |")
        else:
            lines.append(f"| {name} | - | {r['solve_u_us']:.2f} | - | {r['solve_us']:.2f} | - |")
    own = next((table[k]["own_us"] for k in ("daqp", "qpsolvers:daqp") if "own_us" in table.get(k, {})), None)
    if own:
        exact = table["exact"]["solve_u_us"]
        verdict = f"{own / exact:.1f}x faster" if exact < own else f"{exact / own:.1f}x slower"
        lines.append(f"\nexact solve_u ({exact:.2f} us) against DAQP's own API ({own:.2f} us), same run: "
                     f"exact is {verdict}")
    return "\n".join(lines)


def markdown(result: dict[str, Any]) -> str:
    """The benchmark as a Markdown table, fastest median first, with same-run ratios to ``exact``."""
    backends = result["backends"]
    base = backends.get("exact", {}).get("median_us")
    sets = ", ".join(f"{k}: {v['instances']}" for k, v in result["sets"].items())
    lines = [f"{result['instances']} instances ({sets})",
             f"reference: exact; success = same status, violation and deviation <= {result['success_tol']:g}; "
             f"budget {result['budget_us']:g} us", "",
             "| backend | median us | p95 | p99 | max | shgeom | x exact | success | max viol | max dev | "
             "failures | in budget | build ms |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    def speed(item: tuple[str, dict]) -> float:
        med = item[1]["median_us"]
        return med if math.isfinite(med) else math.inf

    for label, b in sorted(backends.items(), key=speed):
        ratio = f"{b['median_us'] / base:.1f}" if base and math.isfinite(b["median_us"]) else "-"
        lines.append(f"| {label} | {b['median_us']:.1f} | {b['p95_us']:.1f} | {b['p99_us']:.1f} | {b['max_us']:.0f} | "
                     f"{b['shgeom_us']:.1f} | {ratio} | {b['success_rate']:.3f} | {_fmt(b['max_violation'])} | "
                     f"{_fmt(b['max_deviation'])} | {b['failures']} | {b['within_budget']:.3f} | "
                     f"{_fmt(b['build_ms'], '.2f')} |")
    return "\n".join(lines)


def _fmt(v: float | None, spec: str = ".1e") -> str:
    return "-" if v is None else format(v, spec)


def ecdf_png(result: dict[str, Any], path: Path) -> None:
    """Solve-time ECDF per backend (log time axis)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 5.5))
    ax = fig.subplots()
    for label, t in sorted(result["_times"].items()):
        ts = np.sort(np.asarray(t))
        ax.step(ts, np.arange(1, ts.size + 1) / ts.size, where="post", lw=1, label=label)
    ax.axvline(result["budget_us"], color="k", ls="--", lw=0.8, label="budget")
    ax.set(xscale="log", xlabel="solve time (us)", ylabel="fraction of solves", title="QP backends: solve-time ECDF")
    ax.legend(fontsize=6, ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
