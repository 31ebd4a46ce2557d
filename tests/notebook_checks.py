"""What each notebook shows, checked against the library (used by tests/test_notebooks.py).

A probe is a cell appended after a notebook's last one: it prints, as JSON, values the notebook keeps in
named variables. The check compares them, and the numbers the notebook printed, with an independent
computation in the test process. The notebooks' variables these rely on:

* ``paper_figures``: ``DURATION``, ``nominal`` and ``burst`` (the SimResults of paper-nominal and
  paper-accel-error), and a printed line per scenario ``<name> {vehicle: (gamma_min, fov_retention)}``.
* ``qp_backends``: ``mpc``, ``e``, ``lower`` and a printed line per solver ``<name> u = [...]``.
* ``qr_tuning``: ``poles(Ts, P, N, Q, R)`` (continuous-time closed-loop poles) and the sweep ``rows``
  over ``GRID_QE`` x ``GRID_R``.
"""

from __future__ import annotations

import ast
import re

import numpy as np
import quadprog

import gmt_mpc as g
from tests.test_mpc import lstsq_optimum

PROBES = {
    "paper_figures": """
import json as _json
print(_json.dumps({"duration": DURATION, "figures": {
    name: {v: [s["gamma_min"], s["fov_retention"]] for v, s in g.summarise(res)["vehicles"].items()}
    for name, res in (("paper-nominal", nominal), ("paper-accel-error", burst))}}))
""",
    "qp_backends": """
import json as _json
_d = mpc.constraint_qp.instance(np.append(e, lower))
print(_json.dumps({"H": _d.H.tolist(), "f": _d.f.tolist(), "A": _d.A.tolist(), "b": _d.b.tolist(),
                   "kept": list(mpc.constraint_qp.kept)}))
""",
    "qr_tuning": """
import json as _json
_s = poles(0.1, 10, 3, [30, 10, 30], 1.0)
print(_json.dumps({"poles": [[z.real, z.imag] for z in _s], "rows": len(rows), "grid": len(GRID_QE) * len(GRID_R)}))
""",
}


def check_paper_figures(values: dict, shown: str) -> None:
    """The notebook's runs are the library's paper-nominal and paper-accel-error over DURATION, and the
    printed (gamma_min, fov_retention) are theirs."""
    for name, figures in values["figures"].items():
        res = g.simulate(g.load_scenario(name, [f"duration_s={values['duration']}"]), progress=False)
        mine = g.summarise(res)["vehicles"]
        assert figures == {v: [s["gamma_min"], s["fov_retention"]] for v, s in mine.items()}, name
        line = re.search(rf"^{re.escape(name)} (\{{.*\}})$", shown, re.M)
        assert line, f"the notebook does not print the figures of {name}"
        printed = ast.literal_eval(line.group(1))
        assert printed == {v: (round(s["gamma_min"], 3), s["fov_retention"]) for v, s in mine.items()}


def check_qp_backends(values: dict, shown: str) -> None:
    """Every solver's printed u is the solution of the notebook's QP by quadprog (Goldfarb-Idnani)."""
    H, f, A, b = (np.array(values[k]) for k in ("H", "f", "A", "b"))
    keep = values["kept"]
    ref = quadprog.solve_qp(H, -f, -A[keep].T, -b[keep], 0)[0]
    lines = re.findall(r"^(\S+)\s+u = \[([^\]]*)\]", shown, re.M)
    assert "exact" in {name for name, _ in lines}
    for name, u in lines:
        np.testing.assert_allclose(np.array(u.split(), dtype=float), ref, atol=2e-6, err_msg=name)


def check_qr_tuning(values: dict, shown: str) -> None:
    """The plotted 'shipped' poles are log(eig(A + B K_0)) / Ts with K_0 from an independent least squares, and
    the sweep has one row per grid point and vehicle."""
    model = g.ErrorModel(0.1, "exact")
    # the first move is linear in e: its gain's columns are the first moves for the unit errors
    k0 = np.array([lstsq_optimum(model.A, model.B, 10, 3, np.array([30.0, 10, 30]), np.ones(3), unit)[0]
                   for unit in np.eye(3)])
    z = np.linalg.eigvals(model.A + model.B @ k0[None, :])
    expected = np.sort_complex(np.log(z.astype(complex)) / 0.1)
    got = np.sort_complex(np.array([complex(re_, im) for re_, im in values["poles"]]))
    np.testing.assert_allclose(got, expected, rtol=1e-7)
    assert values["rows"] == 2 * values["grid"]  # the scenario's two vehicles


CHECKS = {"paper_figures": check_paper_figures, "qp_backends": check_qp_backends, "qr_tuning": check_qr_tuning}
