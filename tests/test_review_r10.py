"""Round ten's review of its own stop handling and inputs: every held signal is delivered, and an integer with
more digits than Python reads is a one-line error (a TOML file, an override), not a traceback."""

from __future__ import annotations

import signal
import sys

import pytest

from gmt_mpc import cli, config, stops
from gmt_mpc.errors import ConfigError

DIGITS = sys.get_int_max_str_digits() + 700  # more than Python's int() reads from text


def test_every_signal_held_is_delivered_and_the_first_stop_raised():
    """SIGINT then SIGTERM held: SIGTERM's handler still runs after SIGINT's KeyboardInterrupt (before, the
    loop that delivers them ended at the first exception, and SIGTERM was dropped)."""
    terms: list[int] = []
    old_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    old_term = signal.signal(signal.SIGTERM, lambda signum, _frame: terms.append(signum))
    try:
        with pytest.raises(KeyboardInterrupt), stops.deferred_signals():
            signal.raise_signal(signal.SIGINT)
            signal.raise_signal(signal.SIGTERM)
            assert terms == []  # held
        assert terms == [signal.SIGTERM]
    finally:
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)


def test_an_integer_too_long_to_read_in_a_file_is_one_line(tmp_path):
    path = tmp_path / "long.toml"
    path.write_text(f"seed = {'9' * DIGITS}\n")
    with pytest.raises(ConfigError, match=rf"^invalid TOML in {path}: an integer of more than "
                                          rf"{sys.get_int_max_str_digits()} digits$"):
        config.load(str(path))


def test_an_integer_too_long_to_read_in_an_override_is_one_line(capsys):
    assert cli.main(["show", "paper-nominal", "--set", f"seed={'9' * DIGITS}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("gmt-mpc: error: ")
    assert f"an integer of more than {sys.get_int_max_str_digits()} digits" in err
