"""The gmt-mpc command: outputs, the show -> run round trip, and every bad-input path."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from gmt_mpc import cli, config

SHORT = ["--set", "duration_s=3", "--quiet"]


def run_cli(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_list(capsys):
    code, out, _ = run_cli(capsys, "list")
    assert code == 0
    lines = out.strip().splitlines()
    assert {line.split()[0] for line in lines} >= {"paper-nominal", "paper-accel-error", "terrain", "paper-literal"}


def test_run_writes_the_outputs(capsys, tmp_path):
    out_dir = tmp_path / "run"
    code, out, err = run_cli(capsys, "run", "--out", str(out_dir), "--set", "duration_s=4")
    assert code == 0, err
    assert "real-time factor" in out and "fov_retention" in out
    s = json.loads((out_dir / "summary.json").read_text())
    for key in ("scenario", "seed", "duration_s", "sim_wall_s", "realtime_factor", "vehicles"):
        assert key in s
    assert s["scenario"] == "paper-nominal" and s["duration_s"] == 4.0
    keys = {"gamma_min", "lambda_min", "fov_retention", "first_loss_s", "max_abs_ex", "max_abs_ey", "rms_exy",
            "motor_min", "motor_max", "saturated_steps", "fallback_count", "qp_failures", "qp_solve_us"}
    assert set(s["vehicles"]) == {"proposed", "fixed-altitude"}
    for v in s["vehicles"].values():
        assert keys <= set(v) and set(v["qp_solve_us"]) == {"median", "p99", "max"}
    for f in ("timeseries.csv", "timeseries.npz", "scenario.toml", "fig04_trajectories_3d.png", "fig13_criteria.png",
              "footprint.png"):
        assert (out_dir / f).is_file(), f
    assert config.load(out_dir / "scenario.toml") == config.load("paper-nominal", ["duration_s=4"])
    header = (out_dir / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "t" and "proposed.gamma" in header and "fixed-altitude.in_view" in header


def test_existing_folder_is_not_overwritten(capsys, tmp_path):
    out_dir = tmp_path / "run"
    assert run_cli(capsys, "run", "--out", str(out_dir), "--no-plots", *SHORT)[0] == 0
    code, _, err = run_cli(capsys, "run", "--out", str(out_dir), "--no-plots", "--set", "duration_s=3")
    assert code == 0 and "writing to" in err
    assert (tmp_path / "run-2" / "summary.json").is_file()
    assert run_cli(capsys, "run", "--out", str(out_dir), "--no-plots", "--force", *SHORT)[0] == 0
    assert not (tmp_path / "run-3").exists()


def test_seed_and_solver_options(capsys, tmp_path):
    code, _, _ = run_cli(capsys, "run", "--out", str(tmp_path / "a"), "--seed", "4", "--qp-solver", "exact",
                         "--no-plots", *SHORT)
    assert code == 0
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s["seed"] == 4 and s["qp_solver"] == "exact"


def test_diverged_run_exits_1_and_keeps_partial_results(capsys, tmp_path):
    code, _, err = run_cli(capsys, "run", "paper-literal", "--out", str(tmp_path / "lit"), "--no-plots", "--quiet")
    assert code == cli.EXIT_DIVERGED
    assert "diverged" in err
    s = json.loads((tmp_path / "lit" / "summary.json").read_text())
    assert s["diverged_at_s"] is not None and s["complete"] is False


@pytest.mark.parametrize(("argv", "match"), [
    (["run", "paper-nominl"], "unknown scenario 'paper-nominl' (did you mean 'paper-nominal'?)"),
    (["run", "/nonexistent/s.toml"], "cannot read scenario file"),
    (["run", "--set", "translational.NN=2"], "did you mean translational.N?"),
    (["run", "--set", "translational.N=x2"], "translational.N"),
    (["run", "--set", "translational.Q=[1,2"], "cannot parse value"),
    (["run", "--set", "translational.N=30"], "translational.N (30) must be <= translational.P (10)"),
    (["run", "--qp-solver", "gurobi"], "translational.qp_solver: solver ('gurobi') is unknown; available: exact"),
    (["run", "--qp-solver", "qpsolvers:mosek"], "is known but not installed"),
    (["run", "--seed", "-1"], "seed (-1) must be >= 0"),
    (["show", "nosuch"], "unknown scenario"),
    (["run", "--bogus-flag"], "unrecognized arguments"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, argv, match):
    code, out, err = run_cli(capsys, *argv)
    assert code == 2 and out == ""
    assert match in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_invalid_toml_and_unknown_key_in_a_file(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[translational\n")
    code, _, err = run_cli(capsys, "run", str(bad))
    assert code == 2 and "invalid TOML" in err and len(err.strip().splitlines()) == 1
    typo = tmp_path / "typo.toml"
    typo.write_text("[camera]\nfov = [60, 60]\n")
    code, _, err = run_cli(capsys, "run", str(typo))
    assert code == 2 and "unknown key camera.fov (did you mean camera.fov_deg?)" in err


def test_debug_shows_the_traceback():
    with pytest.raises(config.ConfigError):
        cli.main(["--debug", "run", "nosuch"])


def console_script():
    """The installed gmt-mpc script: on PATH, or beside this interpreter (an unactivated venv)."""
    beside = Path(sys.executable).with_name("gmt-mpc")
    found = shutil.which("gmt-mpc") or (str(beside) if beside.exists() else None)
    assert found, "the gmt-mpc console script is not installed"
    return found


def test_console_script_show_then_run_round_trip(tmp_path):
    exe = console_script()
    shown = subprocess.run([exe, "show", "terrain"], capture_output=True, text=True, check=True).stdout
    path = tmp_path / "terrain.toml"
    path.write_text(shown)
    again = subprocess.run([exe, "show", str(path)], capture_output=True, text=True, check=True).stdout
    assert again == shown
    res = subprocess.run([exe, "run", str(path), "--out", str(tmp_path / "out"), "--no-plots", "--quiet",
                          "--set", "duration_s=2"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["scenario"] == "terrain"


def test_module_entry_point():
    res = subprocess.run([sys.executable, "-m", "gmt_mpc.cli", "list"], capture_output=True, text=True)
    assert res.returncode == 0 and "paper-nominal" in res.stdout
