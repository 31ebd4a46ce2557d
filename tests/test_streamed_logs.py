"""A streamed run reads its guidance log (and, for the CSV, the state it does not keep) back from its files: the
same numbers as a run kept in memory, with no guidance rows held in memory; timeseries.csv written without
pandas reads back (with pandas) as the table it was made from."""

import numpy as np
import pandas as pd
import pytest

from gmt_mpc import cli, config, output
from gmt_mpc.metrics import summarise
from gmt_mpc.qp.problem import QPStatus
from gmt_mpc.sim.loop import simulate
from gmt_mpc.sim.record import GUIDANCE_COLUMNS, ChunkedNpy, read_blocks, read_rows

#: constrained has QP calls (their time, qp_us, is NaN on the compiled engine); paper-nominal has none
SCENARIOS = [("constrained", ["duration_s=40"]), ("paper-nominal", ["duration_s=40", "seed=3"])]


@pytest.fixture(scope="module", params=SCENARIOS, ids=[s for s, _ in SCENARIOS])
def runs(request, tmp_path_factory):
    """The same run kept in memory and streamed with the control log at 25 Hz (every 4th step: the guidance
    instants, every 10th step, are not all kept)."""
    name, sets = request.param
    sc = config.load(name, sets)
    folder = tmp_path_factory.mktemp("stream")
    return simulate(sc, progress=False, engine="compiled"), simulate(sc, progress=False, engine="compiled",
                                                                      log_rate_hz=25.0, stream=folder)


def test_guidance_is_read_from_the_file_not_held(runs):
    full, streamed = runs
    for v, log in full.vehicles.items():
        s = streamed.vehicles[v]
        assert isinstance(s.guidance, np.memmap) and s.files["guidance"] == streamed.streamed[f"guidance.{v}"]
        for name in GUIDANCE_COLUMNS:
            np.testing.assert_array_equal(s.guidance_column(name), log.guidance_column(name))
        np.testing.assert_array_equal(s.guidance_rows(7, 1234), log.guidance[7:1234])
        np.testing.assert_array_equal(s.guidance_rows(0, 10**9), log.guidance)


def test_the_summary_of_a_streamed_run_is_the_full_runs_over_its_kept_steps(runs):
    full, streamed = runs
    a, b = summarise(full)["vehicles"], summarise(streamed)["vehicles"]
    guidance_fields = ("gamma_min", "lambda_min", "max_abs_ex", "rms_exy", "fallback_count", "qp_calls", "qp_outcomes",
                       "sensor_holds", "z_above_z0_mean", "z_min", "z_max")
    for v in a:
        assert {k: b[v][k] for k in guidance_fields} == {k: a[v][k] for k in guidance_fields}


def test_control_at_reads_the_steps_the_kept_log_lacks(runs):
    full, streamed = runs
    steps = np.arange(0, full.steps, 10)
    assert np.any(steps % streamed.log_stride)
    for v, log in full.vehicles.items():
        np.testing.assert_array_equal(streamed.control_at(v, steps), log.control[steps])
        kept = np.arange(0, full.steps, 8)  # all kept: from memory
        np.testing.assert_array_equal(streamed.control_at(v, kept), log.control[kept])
    with pytest.raises(Exception, match="log_rate_hz"):
        simulate(config.load("paper-nominal", ["duration_s=2"]), progress=False, log_rate_hz=25.0).control_at(
            "proposed", steps[:5])


def test_a_streamed_runs_csv_is_the_full_runs(runs, tmp_path):
    full, streamed = runs
    output.write_csv(full, tmp_path / "full.csv")
    output.write_csv(streamed, tmp_path / "streamed.csv", block=333)
    assert (tmp_path / "full.csv").read_bytes() == (tmp_path / "streamed.csv").read_bytes()


def test_the_csv_reads_back_as_its_table(runs, tmp_path):
    """The writer is hand-made (no pandas on the run path): pandas reads it back as the table, to its 10 digits,
    with NaN where the table has NaN and the QP outcomes as their names."""
    full, _ = runs
    output.write_csv(full, tmp_path / "t.csv", block=100)
    back = pd.read_csv(tmp_path / "t.csv")
    cols, table = output.guidance_table(full)
    assert list(back.columns) == cols
    names = np.array([s.value for s in QPStatus])
    status = [c for c in cols if c.rpartition(".")[2] in ("qp_status", "qp_status_x", "qp_status_y")]
    for i, col in enumerate(cols):
        if col in status:
            assert back[col].tolist() == names[table[:, i].astype(int)].tolist()
        else:
            np.testing.assert_allclose(back[col].to_numpy(dtype=float), table[:, i], rtol=1e-9, atol=0)
    assert np.isnan(table).any() == (full.scenario.name == "constrained")  # the NaN case is exercised


def test_read_blocks_in_any_size_give_the_rows(tmp_path):
    rng = np.random.default_rng(4)
    rows = rng.normal(size=(50, 3))
    f = ChunkedNpy(tmp_path / "x.npy", 3)
    f.append(rows)
    f.close()
    for size in (1, 7, 50, 64):
        got = np.vstack([b for _, b in read_blocks(tmp_path / "x.npy", 5, 44, size)])
        np.testing.assert_array_equal(got, rows[5:44])
    assert [a for a, _ in read_blocks(tmp_path / "x.npy", 5, 44, 10)] == [0, 10, 20, 30]
    np.testing.assert_array_equal(read_rows(tmp_path / "x.npy", 40, 99), rows[40:])
    assert read_rows(tmp_path / "x.npy", 50, 60).shape == (0, 3)


def test_cli_streams_at_a_rate_the_csv_alone_could_not_use(tmp_path):
    out = tmp_path / "run"
    assert cli.main(["run", "--set", "duration_s=3", "--log-rate", "4", "--stream", "--no-plots", "--quiet",
                     "--out", str(out)]) == 0
    npz = np.load(out / "timeseries.npz")
    assert npz["proposed.control"].shape[0] == 12 and "proposed.guidance" not in npz.files
    assert len(pd.read_csv(out / "timeseries.csv")) == 30
    np.testing.assert_array_equal(np.load(out / "control.proposed.npy")[::25], npz["proposed.control"])


class _Snapshots:
    """A file that keeps a copy of what is on disk after each write: where an interruption could stop it."""

    def __init__(self, f, path):
        self._f, self._path, self.copies = f, path, []

    def write(self, data):
        n = self._f.write(data)
        self._f.flush()
        self.copies.append(self._path.read_bytes())
        return n

    def __getattr__(self, name):
        return getattr(self._f, name)


def test_a_chunked_log_is_a_valid_prefix_after_every_single_write(tmp_path):
    """Interrupted after any write (data or header), the file loads, and holds only whole chunks already
    written: the rows go first, the header that counts them after."""
    import io

    from gmt_mpc.sim.record import ChunkedNpy

    path = tmp_path / "log.npy"
    log = ChunkedNpy(path, 3)
    log._f = spy = _Snapshots(log._f, path)
    rows = np.arange(3 * 10, dtype=float).reshape(10, 3)
    done = [0]
    for a, b in ((0, 4), (4, 5), (5, 10)):
        log.append(rows[a:b])
        done.append(b)
    log.close()
    assert len(spy.copies) == 6  # a data write and a header write per chunk
    for copy in spy.copies:
        got = np.load(io.BytesIO(copy))
        assert got.shape[0] in done and np.array_equal(got, rows[:got.shape[0]])
    assert np.array_equal(np.load(path), rows)
