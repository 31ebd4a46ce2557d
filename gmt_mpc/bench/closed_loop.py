"""Each QP backend driving the same closed loop: wall time and outcome, against the exact solver's."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ..build import load
from ..metrics import summarise
from ..qp import available
from ..sim.loop import simulate


def _flown(sc: Any) -> Any:
    """The closed loop of scenario ``sc``; a run a stop (Ctrl-C) cut short raises KeyboardInterrupt: its
    figures are a part of the scenario's, and would be tabled as the whole."""
    res = simulate(sc, progress=False)
    if res.interrupted:
        raise KeyboardInterrupt
    return res


def closed_loop_benchmark(scenario: str = "paper-nominal", solvers: Sequence[str] | None = None,
                          overrides: Sequence[str] = ()) -> dict[str, dict[str, Any]]:
    """Each backend drives the same scenario: wall time, fallbacks, QP failures, gamma_min, retention."""
    out = {}
    for name in solvers or available():
        sc = load(scenario, [*overrides, f'translational.qp_solver="{name}"'])
        res = _flown(sc)
        s = summarise(res)
        out[name] = {"wall_s": res.sim_wall_s, "diverged_at_s": s["diverged_at_s"],
                     **{f"{v}.{k}": s["vehicles"][v][k] for v in s["vehicles"]
                        for k in ("fallback_count", "qp_failures", "gamma_min", "fov_retention")}}
    return out


#: The NMPC solvers ``bench closed-loop`` runs by default (gmt_mpc.nmpc.solver names; ``--nmpc`` for others).
NMPC_SOLVERS = ("ipopt",)


def nmpc_closed_loop_benchmark(scenario: str = "paper-nominal", solvers: Sequence[str] = NMPC_SOLVERS,
                               overrides: Sequence[str] = ()) -> dict[str, dict[str, Any]]:
    """Each NMPC solver flies the ``nmpc-fov`` vehicle alone on the same scenario: wall time, NLP solve
    times (us), iterations, failures, deadline misses and FOV retention."""
    out = {}
    for name in solvers:
        sc = load(scenario, [*overrides, 'vehicles=["nmpc-fov"]', f'nmpc.solver="{name}"'])
        res = _flown(sc)
        v = summarise(res)["vehicles"]["nmpc-fov"]
        out[f"nmpc:{name}"] = {"wall_s": res.sim_wall_s, **{f"nlp_{k}_us": x for k, x in v["nlp_solve_us"].items()},
                               "nlp_iter_median": v["nlp_iterations"]["median"], "nlp_failures": v["nlp_failures"],
                               "nlp_deadline_misses": v["nlp_deadline_misses"], "fov_retention": v["fov_retention"]}
    return out


def same_outcome(table: dict[str, dict[str, Any]], reference: str = "exact") -> dict[str, bool]:
    """For each backend: the same fallbacks, gamma_min (to 1e-6) and retention as exact.

    Answers that failed validation were replaced by exact's, so a backend with QP failures is compared too;
    its failures are in their own column.
    """
    ref = table[reference]
    skip = ("wall_s",)
    return {name: all(abs(row[k] - ref[k]) <= 1e-6 if k.endswith("gamma_min") else row[k] == ref[k]
                      for k in row if k not in skip and not k.endswith("qp_failures")
                      and row[k] is not None and ref[k] is not None)
            for name, row in table.items()}


def closed_loop_markdown(table: dict[str, dict[str, Any]]) -> str:
    """The closed-loop benchmark as a Markdown table, with the same-outcome check against exact."""
    cols = [c for c in next(iter(table.values())) if c != "diverged_at_s"]
    same = same_outcome(table) if "exact" in table else {}
    lines = ["| backend | " + " | ".join(cols) + " | same outcome as exact |", "|---" * (len(cols) + 2) + "|"]
    for name, row in table.items():
        cells = " | ".join(f"{row[c]:.4g}" if isinstance(row[c], float) else str(row[c]) for c in cols)
        verdict = {True: "yes", False: "NO"}.get(same.get(name), "-")
        lines.append(f"| {name} | {cells} | {verdict} |")
    return "\n".join(lines)
