"""Every notebook runs from top to bottom (reduced mode) and is committed without outputs."""

import json
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from tests import notebook_checks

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
    """Each notebook runs, and what it shows is what the library computes (tests/notebook_checks.py reads the
    values the notebook keeps in named variables, after its last cell, and checks them)."""
    monkeypatch.setenv("GMT_MPC_NOTEBOOK_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    probe = notebook_checks.PROBES.get(path.stem)
    if probe:
        nb.cells.append(nbformat.v4.new_code_cell(probe))
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    if probe:
        shown = "".join(o.get("text", "") for c in nb.cells[:-1] if c.cell_type == "code" for o in c.outputs)
        notebook_checks.CHECKS[path.stem](json.loads(nb.cells[-1].outputs[-1]["text"]), shown)
