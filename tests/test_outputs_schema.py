"""Outputs that explain themselves (issue 14): the summary.json schema against real summaries, docs/outputs.md,
QP statuses as strings, true and measured errors, `gmt-mpc schema`, `gmt-mpc solvers`, `python -m gmt_mpc`."""

import json
import subprocess
import sys
from pathlib import Path

import jsonschema
import numpy as np
import pandas as pd
import pytest

import gmt_mpc as g
from gmt_mpc import cli, schema
from gmt_mpc.output import write_run
from gmt_mpc.qp import QPStatus, known

ROOT = Path(__file__).parents[1]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("run")
    res = g.simulate(g.load_scenario("constrained", ["duration_s=25"]), progress=False)
    summary = write_run(res, folder, plots=False)
    return res, summary, folder


def _paths(data, prefix=""):
    for key, val in data.items():
        path = f"{prefix}{key}"
        if prefix.endswith("vehicles."):
            path = f"{prefix}<vehicle>"
        yield path
        if isinstance(val, dict) and key != "versions":
            yield from _paths(val, f"{path}.")


def test_a_real_summary_validates_against_the_shipped_schema(run):
    folder = run[2]
    on_disk = json.loads((folder / "summary.json").read_text())
    jsonschema.validate(on_disk, schema.summary_schema())
    broken = {**on_disk, "unexplained_field": 1}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(broken, schema.summary_schema())


def test_schema_covers_every_field_of_a_summary_and_nothing_else(run):
    _, summary, _ = run
    in_summary = set(_paths(json.loads(json.dumps(summary))))
    in_schema = {p for p, _ in schema.fields() if not p.startswith("versions.")} | {"versions"}
    assert in_summary == in_schema


def test_every_field_has_a_unit_and_a_meaning():
    for path, sub in schema.fields():
        assert sub.get("unit") and sub.get("description"), path


def test_docs_outputs_md_is_the_rendered_schema():
    assert (ROOT / "docs" / "outputs.md").read_text(encoding="utf-8") == schema.markdown()


def test_cli_schema_prints_the_shipped_file(capsys):
    assert cli.main(["schema"]) == 0
    assert json.loads(capsys.readouterr().out) == schema.summary_schema()


def test_cli_solvers_lists_every_known_backend(capsys):
    assert cli.main(["solvers"]) == 0
    out = capsys.readouterr().out.splitlines()
    listed = {line.split()[0] for line in out[1:]}
    assert listed == set(known())
    exact = next(line for line in out if line.startswith("exact "))
    assert "installed" in exact and g.__version__ in exact


def test_python_dash_m_is_the_command():
    out = subprocess.run([sys.executable, "-m", "gmt_mpc", "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == f"gmt-mpc {g.__version__}"


def test_qp_status_strings_in_the_csv_and_names_in_the_npz(run):
    _, summary, folder = run
    csv = pd.read_csv(folder / "timeseries.csv")
    npz = np.load(folder / "timeseries.npz")
    names = list(npz["qp_status_names"])
    assert names == [s.value for s in QPStatus]
    status = csv["proposed.qp_status"]
    assert set(status) <= set(names)
    column = list(npz["guidance_columns"]).index("qp_status")
    codes = npz["proposed.guidance"][: len(csv), column].astype(int)
    assert list(status) == [names[c] for c in codes]
    optimal_z = int((status == "optimal").sum())
    assert optimal_z == summary["vehicles"]["proposed"]["qp_outcomes"]["z"]["optimal"] > 0


def test_true_errors_come_from_the_true_positions(run):
    res, summary, folder = run
    npz = np.load(folder / "timeseries.npz")
    rows = list(npz["control_rows"])
    for name in res.vehicles:
        control = npz[f"{name}.control"]
        ex = control[:, rows.index("x")] - npz["target"][:, 2]  # target columns: the model's states (z, dz, x, ...)
        assert summary["vehicles"][name]["max_abs_ex_true"] == pytest.approx(np.max(np.abs(ex)))


def test_without_sensor_errors_measured_is_a_subsample_of_true():
    res = g.simulate(g.load_scenario("paper-nominal", ["duration_s=10", "sensors.mode=none"]), progress=False)
    v = g.summarise(res)["vehicles"]["proposed"]
    assert v["max_abs_ex"] <= v["max_abs_ex_true"] + 1e-9
    assert v["max_abs_ex"] == pytest.approx(v["max_abs_ex_true"], rel=0.1)
