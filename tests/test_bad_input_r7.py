"""Bad input that gave a traceback or pointed at the wrong line, found by round seven's mutation readers:
a folder name the file system refuses, a bound too large for a float, and the bundled-scenario warning."""

import warnings
from pathlib import Path

import numpy as np
import pytest

import gmt_mpc as g
from gmt_mpc import cli, config
from gmt_mpc.errors import ParameterError


def test_an_output_folder_name_too_long_is_a_one_line_error(tmp_path, capsys):
    out = tmp_path / ("n" * 300)  # NAME_MAX is 255 on Linux: Python 3.11's is_dir raised OSError here
    args = ["run", "paper-nominal", "--set", "duration_s=0.1", "--no-plots", "--quiet", "--out", str(out)]
    assert cli.main(args) == cli.EXIT_OUTPUT  # 3: the results cannot be written (docs/reliability.md)
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("gmt-mpc: error: --out ")
    assert err == f"gmt-mpc: error: --out {str(out)!r} cannot be used: File name too long"


def test_a_bound_too_large_for_a_float_is_named():
    mpc = g.LinearMPC(g.ErrorModel(0.1), P=10, N=10, Q=[500.0, 500.0, 1000.0], R=1.0)
    with pytest.raises(ParameterError, match=r"^lower must be finite \(an entry is too large for a float\)$"):
        mpc.solve_constrained(np.array([2.0, -1.0, 0.0]), lower=[10**400] * 10)


def test_the_bundled_scenario_warning_points_at_the_callers_line(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("paper-nominal").write_text("not read\n", encoding="utf-8")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        config.load("paper-nominal")
    said = [w for w in caught if "is the bundled scenario" in str(w.message)]
    assert len(said) == 1 and said[0].filename == __file__
