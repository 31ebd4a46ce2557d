"""The files of a run (output.write_run) read back: the same numbers as the logs, every listed file there."""

import json

import numpy as np
import pytest

from gmt_mpc import config, metrics, output
from gmt_mpc.models.quadrotor import STATE_NAMES, X, Y, Z
from gmt_mpc.sim.loop import simulate
from gmt_mpc.sim.record import CONTROL_COLUMNS, GUIDANCE_COLUMNS


@pytest.fixture(scope="module")
def run():
    return simulate(config.load("paper-nominal", ["duration_s=2.0", "seed=4"]), progress=False)


def test_files_read_back(run, tmp_path):
    folder = tmp_path / "a" / "b"  # parents are made
    summary = output.write_run(run, folder, plots=False)
    assert sorted(p.name for p in folder.iterdir()) == ["scenario.toml", "summary.json", "timeseries.csv",
                                                         "timeseries.npz"]
    assert summary["files"] == ["scenario.toml", "timeseries.csv", "timeseries.npz"]
    on_disk = json.loads((folder / "summary.json").read_text())
    expected = metrics.summarise(run)
    for key in metrics.WALL_TIME_FIELDS:
        on_disk.pop(key), expected.pop(key)
    assert on_disk == {**expected, "files": summary["files"]}
    assert config.load(folder / "scenario.toml") == run.scenario


def test_npz_holds_the_logs(run, tmp_path):
    output.write_run(run, tmp_path, plots=False)
    with np.load(tmp_path / "timeseries.npz") as z:
        assert set(z.files) >= {"t", "target", "control_rows", "guidance_columns", "proposed.control",
                                "proposed.guidance", "fixed-altitude.control", "fixed-altitude.guidance"}
        np.testing.assert_array_equal(z["t"], run.t)
        np.testing.assert_array_equal(z["target"], run.exo.target[: run.steps])
        assert tuple(z["control_rows"]) == CONTROL_COLUMNS and tuple(z["guidance_columns"]) == GUIDANCE_COLUMNS
        for name, log in run.vehicles.items():
            np.testing.assert_array_equal(z[f"{name}.control"], log.control)
            np.testing.assert_array_equal(z[f"{name}.guidance"], log.guidance)


def test_csv_is_the_guidance_rate_table(run, tmp_path):
    output.write_run(run, tmp_path, plots=False)
    lines = (tmp_path / "timeseries.csv").read_text().splitlines()
    header = lines[0].split(",")
    expected = ["t", "target_x", "target_y", "target_z"]
    for name in run.vehicles:
        expected += [f"{name}.{s}" for s in STATE_NAMES] + [f"{name}.{c}" for c in GUIDANCE_COLUMNS[1:]]
        expected.append(f"{name}.in_view")
    assert header == expected
    assert lines[1].split(",")[0] == "0" and lines[2].split(",")[0] == "0.1"  # 10 significant digits, short
    import pandas as pd

    table = pd.read_csv(tmp_path / "timeseries.csv")
    n = run.scenario.rates.steps_per_guidance
    k = np.arange(0, run.steps, n)
    assert table.shape == (k.size, len(expected))

    def column(name):
        return table[name].to_numpy(dtype=float)
    np.testing.assert_allclose(column("t"), run.exo.t[k], rtol=1e-9)
    for axis, i in (("x", X), ("y", Y), ("z", Z)):
        np.testing.assert_allclose(column(f"target_{axis}"), run.exo.target[k, i], rtol=1e-9, atol=1e-12)
    for name, log in run.vehicles.items():
        for s in ("z", "x", "dpsi"):
            np.testing.assert_allclose(column(f"{name}.{s}"), log.control_column(s)[k], rtol=1e-9, atol=1e-12)
        for c in ("gamma", "e_x", "u_max_y"):
            np.testing.assert_allclose(column(f"{name}.{c}"), log.guidance_column(c), rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(column(f"{name}.in_view"), log.control_column("in_view")[k])


def test_figures_are_listed_after_the_data_files(run, tmp_path):
    summary = output.write_run(run, tmp_path)  # figures by default
    assert summary["files"][:3] == ["scenario.toml", "timeseries.csv", "timeseries.npz"]
    figures = summary["files"][3:]
    assert figures and all(f.endswith(".png") for f in figures)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*summary["files"], "summary.json"])


def test_the_temporary_file_is_hidden_and_keeps_the_suffix(tmp_path):
    """A half-written file is a hidden '.<name>.*<suffix>' beside the target (numpy's savez adds '.npz' to a
    name without it, which would write elsewhere than the file renamed into place)."""
    seen = []
    output.atomic_write(tmp_path / "timeseries.npz", lambda p: (seen.append(p), np.savez(p, a=np.arange(3))))
    assert seen[0].name.startswith(".timeseries.npz.") and seen[0].suffix == ".npz"
    with np.load(tmp_path / "timeseries.npz") as z:
        np.testing.assert_array_equal(z["a"], np.arange(3))


def test_writes_make_the_folders_they_need(tmp_path):
    path = tmp_path / "a" / "b" / "c.json"
    output.write_json(path, {"x": 1})
    assert path.read_text() == '{\n  "x": 1\n}\n'
