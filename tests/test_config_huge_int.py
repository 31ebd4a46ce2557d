"""An integer too large for a float, in a TOML file or an override, is a one-line error (round ten: a reader of
sim-loop's survivors found it raised a bare OverflowError: a traceback, exit 1)."""

from __future__ import annotations

import pytest

from gmt_mpc import cli, config
from gmt_mpc.errors import ConfigError

HUGE = "9" * 400  # 10**400 - 1: 1329 bits; floats end near 1.8e308 (1024 bits)


def test_an_override_too_large_for_a_float_is_named():
    with pytest.raises(ConfigError, match=r"^duration_s \(an integer of 1329 bits\) must be finite: it is too "
                                          r"large for a float$"):
        config.load("paper-nominal", [f"duration_s={HUGE}"])


def test_an_entry_of_an_array_is_named_by_its_index(tmp_path):
    path = tmp_path / "huge.toml"
    path.write_text(f"[sensors]\naccel_error_mps2 = [{HUGE}, -0.4, 0.1]\n")
    with pytest.raises(ConfigError, match=r"sensors\.accel_error_mps2\[0\] \(an integer of 1329 bits\) must be "
                                          r"finite"):
        config.load(str(path))


def test_the_largest_int_a_float_holds_is_accepted():
    """2**1023 (1024 bits) converts; the rule is the float range, not a number of digits."""
    sc = config.load("paper-nominal", [f"target.position_m=[{2**1023}, 0.0]"])
    assert sc.target.position_m[0] == float(2**1023)


def test_the_command_line_says_it_in_one_line(capsys):
    assert cli.main(["show", "paper-nominal", "--set", f"duration_s={HUGE}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("gmt-mpc: error: duration_s (an integer of 1329 bits) must be finite")
