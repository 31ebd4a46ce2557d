"""Logs kept at a lower rate and streamed to disk in chunks: the same numbers as the full-rate run."""

import json

import numpy as np
import pytest

from gmt_mpc import cli, config
from gmt_mpc.errors import GmtMpcError
from gmt_mpc.metrics import summarise
from gmt_mpc.sim import compiled
from gmt_mpc.sim.loop import log_stride, simulate
from gmt_mpc.sim.record import GUIDANCE_COLUMNS, ChunkedNpy, RunLogs

QP_US = GUIDANCE_COLUMNS.index("qp_us")  # a wall time: it differs from run to run


def same_guidance(a, b):
    np.testing.assert_array_equal(np.delete(a, QP_US, 1), np.delete(b, QP_US, 1))


def test_chunked_npy_round_trips_after_every_chunk(tmp_path):
    rng = np.random.default_rng(1)
    path = tmp_path / "log.npy"
    f = ChunkedNpy(path, 5)
    assert np.load(path).shape == (0, 5)
    written = []
    for size in (3, 0, 7, 1, 250):
        rows = rng.normal(size=(size, 5))
        f.append(rows)
        written.append(rows)
        np.testing.assert_array_equal(np.load(path), np.vstack(written))  # valid at every point
    # an interruption after some bytes of the next chunk: the file still reads the completed chunks
    f._f.write(rng.normal(size=(2, 5)).tobytes()[:37])
    f._f.flush()
    np.testing.assert_array_equal(np.load(path), np.vstack(written))
    f.close()


@pytest.mark.parametrize("engine", ["compiled", "python"])
def test_streamed_and_thinned_logs_equal_the_full_rate_run(engine, tmp_path):
    """110 s: more periods than the log's window, so the window is emptied and refilled."""
    sc = config.load("constrained", ["duration_s=110"])
    full = simulate(sc, progress=False, engine=engine)
    thin = simulate(sc, progress=False, engine=engine, log_rate_hz=20.0, stream=tmp_path)
    assert full.steps == thin.steps == 11000 and thin.vehicles["proposed"].guidance.shape[0] > RunLogs.WINDOW
    assert thin.log_stride == 5
    np.testing.assert_array_equal(thin.t, full.t[::5])
    np.testing.assert_array_equal(thin.target, full.exo.target[:11000:5])
    for v, log in full.vehicles.items():
        np.testing.assert_array_equal(thin.vehicles[v].control, log.control[::5])
        same_guidance(thin.vehicles[v].guidance, log.guidance)
        np.testing.assert_array_equal(np.load(tmp_path / f"control.{v}.npy"), log.control)
        same_guidance(np.load(tmp_path / f"guidance.{v}.npy"), log.guidance)
    names = [f"{k}.{v}" for v in full.vehicles for k in ("control", "guidance")]
    assert thin.streamed == {name: tmp_path / f"{name}.npy" for name in names}
    s_full, s_thin = summarise(full)["vehicles"]["proposed"], summarise(thin)["vehicles"]["proposed"]
    assert s_thin["gamma_min"] == s_full["gamma_min"] and s_thin["qp_calls"] == s_full["qp_calls"]


def _interrupt_at(monkeypatch, cls, name, call):
    """Ctrl-C at the ``call``-th call of ``cls.name`` (an evaluation of the period)."""
    original, count = getattr(cls, name), [0]

    def interrupt(self):
        count[0] += 1
        if count[0] == call:
            raise KeyboardInterrupt
        original(self)

    monkeypatch.setattr(cls, name, interrupt)


@pytest.mark.parametrize("engine", ["compiled", "python"])
def test_an_interrupted_run_leaves_valid_streamed_files(engine, tmp_path, monkeypatch):
    sc = config.load("paper-nominal", ["duration_s=200"])
    full = simulate(sc, progress=False, engine=engine)
    if engine == "compiled":
        _interrupt_at(monkeypatch, compiled._Call, "__call__", 10)  # a chunk of one vehicle: 10 of 2 x 16
    else:
        from gmt_mpc.sim import loop

        _interrupt_at(monkeypatch, loop._PeriodBuffers, "evaluate", 1300)
    part = simulate(sc, progress=False, engine=engine, stream=tmp_path)
    assert part.interrupted and 0 < part.steps < full.steps
    for v, log in full.vehicles.items():
        c = np.load(tmp_path / f"control.{v}.npy")
        g = np.load(tmp_path / f"guidance.{v}.npy")
        assert c.shape[0] == part.steps and g.shape[0] == part.vehicles[v].guidance.shape[0]
        np.testing.assert_array_equal(c, log.control[: part.steps])
        same_guidance(g, log.guidance[: g.shape[0]])


def test_log_rate_must_divide_the_control_rate():
    sc = config.load("paper-nominal", ["duration_s=1"])
    with pytest.raises(GmtMpcError, match="log_rate_hz"):
        simulate(sc, progress=False, log_rate_hz=30.0)


@pytest.mark.parametrize("rate", [1e-17, 0.2])
def test_log_rate_must_keep_a_row_after_the_first(rate, capsys):
    """duration 3 s: the slowest rate is 1/3 Hz (a row at 0 and at 3 s); slower ones are refused, not an
    overflow (1e-17 Hz is 100 Hz divided by a whole number in floating point)."""
    assert cli.main(["run", "--set", "duration_s=3", "--log-rate", str(rate), "--stream", "--no-plots",
                     "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"gmt-mpc: error: --log-rate ({rate}) must be at least 1 / duration_s (0.333333 Hz): a slower "
                   "rate keeps no row after the first")
    assert log_stride(config.load("paper-nominal", ["duration_s=3"]), 1 / 3) == 300


def test_cli_log_rate_and_stream(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["run", "--set", "duration_s=3", "--log-rate", "20", "--stream", "--no-plots", "--quiet",
                     "--out", str(out)]) == 0
    assert np.load(out / "timeseries.npz")["proposed.control"].shape[0] == 60
    assert np.load(out / "control.proposed.npy").shape[0] == 300
    summary = json.loads((out / "summary.json").read_text())
    assert summary["control_log_hz"] == 20.0  # what the control-rate figures are over, said in the summary
    assert summary["notes"][-1] == ("the control-rate figures are over 1 in 5 control steps (20 Hz, --log-rate), "
                                    "not every step; the full-rate series is in control.<vehicle>.npy")
    assert cli.main(["run", "--set", "duration_s=3", "--no-plots", "--quiet", "--out", str(tmp_path / "f")]) == 0
    full = json.loads((tmp_path / "f" / "summary.json").read_text())
    assert full["control_log_hz"] == 100.0 and not any("control-rate figures" in n for n in full["notes"])
    assert cli.main(["run", "--set", "duration_s=3", "--log-rate", "4", "--quiet", "--out", str(tmp_path / "b")]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith("gmt-mpc: error: --log-rate (4.0) must be")
