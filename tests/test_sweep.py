"""Sweeps: the same rows on 1 worker, 2 workers and a real dask.distributed cluster; resume; bad input."""

import json

import pandas as pd
import pytest

from gmt_mpc import cli
from gmt_mpc import sweeps as sweep_mod
from gmt_mpc.errors import ConfigError
from gmt_mpc.sweeps import WALL_FIELDS, parse_grid, sweep

GRID = {"translational.N": [2, 3]}
FIXED = ["duration_s=10"]


def comparable(rows: pd.DataFrame) -> pd.DataFrame:
    return rows.drop(columns=[c for c in WALL_FIELDS if c in rows]).reset_index(drop=True)


@pytest.fixture(scope="module")
def serial():
    return sweep("paper-nominal", GRID, seeds=2, workers=1, overrides=FIXED, progress=False)


def test_rows_and_aggregate(serial):
    rows, agg = serial.rows, serial.aggregate
    assert len(rows) == 2 * 2 * 2  # grid points x seeds x vehicles
    assert set(rows["vehicle"]) == {"proposed", "fixed-altitude"} and rows["error"].isna().all()
    assert set(rows["translational.N"]) == {2, 3} and set(rows["seed"]) == {0, 1}
    assert len(agg) == 4
    for _, a in agg.iterrows():
        assert a["runs"] == 2 and 0 <= a["retention_lo"] <= a["retention_p"] <= a["retention_hi"] <= 1
        assert a["gamma_min_q05"] <= a["gamma_min_q50"] <= a["gamma_min_q95"]
    # Wilson interval for 2 of 2 at 95 %: [0.342, 1] (by hand: (n + z^2/2 -+ ...) / (n + z^2))
    assert agg["retention_lo"].iloc[0] == pytest.approx(0.3424, abs=1e-3)


def test_two_workers_give_the_same_rows(serial):
    par = sweep("paper-nominal", GRID, seeds=2, workers=2, overrides=FIXED, progress=False)
    pd.testing.assert_frame_equal(comparable(par.rows), comparable(serial.rows))


def test_dask_local_cluster_gives_the_same_rows(serial):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        res = sweep("paper-nominal", GRID, seeds=2, dask=cluster.scheduler_address, overrides=FIXED, progress=False)
    pd.testing.assert_frame_equal(comparable(res.rows), comparable(serial.rows))


def test_dask_worker_threads_give_the_same_rows_with_blas_capped(serial):
    """A worker of two threads (Dask's default is one per core): the compiled engine's runs take turns, and
    each item runs with BLAS capped at one thread."""
    distributed = pytest.importorskip("distributed")
    from gmt_mpc.workers import DaskWorkers

    two = dict.fromkeys(("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"), "2")  # not Dask's 1
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=True, host="127.0.0.1",
                                  dashboard_address=None, env=two) as cluster:
        res = sweep("paper-nominal", GRID, seeds=2, dask=cluster.scheduler_address, overrides=FIXED, progress=False)
        workers = DaskWorkers(cluster.scheduler_address)
        try:
            threads = [n for _, n in workers.run(lambda item: max(
                i["num_threads"] for i in __import__("threadpoolctl").threadpool_info()), (), [0, 1])]
        finally:
            workers.close()
    pd.testing.assert_frame_equal(comparable(res.rows), comparable(serial.rows))
    assert threads == [1, 1]


def test_interrupted_sweep_keeps_rows_and_resumes(serial, tmp_path, monkeypatch):
    out = tmp_path / "sw"
    calls = []
    real = sweep_mod.run_one

    def flaky(scenario, overrides, run):
        calls.append(run.run_id)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(scenario, overrides, run)

    monkeypatch.setattr(sweep_mod, "run_one", flaky)
    first = sweep("paper-nominal", GRID, seeds=2, workers=1, overrides=FIXED, out=out, progress=False)
    assert first.interrupted and first.rows["run_id"].nunique() == 2
    kept = [json.loads(line)["run_id"] for line in (out / "rows.jsonl").read_text().splitlines()]
    assert len(set(kept)) == 2 and json.loads((out / "sweep.json").read_text())["interrupted"] is True
    calls.clear()
    again = sweep("paper-nominal", GRID, seeds=2, workers=1, overrides=FIXED, out=out, resume=True, progress=False)
    assert again.skipped == 2 and len(calls) == 2 and not set(calls) & set(kept)  # no finished run repeated
    pd.testing.assert_frame_equal(comparable(again.rows), comparable(serial.rows))
    assert (out / "aggregate.csv").is_file() and (out / "retention.png").is_file()


