"""Every notebook runs from top to bottom (reduced mode), is committed without outputs, and its last cell's
numbers agree with the library computed here."""

import json
import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parents[1] / "notebooks").glob("*.ipynb"))


def test_the_three_notebooks_are_there():
    assert {p.stem for p in NOTEBOOKS} >= {"qr_tuning", "paper_figures", "qp_backends"}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_committed_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"{path.name} has outputs"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, monkeypatch, tmp_path):
    monkeypatch.setenv("GMT_MPC_NOTEBOOK_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    assert os.environ.get("GMT_MPC_NOTEBOOK_QUICK") == "1"
    last = next(c for c in reversed(nb.cells) if c.cell_type == "code")
    numbers = json.loads("".join(o.get("text", "") for o in last.outputs if o.output_type == "stream"))
    CHECKS[path.stem](numbers)


def _check_qr_tuning(n):
    import numpy as np

    import gmt_mpc as g
    from gmt_mpc import tuning

    report = tuning.report(g.load_scenario("paper-nominal"))
    assert n["separation_dominant"] == pytest.approx(report["separation_dominant"])
    assert n["seeds"] == [0]
    run = g.simulate(g.load_scenario("paper-nominal", ["seed=0", f"duration_s={n['nominal_s']}"]), progress=False)
    assert n["gamma_min_worst"] == pytest.approx(g.summarise(run)["vehicles"]["proposed"]["gamma_min"])
    still = ["sensors.mode=none", "target.segments=[]", "initial.xi=[7.0,0,2.0,0,0.0,0]", f"duration_s={n['step_s']}",
             *[f"disturbance.{a}.amplitude=0" for a in ("x", "y", "z", "phi", "theta", "psi")]]
    step = g.simulate(g.load_scenario("paper-nominal", still), progress=False)
    e_x = step.vehicles["proposed"].control_column("x") - step.exo.target[: step.steps, 2]
    overshoot = max(0.0, float(np.max(-e_x / e_x[0]))) * 100  # y = 1 - e/e0 goes 0 -> 1: overshoot = max(y) - 1
    assert n["overshoot"] == pytest.approx(overshoot, rel=1e-6, abs=1e-9)


def _check_qp_backends(n):
    import numpy as np

    import gmt_mpc as g

    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=10, N=3, Q=[30, 10, 30], R=1.0)
    u = mpc.solve_constrained(np.array([-1.95, -2.0, 0.0]), -2.0).u
    assert np.allclose(n["u_exact"], u, atol=1e-12)
    assert n["exact_worst_margin"] >= -1e-9 and n["instances"] > 400


def _check_paper_figures(n):
    import gmt_mpc as g

    runs = {name: g.summarise(g.simulate(g.load_scenario(name, [f"duration_s={n['duration_s']}"]), progress=False))
            for name in ("paper-nominal", "paper-accel-error")}
    assert n["nominal_gamma_min"] == pytest.approx(runs["paper-nominal"]["vehicles"]["proposed"]["gamma_min"])
    q2 = runs["paper-accel-error"]["vehicles"]["fixed-altitude"]
    assert n["burst_q2_retention"] == pytest.approx(q2["fov_retention"])


CHECKS = {"qr_tuning": _check_qr_tuning, "qp_backends": _check_qp_backends, "paper_figures": _check_paper_figures}
