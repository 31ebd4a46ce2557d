"""``gmt-mpc solvers``: every QP backend gmt-mpc can drive, with its state here and what the benchmark found."""

from __future__ import annotations

from importlib import metadata
from typing import Any

from .timing import TIGHT, can_warm_start

#: What ``gmt-mpc bench qp`` found about a backend at its default settings (re-run it to check here).
CAVEATS = {
    "exact": "no warm_start setting (the warm column): every call starts from the previous call's active set",
    "osqp": "default tolerances (1e-3) miss the 1e-6 check on most active instances: use bench.TIGHT's settings",
    "qpsolvers:osqp": "default tolerances (1e-3) miss the 1e-6 check: use bench.TIGHT's settings",
    "qpsolvers:proxqp": "default tolerances miss the 1e-6 check on about a third of instances: use bench.TIGHT's",
    "qpsolvers:ecos": "warns 'inaccurate' on some instances; a conic solver, slow for these QPs",
    "qpsolvers:scs": "first-order: needs tight settings and is slow to 1e-6",
    "casadi:qpoases": "prints its banner once per process (captured by the benchmark)",
    "casadi:fatrop": "left out: as a conic it printed its matrices on every call and gave wrong answers",
    "casadi:superscs": "about 30 ms per solve and short of 1e-6 even at tight tolerances; not in bench qp by default",
    "casadi:qrqp": "reported wrong answers as solved on some instances (deviations to 1e2); slower warm-started",
    "casadi:hpipm": "reports 'failed' on about a third of instances whose answers are within 5e-7",
    "qpsolvers:clarabel": "short of 1e-6 on a few percent of instances even at tight tolerances",
    "qpsolvers:highs": "short of 1e-6 on a few percent of instances even at tight tolerances; ms per solve",
    "qpsolvers:piqp": "short of 1e-6 on under 1 % of instances even at tight tolerances",
    "qpsolvers:cvxopt": "raises ('domain error') on some instances; short of 1e-6 even at tight tolerances",
    "qpsolvers:qpalm": "default tolerances miss the 1e-6 check: use bench.TIGHT's settings",
}


def _package(name: str) -> str | None:
    from ..qp.qpsolvers_backend import PACKAGES

    family, _, solver = name.partition(":")
    if family == "qpsolvers":
        return PACKAGES.get(solver)
    return {"exact": "gmt-mpc", "osqp": "osqp", "daqp": "daqp", "casadi": "casadi"}.get(family)


def catalog() -> list[dict[str, Any]]:
    """One row per known backend: name, installed, version, how to install, warm start, tight settings, caveat."""
    from ..qp import registry

    usable = set(registry.available())
    rows = []
    for name in registry.known():
        pkg = _package(name)
        try:
            version = metadata.version(pkg) if pkg else "-"
        except metadata.PackageNotFoundError:
            version = "-"
        how = "-"
        if name not in usable:
            family, _, solver = name.partition(":")
            mod = registry._module(family)
            how = mod.missing(solver) if mod is not None and hasattr(mod, "missing") else registry.EXTRA
        rows.append({"backend": name, "installed": name in usable, "version": version, "install": how,
                     "warm_start": can_warm_start(name), "tight_settings": name in TIGHT,
                     "caveat": CAVEATS.get(name, "")})
    return rows


def table() -> str:
    """:func:`catalog` as aligned text."""
    lines = [f"{'backend':22s} {'state':14s} {'version':10s} {'warm':5s} caveat / how to install"]
    for r in catalog():
        state = "installed" if r["installed"] else "not installed"
        note = r["caveat"] if r["installed"] else r["install"]
        warm = "yes" if r["warm_start"] else "no"
        lines.append(f"{r['backend']:22s} {state:14s} {r['version']:10s} {warm:5s} {note}")
    return "\n".join(lines)