def test_failed_runs_are_rows(monkeypatch):
    import gmt_mpc.sim.loop as loop

    real = loop.simulate

    def boom(scenario, **kw):
        if scenario.seed == 1:
            raise RuntimeError("solver exploded")
        return real(scenario, **kw)

    monkeypatch.setattr(loop, "simulate", boom)
    table2_rotational = ["rotational.P=1", "rotational.N=1", "rotational.Q=[1,1,2]", "rotational.R=10",
                         "rotational.discretization=euler"]
    res = sweep("paper-nominal", {"rotational.alpha": [0.1, 0.8]}, seeds=2, workers=1,
                overrides=[*FIXED, *table2_rotational], progress=False)
    errs = res.rows.set_index(["point", "seed"])["error"]
    assert errs.loc[(0, 0)].iloc[0].startswith("diverged at t")  # Table 2's rotational loop with alpha = 0.1
    assert errs.loc[(0, 1)] == "RuntimeError: solver exploded"
    assert res.rows[(res.rows["point"] == 1) & (res.rows["seed"] == 0)]["error"].isna().all()


@pytest.mark.parametrize(("argv", "match"), [
    (["--grid", "translational.NN=2,3"], "unknown key translational.NN (did you mean translational.N?)"),
    (["--grid", "translational.N=2,[3"], "cannot parse value"),
    (["--grid", "translational.N"], "must look like KEY=V1,V2"),
    (["--grid", "translational.N=2,40"], "translational.N (40) must be <= translational.P (10)"),
    ([], "needs at least one --grid"),
    (["--grid", "seed=1", "--workers", "0"], "--workers (0) must be >= 1"),
    (["--grid", "translational.N=2", "--dask", "tcp://127.0.0.1:9"], "cannot connect to the Dask scheduler"),
])
def test_bad_sweep_input_is_one_line_and_exit_2(capsys, tmp_path, argv, match):
    code = cli.main(["sweep", "paper-nominal", "--out", str(tmp_path / "o"), "--quiet", "--set", "duration_s=2",
                     *argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert match in err and "Traceback" not in err
    assert len([line for line in err.splitlines() if "error" in line]) == 1


def test_parse_grid_values():
    g = parse_grid(["translational.Q=[1,2,3],[4,5,6]", "terrain.kind=flat,hills", "seed=1"])
    assert g == {"translational.Q": [[1, 2, 3], [4, 5, 6]], "terrain.kind": ["flat", "hills"], "seed": [1]}
    with pytest.raises(ConfigError, match="given twice"):
        parse_grid(["seed=1", "seed=2"])


def test_library_errors_name_parameters_and_the_cli_names_flags(capsys, tmp_path):
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "x").write_text("")
    with pytest.raises(ConfigError, match=r"^out '.*' is not empty; pass resume=True to continue") as exc:
        sweep("paper-nominal", ["seed=1"], out=tmp_path / "o", overrides=["duration_s=2"], workers=1)
    assert "--" not in str(exc.value)
    with pytest.raises(ConfigError, match=r"^grid translational.N: cannot parse value"):
        parse_grid(["translational.N=2,[3"])
    code = cli.main(["sweep", "paper-nominal", "--grid", "seed=1", "--out", str(tmp_path / "o"), "--quiet"])
    assert code == 2
    assert "error: --out '" in (err := capsys.readouterr().err) and "use --resume to continue" in err
