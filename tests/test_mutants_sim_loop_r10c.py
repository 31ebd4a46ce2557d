"""sim-loop, round ten, part C: compiled.threads without a CPU affinity, and log_stride's edge cases (a log
rate equal to the control rate; the name in the message of a rate that is not > 0). A file of its own:
mutmut 3.10 retries every verdict of the functions an edited test file covered."""

import os

import numpy as np
import pytest

from gmt_mpc import cli, config
from gmt_mpc.errors import ParameterError, ParameterTypeError
from gmt_mpc.sim import compiled
from gmt_mpc.sim.loop import log_stride, simulate
from gmt_mpc.sim.record import GUIDANCE_COLUMNS

TIMING = ("qp_us", "nlp_us")  # backend times: the only columns two runs may differ in


@pytest.mark.parametrize(("cores", "expected"), [(4, 4), (1, 1), (None, 1)])
def test_the_thread_count_falls_back_to_cpu_count_without_an_affinity(monkeypatch, cores, expected):
    """A platform without os.sched_getaffinity (macOS, Windows): the machine's cores, os.cpu_count(); when
    that is unknown (None), one thread."""
    monkeypatch.delenv(compiled.THREADS_VARIABLE, raising=False)
    monkeypatch.delattr(os, "sched_getaffinity", raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: cores)
    assert compiled.threads() == expected


def test_a_log_rate_equal_to_the_control_rate_keeps_every_step():
    """log_rate_hz = rates.control_hz (100 Hz on paper-nominal) is 100 / 1: a stride of 1, and the run's logs
    are the unthinned run's, row for row (every column but the backend times)."""
    sc = config.load("paper-nominal", ["duration_s=0.5"])
    assert sc.rates.control_hz == 100.0
    assert log_stride(sc, 100.0) == 1 and log_stride(sc, 50.0) == 2
    full, same = simulate(sc, progress=False), simulate(sc, progress=False, log_rate_hz=100.0)
    assert same.log_stride == 1 and same.notes == full.notes
    keep = [i for i, name in enumerate(GUIDANCE_COLUMNS) if name not in TIMING]
    for name, log in full.vehicles.items():
        assert log.control.shape[0] == 50
        assert np.array_equal(same.vehicles[name].control, log.control, equal_nan=True)
        assert np.array_equal(same.vehicles[name].guidance[:, keep], log.guidance[:, keep], equal_nan=True)


@pytest.mark.parametrize(("rate", "error", "message"), [
    (0.0, ParameterError, r"^log_rate_hz \(0\.0\) must be > 0$"),
    (-50.0, ParameterError, r"^log_rate_hz \(-50\.0\) must be > 0$"),
    (float("inf"), ParameterError, r"^log_rate_hz \(inf\) must be finite$"),
    ("fast", ParameterTypeError, r"^log_rate_hz \('fast'\) must be a real number$"),
])
def test_a_log_rate_that_is_not_a_positive_number_is_named(rate, error, message):
    with pytest.raises(error, match=message):
        log_stride(config.load("paper-nominal", ["duration_s=1"]), rate)


def test_the_command_line_names_its_flag_for_a_log_rate_of_zero(tmp_path, capsys):
    """What the user sees: the message names --log-rate (cli turns the parameter's name into its flag), and no
    run folder is made."""
    out = tmp_path / "run"
    assert cli.main(["run", "--set", "duration_s=1", "--log-rate", "0", "--no-plots", "--quiet",
                     "--out", str(out)]) == 2
    assert capsys.readouterr().err.strip() == "gmt-mpc: error: --log-rate (0.0) must be > 0"
    assert not out.exists()


@pytest.mark.parametrize("rate", [1e-307, 5e-324])
def test_a_log_rate_so_small_that_the_ratio_overflows_is_refused_in_one_line(rate, tmp_path, capsys):
    """100 Hz / 1e-307 Hz is inf in floating point (round(inf) raised OverflowError: a traceback, exit 1): the
    rate is below 1 / duration_s, and that is what the user is told (a reader of round ten's survivors found
    it)."""
    with pytest.raises(ParameterError, match=r"^log_rate_hz \(.*\) must be at least 1 / duration_s \(0\.333333 Hz\)"):
        log_stride(config.load("paper-nominal", ["duration_s=3"]), rate)
    assert cli.main(["run", "--set", "duration_s=3", "--log-rate", repr(rate), "--stream", "--no-plots", "--quiet",
                     "--out", str(tmp_path / "run")]) == 2
    assert capsys.readouterr().err.strip().startswith(f"gmt-mpc: error: --log-rate ({rate!r}) must be at least 1 /")
