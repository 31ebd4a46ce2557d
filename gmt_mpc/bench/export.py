"""The benchmark's QPs as a qpbenchmark test set (``gmt-mpc bench qp --export DIR``).

Layout, as qpbenchmark's own test sets (github.com/qpsolvers/qpbenchmark):

* ``DIR/data/NAME.npz``: one problem each, written by ``qpbenchmark.Problem.save`` (qpsolvers' format:
  ``P, q, G, h, A, b, lb, ub``), the QP of eq. (50) with its kept rows (rows with no input in them are left
  out, as every backend gets them) and the simple-bound rows as ``lb``/``ub``;
* ``DIR/solutions.json``: ``{NAME: {"x": [...], "status": ..., "objective": ...}}``, the exact solver's answer;
* ``DIR/gmt_mpc_qpbenchmark.py``: the test-set module. ``python DIR/gmt_mpc_qpbenchmark.py run`` runs
  qpbenchmark on it (results in ``DIR/results/``); the ``qpbenchmark`` command needs ``--results-path``
  before the module (``qpbenchmark --results-path DIR/results/x.csv DIR/gmt_mpc_qpbenchmark.py run``).

Only instances the exact solver solves as ``optimal`` are exported: a softened instance has no point in
its hard QP, and qpbenchmark would score every solver as failing it.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..qp import make_backend
from ..qp.problem import QPStatus
from ..qp.qpsolvers_backend import QpsolversBackend
from .instances import InstanceSet

MODULE = "gmt_mpc_qpbenchmark.py"

_TEST_SET = '''"""gmt-mpc's eq. (50) QPs as a qpbenchmark test set (written by ``gmt-mpc bench qp --export``).

    python {module} run --author NAME    # results and report in results/ beside this file
    qpbenchmark --results-path results/gmt_mpc_qpbenchmark.csv {module} run --author NAME
"""

import json
from pathlib import Path

import qpbenchmark

HERE = Path(__file__).resolve().parent


class GmtMpcQpbenchmark(qpbenchmark.TestSet):
    """Recorded closed-loop and seeded random altitude QPs of gmt-mpc (eq. 50), dense and small."""

    @property
    def description(self) -> str:
        return "gmt-mpc: the altitude MPC's constraint QPs (eq. 50), recorded in closed loop and random"

    @property
    def title(self) -> str:
        return "gmt-mpc eq. (50) test set"

    @property
    def sparse_only(self) -> bool:
        return False

    def __iter__(self):
        for path in sorted((HERE / "data").glob("*.npz")):
            yield qpbenchmark.Problem.load(str(path))

    def solutions(self) -> dict:
        """The exact solver's answers, by problem name."""
        return json.loads((HERE / "solutions.json").read_text())


if __name__ == "__main__":
    from qpbenchmark.benchmark import main

    main(test_set_path=__file__, results_path=str(HERE / "results" / "gmt_mpc_qpbenchmark.csv"))
'''


def _problem_class() -> Any:
    """qpbenchmark's ``Problem`` (its ``save`` is qpsolvers'; qpsolvers' ``Problem`` without qpbenchmark)."""
    try:
        from qpbenchmark import Problem

        return Problem
    except ImportError:
        import qpsolvers

        class Problem(qpsolvers.Problem):  # the same file format, by the same save()
            def __init__(self, *args: Any, name: str) -> None:
                super().__init__(*args)
                self.name = name

        return Problem


def problem_name(iset: InstanceSet, i: int) -> str:
    """A name in qpbenchmark's style (upper case, no spaces): e.g. ``GMTMPC_RANDOM_BOUNDED_EXACT_P3N2_0007``,
    ``GMTMPC_RECORDED_CONSTRAINED_EXACT_P10N3_0002``."""
    label = iset.label if iset.source == "random" else f"recorded {iset.label}"
    stem = re.sub(r"[^A-Z0-9]+", "_", label.upper().replace("P=", "P").replace(", N=", "N")).strip("_")
    return f"GMTMPC_{stem}_{i:04d}"


def export(sets: Sequence[InstanceSet], folder: Path, per_set: int | None = None) -> dict[str, int]:
    """Write the instance sets as a qpbenchmark test set in ``folder``; returns counts (exported, skipped).

    ``per_set`` caps the instances taken from each set (the first ones; None: all).
    """
    from ..output import atomic_write, write_json, write_text

    problem = _problem_class()
    solutions: dict[str, dict[str, Any]] = {}
    skipped = 0
    (folder / "data").mkdir(parents=True, exist_ok=True)
    (folder / "results").mkdir(exist_ok=True)
    for iset in sets:
        qp = iset.loop.qp
        exact = make_backend("exact", qp)
        former = QpsolversBackend("daqp", qp)  # only its problem(): qpsolvers' form of the kept rows
        for i, x in enumerate(iset.xs[:per_set]):
            ref = exact.solve(x)
            if ref.status != QPStatus.OPTIMAL:
                skipped += 1
                continue
            q = former.problem_at(x)
            name = problem_name(iset, i)
            prob = problem(q.P, q.q, q.G, q.h, None, None, q.lb, q.ub, name=name)
            atomic_write(folder / "data" / f"{name}.npz", lambda p, prob=prob: prob.save(str(p)))
            u = np.asarray(ref.u, dtype=float)
            solutions[name] = {"x": u.tolist(), "status": str(ref.status), "set": iset.label,
                               "objective": float(0.5 * u @ q.P @ u + q.q @ u)}
    write_json(folder / "solutions.json", solutions)
    write_text(folder / MODULE, _TEST_SET.replace("{module}", MODULE))
    return {"exported": len(solutions), "skipped_softened": skipped}
