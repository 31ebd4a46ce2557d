"""Results that can be trusted: run folders, sweep folders, signals, sizes and bad input (docs/reliability.md).

Each test is named by the promise it proves; docs/reliability.md lists them.
"""

import errno
import json
import os
import signal
import subprocess
import sys
import time
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import gmt_mpc
from gmt_mpc import cli, config, memory, output, stops
from gmt_mpc import sweeps as sweep_mod
from gmt_mpc.build import load
from gmt_mpc.errors import ConfigError, GmtMpcError, OutputError, ParameterError, ParameterTypeError
from gmt_mpc.metrics import summarise
from gmt_mpc.sim.loop import simulate
from gmt_mpc.sim.record import CONTROL_COLUMNS, GUIDANCE_COLUMNS
from gmt_mpc.sweeps import WALL_FIELDS, sweep

SHORT = ["--set", "duration_s=2", "--quiet", "--no-plots"]
FIXED = ["duration_s=2"]


def run_cli(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if "warning" not in line]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def cli_process(*argv):
    return subprocess.Popen([sys.executable, "-m", "gmt_mpc.cli", *map(str, argv)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


def comparable(rows: pd.DataFrame) -> pd.DataFrame:
    return rows.drop(columns=[c for c in WALL_FIELDS if c in rows]).reset_index(drop=True)


# -- run folders -------------------------------------------------------------------------------------------

def test_a_held_run_folder_is_not_shared(tmp_path):
    """The lock: a second claim of a folder another run holds goes to the next name, and --force refuses."""
    sc = config.load("paper-nominal")
    with output.run_folder(tmp_path / "run", sc) as first:
        with output.run_folder(tmp_path / "run", sc) as second:
            assert first.path == tmp_path / "run" and second.path == tmp_path / "run-2"
            assert "run-2 instead" in second.note
        with pytest.raises(OutputError, match="being written by another run"):
            output.run_folder(tmp_path / "run", sc, force=True)
    assert not (tmp_path / "run").exists()  # created, left empty, removed on release


def test_concurrent_runs_with_the_same_out_never_mix(tmp_path):
    out = tmp_path / "run"
    procs = [cli_process("run", "--out", out, "--seed", seed, *SHORT) for seed in (1, 2)]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    seeds = set()
    for folder in (out, tmp_path / "run-2"):
        s = json.loads((folder / "summary.json").read_text())
        resolved = tomllib.loads((folder / "scenario.toml").read_text())
        assert s["seed"] == resolved["seed"]
        assert sorted(s["files"] + ["summary.json"]) == sorted(os.listdir(folder))
        seeds.add(s["seed"])
    assert seeds == {1, 2}  # neither result lost


def test_force_deletes_the_previous_result_and_only_a_runs_files(capsys, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    for name in ("fig04_trajectories_3d.png", "summary.json", ".timeseries.npz.part-x.npz"):
        (out / name).write_text("old")
    assert run_cli(capsys, "run", "--out", out, "--force", *SHORT)[0] == 0
    s = json.loads((out / "summary.json").read_text())
    assert sorted(os.listdir(out)) == sorted([*s["files"], "summary.json"]) == sorted(
        ["scenario.toml", "timeseries.csv", "timeseries.npz", "summary.json"])
    (out / "notes.txt").write_text("mine")
    code, _, err = run_cli(capsys, "run", "--out", out, "--force", *SHORT)
    assert code == cli.EXIT_OUTPUT and "holds 'notes.txt', which is not a run's file" in one_line(err)
    assert (out / "notes.txt").read_text() == "mine" and (out / "summary.json").exists()


def test_a_run_of_no_guidance_period_is_refused():
    with pytest.raises(ConfigError, match=r"duration_s \(1e-09\) must be at least one guidance period"):
        config.load("paper-nominal", ["duration_s=1e-9"])
    s = summarise(simulate(config.load("paper-nominal", ["duration_s=0.1"]), progress=False))
    assert s["complete"] and s["simulated_s"] == pytest.approx(0.1)


def test_runs_are_bit_identical_but_for_the_wall_time_fields(capsys, tmp_path):
    """Warm (a first QP call in a process imports the solver's modules, and may miss its deadline: a late
    call's outcome depends on the machine, docs/reliability.md)."""
    low = ["--set", "initial.xi=[1.0,0,0.5,0,0.5,0]", "--set", "initial.allow_below_eq19=true"]
    for name in ("warm-up", "a", "b"):
        assert run_cli(capsys, "run", "--out", tmp_path / name, "--set", "duration_s=5", "--quiet",
                       "--no-plots", *low)[0] == 0
    a, b = tmp_path / "a", tmp_path / "b"
    assert (a / "scenario.toml").read_bytes() == (b / "scenario.toml").read_bytes()
    sa, sb = (json.loads((f / "summary.json").read_text()) for f in (a, b))
    for s in (sa, sb):
        assert all(v["qp_deadline_misses"] == 0 for v in s["vehicles"].values())
        for path in output.WALL_TIME_SUMMARY:
            *parents, leaf = path.split(".")
            nodes = [s]
            for part in parents:
                nodes = [n[k] for n in nodes for k in (n if part == "*" else [part])]
            for n in nodes:
                n.pop(leaf)
    assert sa == sb and sa["vehicles"]["proposed"]["fallback_count"] > 0  # the QP ran, and was timed
    ta, tb = (pd.read_csv(f / "timeseries.csv") for f in (a, b))
    wall = [c for c in ta.columns if c.split(".")[-1] in output.WALL_TIME_COLUMNS]
    assert wall and (ta[wall] != tb[wall]).any().any()  # wall time does differ ...
    pd.testing.assert_frame_equal(ta.drop(columns=wall), tb.drop(columns=wall))  # ... and nothing else
    na, nb = np.load(a / "timeseries.npz"), np.load(b / "timeseries.npz")
    keep = [i for i, c in enumerate(GUIDANCE_COLUMNS) if c not in output.WALL_TIME_COLUMNS]
    for key in na.files:
        x, y = na[key], nb[key]
        if key.endswith(".guidance"):
            x, y = x[:, keep], y[:, keep]
        np.testing.assert_array_equal(x, y)


def test_kill_9_leaves_no_partial_file_and_frees_the_folder(tmp_path):
    """kill -9 mid-run: no file appears half-written, and the kernel drops the lock (the folder is reused)."""
    out = tmp_path / "run"
    # the Python engine: the compiled one finishes 3000 s before the kill, and the test is about a kill mid-run
    proc = cli_process("run", "--out", out, "--no-plots", "--quiet", "--engine", "python", "--set", "duration_s=3000")
    deadline = time.monotonic() + 60
    while not out.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(3)
    proc.kill()
    proc.wait()
    assert [f for f in os.listdir(out) if not f.startswith(".")] == []  # nothing visible, so nothing torn
    code = cli.main(["run", "--out", str(out), *SHORT])
    assert code == 0 and (out / "summary.json").is_file() and not (tmp_path / "run-2").exists()


# -- work lost ---------------------------------------------------------------------------------------------

@pytest.fixture
def no_simulation(monkeypatch):
    import gmt_mpc.sim.loop as loop

    def fail(*_a, **_k):
        raise AssertionError("simulated although the output cannot be written")

    monkeypatch.setattr(loop, "simulate", fail)


@pytest.mark.parametrize("case", ["under_a_file", "dangling_link", "read_only", "disk_full"])
def test_output_is_checked_before_simulating(capsys, tmp_path, monkeypatch, no_simulation, case):
    (tmp_path / "file").write_text("")
    out = tmp_path / "out"
    if case == "under_a_file":
        out = tmp_path / "file" / "out"
    elif case == "dangling_link":
        out.symlink_to(tmp_path / "nowhere")
    elif case == "read_only":  # as root, permissions do not stop a write: make the probe fail as EROFS would
        def erofs(*_a, **_k):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS))

        monkeypatch.setattr(output.tempfile, "TemporaryFile", erofs)
    else:
        monkeypatch.setattr(output.shutil, "disk_usage", lambda _p: type("U", (), {"free": 1000})())
    code, _, err = run_cli(capsys, "run", "--out", out, *SHORT)
    assert code == cli.EXIT_OUTPUT
    line = one_line(err)
    assert {"under_a_file": "not a folder", "dangling_link": "dangling symbolic link",
            "read_only": "Read-only file system", "disk_full": "MB free"}[case] in line


def test_a_write_that_fails_later_is_one_line_and_keeps_what_was_written(capsys, tmp_path, monkeypatch):
    def full(*_a, **_k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(np, "savez", full)
    out = tmp_path / "run"
    code, _, err = run_cli(capsys, "run", "--out", out, *SHORT)
    assert code == cli.EXIT_OUTPUT
    line = one_line(err)
    assert "timeseries.npz" in line and "No space left on device" in line and "scenario.toml, timeseries.csv" in line
    s = json.loads((out / "summary.json").read_text())
    assert s["files"] == ["scenario.toml", "timeseries.csv"] and "No space left" in s["notes"][-1]
    assert sorted(os.listdir(out)) == ["scenario.toml", "summary.json", "timeseries.csv"]  # no temporary left


def test_ctrl_c_while_the_figures_are_written_keeps_the_summary(capsys, tmp_path, monkeypatch):
    import gmt_mpc.plots as plots

    def one_then_interrupted(result, folder, writer):
        writer(folder / "fig04_trajectories_3d.png", lambda p: p.write_bytes(b"png"))
        raise KeyboardInterrupt

    monkeypatch.setattr(plots, "save_figures", one_then_interrupted)
    out = tmp_path / "run"
    code, _, err = run_cli(capsys, "run", "--out", out, "--set", "duration_s=2", "--quiet")
    assert code == cli.EXIT_INTERRUPTED
    assert "while writing the results; summary.json" in one_line(err) and "nothing written" not in err
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"] and s["interrupted"] and s["files"][-1] == "fig04_trajectories_3d.png"
    assert sorted(os.listdir(out)) == sorted([*s["files"], "summary.json"])


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_stop_a_run_like_ctrl_c(tmp_path, sig):
    """As test_hardening's Ctrl-C test: the partial results are written, exit 128 + the signal. A signal that
    lands in the set-up (a loaded machine) must end cleanly too, with nothing left; then it is tried later."""
    for attempt, delay in enumerate((4.0, 8.0, 16.0)):
        out = tmp_path / f"run{attempt}"
        proc = cli_process("run", "--out", out, "--no-plots", "--quiet", "--engine", "python", "--set",
                           "duration_s=3000", "--set", "rates.plant_substeps=20")  # slow enough to be signalled
        time.sleep(delay)
        assert proc.poll() is None, "the run ended before the signal"
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 128 + sig, err
        assert f"stopped by {signal.Signals(sig).name}" in err and "Traceback" not in err
        if (out / "summary.json").exists():
            break
        assert "before any result was computed" in err and not out.exists()  # the empty claim is removed
    else:
        pytest.fail("every signal landed before the closed loop started")
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] and not s["complete"] and 0 < s["simulated_s"] < 3000


def _swallowing_library(sig):
    """A stand-in for a C extension that turns the KeyboardInterrupt raised inside its call into an error of
    its own (SWIG reports 'Wrong number or type of arguments'): the signal is real, delivered here."""
    def call(*_a, **_k):
        try:
            os.kill(os.getpid(), sig)
            time.sleep(5)  # the handler runs before this returns
        except KeyboardInterrupt:
            raise NotImplementedError("Wrong number or type of arguments for function 'Function_call'") from None
        raise AssertionError("the signal was not handled")

    return call


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_a_library_turns_into_its_own_error_is_still_a_stop(capsys, tmp_path, monkeypatch, sig):
    import gmt_mpc.sim.loop as loop

    monkeypatch.setattr(loop, "simulate", _swallowing_library(sig))
    code, _, err = run_cli(capsys, "run", "--out", tmp_path / "run", *SHORT)
    assert code == 128 + sig and "before any result was computed (NotImplementedError" in one_line(err)
    assert not (tmp_path / "run").exists()


def test_a_ctrl_c_a_library_turns_into_its_own_error_is_not_a_failed_sweep_row(tmp_path, monkeypatch):
    """sweep() from Python records Ctrl-C too (only SIGINT: other signals keep their meaning there)."""
    import gmt_mpc.sim.loop as loop

    monkeypatch.setattr(loop, "simulate", _swallowing_library(signal.SIGINT))
    res = sweep("paper-nominal", ["seed=0,1"], workers=1, overrides=FIXED, out=tmp_path / "sw", progress=False)
    assert res.interrupted and len(res.rows) == 0
    assert (tmp_path / "sw" / "rows.jsonl").read_text() == ""
    assert stops.stop_requested() is None  # the record ends with the sweep


def test_a_cut_short_run_is_not_a_sweep_result(monkeypatch, tmp_path):
    """Ctrl-C inside a run of a serial sweep stops the sweep; that run is not stored as finished."""
    import gmt_mpc.sim.loop as loop

    real = loop.simulate

    def interrupted_second(sc, **kw):
        res = real(sc, **kw)
        res.interrupted = sc.seed == 1  # what simulate returns when Ctrl-C lands inside its loop
        return res

    monkeypatch.setattr(loop, "simulate", interrupted_second)
    res = sweep("paper-nominal", {"translational.N": [2]}, seeds=3, workers=1, overrides=FIXED,
                out=tmp_path / "sw", progress=False)
    assert res.interrupted and set(res.rows["seed"]) == {0}
    assert json.loads((tmp_path / "sw" / "sweep.json").read_text())["interrupted"] is True
    kept = {json.loads(line)["seed"] for line in (tmp_path / "sw" / "rows.jsonl").read_text().splitlines()}
    assert kept == {0}


def test_sigterm_stops_a_sweep_and_its_workers(tmp_path):
    out = tmp_path / "sw"
    proc = cli_process("sweep", "paper-nominal", "--grid", "translational.N=2,3", "--workers", "2", "--out", out,
                       "--quiet", "--set", "duration_s=3000")
    workers = _workers_of(proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143 and "stopped by SIGTERM" in err and "Traceback" not in err, err
    assert json.loads((out / "sweep.json").read_text())["interrupted"] is True
    assert (out / "rows.jsonl").read_text() == ""  # nothing was finished, so nothing is claimed finished
    assert _gone(workers, 10)


def _workers_of(proc, n=2, timeout=120):
    """The pids of the sweep's worker processes, once n of them run."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        kids = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
        found = []
        for k in kids:
            try:
                if b"spawn_main" in Path(f"/proc/{k}/cmdline").read_bytes():
                    found.append(int(k))
            except OSError:
                pass
        if len(found) >= n:
            time.sleep(1.0)
            return found
        time.sleep(0.2)
    pytest.fail("the sweep's workers did not start")


def _gone(pids, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        alive = []
        for pid in pids:
            try:
                state = Path(f"/proc/{pid}/stat").read_text().split()[2]
            except OSError:
                continue
            if state != "Z":
                alive.append(pid)
        if not alive:
            return True
        time.sleep(0.2)
    return False


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="finds the workers through /proc")
def test_a_killed_worker_is_a_failed_row_and_the_sweep_goes_on(tmp_path):
    out = tmp_path / "sw"
    argv = ["sweep", "paper-nominal", "--grid", "translational.N=2,3", "--seeds", "2", "--workers", "2",
            "--out", out, "--quiet", "--set", "duration_s=3000"]  # long enough to be busy when killed
    proc = cli_process(*argv)
    os.kill(_workers_of(proc)[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0 and "Traceback" not in err, err
    rows = [json.loads(line) for line in (out / "rows.jsonl").read_text().splitlines()]
    lost = [r for r in rows if r["vehicle"] is None]
    assert len(lost) == 1 and "worker process died (killed by SIGKILL)" in lost[0]["error"]
    assert len({r["run_id"] for r in rows}) == 4 and len(rows) == 1 + 3 * 2  # the others all finished
    again = sweep("paper-nominal", ["translational.N=2,3"], seeds=2, out=out, resume=True, workers=1,
                  overrides=["duration_s=3000"], progress=False)
    assert again.skipped == 3 and again.rows["error"].isna().all() and len(again.rows) == 8  # retried


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="finds the workers through /proc")
def test_workers_exit_when_the_sweep_is_killed(tmp_path):
    proc = cli_process("sweep", "paper-nominal", "--grid", "translational.N=2,3", "--workers", "2", "--out",
                       tmp_path / "sw", "--quiet", "--set", "duration_s=3000")
    workers = _workers_of(proc)
    proc.kill()
    proc.wait()
    assert _gone(workers, 10)


# -- sweep folders -----------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweeps") / "sw"
    res = sweep("paper-nominal", {"translational.N": [2, 3]}, seeds=1, workers=1, overrides=FIXED, out=out,
                progress=False)
    return out, res


@pytest.mark.parametrize(("change", "what"), [
    ({"grid": {"translational.N": [2, 4]}}, "grid differs"),
    ({"seeds": 2}, "seeds differs"),
    ({"overrides": ["duration_s=3"]}, "overrides differs"),
    ({"scenario": "terrain"}, "the resolved scenario differs ('paper-nominal "),
])
def test_resume_refuses_a_different_request(small_sweep, change, what):
    out, _ = small_sweep
    before = {f: (out / f).read_bytes() for f in os.listdir(out)}
    kw = {"scenario": "paper-nominal", "grid": {"translational.N": [2, 3]}, "seeds": 1, "overrides": FIXED,
          **change}
    with pytest.raises(ConfigError, match="holds a different sweep") as exc:
        sweep(out=out, resume=True, workers=1, progress=False, **kw)
    assert what in str(exc.value) and "\n" not in str(exc.value)
    assert {f: (out / f).read_bytes() for f in os.listdir(out)} == before  # nothing rewritten


def test_resume_refuses_a_changed_scenario_file(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(config.dumps(config.load("paper-nominal", FIXED)))
    sweep(path, ["seed=0"], out=tmp_path / "sw", workers=1, progress=False)
    path.write_text(config.dumps(config.load("paper-nominal", [*FIXED, "guidance.dz0_m=3.0"])))
    with pytest.raises(ConfigError, match=r"the resolved scenario differs"):
        sweep(path, ["seed=0"], out=tmp_path / "sw", resume=True, workers=1, progress=False)
    manifest = json.loads((tmp_path / "sw" / "sweep.json").read_text())
    assert manifest["request"]["grid"] == {} and manifest["request"]["seeds"] == [0] and manifest["finished"]
    assert len(manifest["request_sha256"]) == 64


def test_torn_malformed_and_partial_rows_are_recomputed_on_resume(small_sweep, tmp_path):
    src, full = small_sweep
    out = tmp_path / "sw"
    out.mkdir()
    (out / "sweep.json").write_bytes((src / "sweep.json").read_bytes())
    lines = (src / "rows.jsonl").read_text().splitlines()
    assert len(lines) == 4
    point0 = [line for line in lines if json.loads(line)["point"] == 0]
    point1 = [line for line in lines if json.loads(line)["point"] == 1]
    damaged = [*point0, point1[0], point1[1][: len(point1[1]) // 2]]  # point 1: one vehicle row, one torn
    damaged += ["[1, 2]", '{"run_id": "0-0", "point": "x"}', '{"run_id": "9-9"}', point0[0]]  # junk; 0-0 twice
    (out / "rows.jsonl").write_text("\n".join(damaged))  # no final newline, like a kill mid-write
    res = sweep("paper-nominal", {"translational.N": [2, 3]}, seeds=1, workers=1, overrides=FIXED, out=out,
                resume=True, progress=False)
    assert res.skipped == 0 and len(res.notes) == 1
    assert "dropped 4 line(s)" in res.notes[0] and "2 incomplete run(s)" in res.notes[0]
    pd.testing.assert_frame_equal(comparable(res.rows), comparable(full.rows))
    again = [json.loads(line) for line in (out / "rows.jsonl").read_text().splitlines()]
    assert len(again) == 4 and {r["run_id"] for r in again} == {"0-0", "1-0"}


def test_resume_keeps_whole_runs(small_sweep, tmp_path, monkeypatch):
    src, full = small_sweep
    out = tmp_path / "sw"
    out.mkdir()
    for f in ("sweep.json", "rows.jsonl"):
        (out / f).write_bytes((src / f).read_bytes())
    lines = (out / "rows.jsonl").read_text().splitlines()
    (out / "rows.jsonl").write_text("\n".join(lines[:3]) + "\n" + lines[3][:10])  # the last run torn
    calls = []
    real = sweep_mod.run_one
    monkeypatch.setattr(sweep_mod, "run_one", lambda *a: calls.append(a[2].run_id) or real(*a))
    res = sweep("paper-nominal", {"translational.N": [2, 3]}, seeds=1, workers=1, overrides=FIXED, out=out,
                resume=True, progress=False)
    whole = {json.loads(line)["run_id"] for line in lines[:2]}
    assert res.skipped == 1 and calls == sorted({"0-0", "1-0"} - whole)
    pd.testing.assert_frame_equal(comparable(res.rows), comparable(full.rows))


def test_a_full_disk_stops_a_sweep_in_one_line_and_keeps_the_runs_before(tmp_path, monkeypatch):
    real, calls = sweep_mod._line, []

    def full_after_one_run(row):
        calls.append(row["run_id"])
        if len(set(calls)) > 1:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(row)

    monkeypatch.setattr(sweep_mod, "_line", full_after_one_run)
    out = tmp_path / "sw"
    with pytest.raises(OutputError, match=r"cannot append to .*rows.jsonl'?: No space left on device; the runs "
                                          r"before are kept \(resume continues\)$"):
        sweep("paper-nominal", ["seed=0,1"], workers=1, overrides=FIXED, out=out, progress=False)
    kept = [json.loads(line) for line in (out / "rows.jsonl").read_text().splitlines()]
    assert {r["run_id"] for r in kept} == {"0-0"} and len(kept) == 2
    monkeypatch.setattr(sweep_mod, "_line", real)
    again = sweep("paper-nominal", ["seed=0,1"], workers=1, overrides=FIXED, out=out, resume=True, progress=False)
    assert again.skipped == 1 and len(again.rows) == 4 and again.rows["error"].isna().all()


def test_a_symlinked_rows_file_is_not_written_through(small_sweep, tmp_path):
    src, _ = small_sweep
    out = tmp_path / "sw"
    out.mkdir()
    (out / "sweep.json").write_bytes((src / "sweep.json").read_bytes())
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    (out / "rows.jsonl").symlink_to(victim)
    with pytest.raises(OutputError, match="symbolic link is not followed"):
        sweep("paper-nominal", {"translational.N": [2, 3]}, seeds=1, workers=1, overrides=FIXED, out=out,
              resume=True, progress=False)
    assert victim.read_text() == "precious\n"


def test_one_sweep_at_a_time_per_folder(tmp_path):
    folder = tmp_path / "sw"
    with output.hold("out", folder), pytest.raises(OutputError, match="being written by another sweep"):
        sweep("paper-nominal", ["seed=0"], out=folder, workers=1, overrides=FIXED, progress=False)


def test_an_unreachable_dask_scheduler_leaves_nothing(tmp_path):
    pytest.importorskip("distributed")
    with pytest.raises(GmtMpcError, match="cannot connect to the Dask scheduler"):
        sweep("paper-nominal", ["seed=0"], dask="tcp://127.0.0.1:9", out=tmp_path / "sw", overrides=FIXED)
    assert not (tmp_path / "sw").exists()


def test_grid_seed_gives_each_row_its_own_seed():
    res = sweep("paper-nominal", ["seed=5,6"], workers=1, overrides=FIXED, progress=False)
    for seed in (5, 6):
        alone = summarise(simulate(config.load("paper-nominal", [*FIXED, f"seed={seed}"]), progress=False))
        row = res.rows[(res.rows["seed"] == seed) & (res.rows["vehicle"] == "proposed")].iloc[0]
        assert row["rms_exy"] == alone["vehicles"]["proposed"]["rms_exy"]
    assert res.rows.loc[res.rows["seed"] == 5, "rms_exy"].iloc[0] != res.rows.loc[res.rows["seed"] == 6,
                                                                                   "rms_exy"].iloc[0]


@pytest.mark.parametrize(("kw", "error", "match"), [
    ({"grid": ["seed=1,2"], "seeds": 2}, ConfigError, "grid seed and seeds both choose the seeds"),
    ({"grid": {"translational.N": [2]}, "overrides": ["seed=3"]}, ConfigError, "overrides seed: each run's seed"),
    ({"grid": {"translational.N": [2]}, "overrides": ["translational.N=3"]}, ConfigError, "also a grid key"),
    ({"grid": {"translational.N": []}}, ConfigError, "grid translational.N has no values"),
    ({"grid": {"translational.N": 2}}, ParameterTypeError, "must be a list of values"),
    ({"grid": 5}, ParameterTypeError, "must be a mapping"),
    ({"grid": ["seed=1"], "workers": 0}, ParameterError, r"workers \(0\) must be >= 1"),
    ({"grid": ["seed=1"], "workers": 1.5}, ParameterTypeError, r"workers \(1.5\) must be an integer"),
    ({"grid": ["seed=1"], "dask": ""}, ConfigError, r"dask \(''\) must be a scheduler address"),
    ({"grid": {"translational.N": [2]}, "seeds": [1, 1]}, ConfigError, r"seeds \(\[1, 1\]\) has a repeat"),
    ({"grid": {"translational.N": [2]}, "seeds": [0, -1]}, ConfigError, r"seeds \(-1\) must be an integer >= 0"),
    ({"grid": {"translational.N": [2]}, "seeds": 0}, ConfigError, r"seeds \(0\) must be at least 1"),
    ({"grid": {"translational.N": [2]}, "seeds": "3"}, ParameterTypeError, "must be a count or a list"),
    ({"grid": ["seed=1"], "scenario": 123}, ParameterTypeError, r"scenario \(123\) must be a bundled scenario"),
    ({"grid": ["seed=1"], "out": 123}, ParameterTypeError, r"out \(123\) must be a path"),
    ({"grid": ["seed=1"], "overrides": [3]}, ParameterTypeError, r"overrides \(3\) must be 'KEY=VALUE' strings"),
])
def test_bad_sweep_arguments_raise_the_packages_errors(kw, error, match):
    with pytest.raises(error, match=match):
        sweep(**{"scenario": "paper-nominal", "overrides": FIXED, "progress": False, **kw})


# -- escapes -----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["../../x", "a/b", ".hidden", "", "x" * 101, "nul\0"])
def test_a_scenario_name_cannot_become_a_path(capsys, tmp_path, monkeypatch, name):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match=r"^name .* must be a plain name"):
        config.load("paper-nominal", [config.assignment("name", name)])
    code, _, err = run_cli(capsys, "run", "--set", config.assignment("name", name), *SHORT)
    assert code == 2 and "must be a plain name" in one_line(err)
    assert list(tmp_path.iterdir()) == [] and not (tmp_path.parent / "x").exists()


# -- sizes -------------------------------------------------------------------------------------------------

@pytest.mark.parametrize(("override", "key"), [
    ("duration_s=1e6", "duration_s"), ("duration_s=1e308", "duration_s"), ("rotational.P=100000", "rotational.P"),
    ("translational.P=1000000", "translational.P"), ("rates.control_hz=1e7", "rates.control_hz"),
    ("rates.plant_substeps=1000000", "rates.plant_substeps"), ('translational.P="1e300s"', "translational.P"),
])
def test_sizes_that_cannot_fit_are_refused_before_allocating(capsys, monkeypatch, override, key):
    monkeypatch.setattr(memory, "available", lambda: 16e9)  # the same rule on any machine
    code, _, err = run_cli(capsys, "run", "--set", override, *SHORT[2:])
    line = one_line(err)
    assert code == 2 and line.startswith(f"gmt-mpc: error: {key} (") and "of memory" in line, line
    assert "more than the 16 GB this machine has" in line


def test_a_long_run_that_streams_its_logs_is_not_refused(monkeypatch, capsys):
    """300,000 s: every row in memory needs ~44 GB, refused with the way out; streamed at 1 Hz it fits. The
    scenario itself loads (its logs are the run's to check, which knows how it keeps them)."""
    monkeypatch.setattr(memory, "available", lambda: 16e9)
    sc = load("paper-nominal", ["duration_s=300000"])  # no refusal at load
    with pytest.raises(ConfigError, match=r"^duration_s \(300000\.0\): the logs of 3e\+07 control steps .* more than "
                                          r"the 16 GB this machine has; --stream with --log-rate keeps the logs' rows "
                                          r"on disk$"):
        memory.check(sc)
    memory.check(sc, memory.Logs(stride=100, streamed=True))
    kept = memory.estimate(sc, memory.Logs(stride=100, streamed=True))["duration_s"][0]
    assert kept == pytest.approx(memory.estimate(sc)["duration_s"][0] / 100, rel=0.5)  # the guidance rows go too
    code, _, err = run_cli(capsys, "run", "--set", "duration_s=300000", "--no-plots", "--quiet")
    assert code == 2 and "--stream with --log-rate" in one_line(err)
    huge = load("paper-nominal", ["duration_s=1e15"])  # too long even streamed at 1 Hz: no advice to do so
    with pytest.raises(ConfigError, match=r"this machine has$"):
        memory.check(huge, memory.Logs(stride=100, streamed=True))


def test_memory_estimates_bound_what_is_allocated():
    """Each estimate is above what tracemalloc measures, and within a small factor of it."""
    import tracemalloc

    from gmt_mpc.build import rotational_mpc

    assert len(CONTROL_COLUMNS) == memory.CONTROL_FLOATS and len(GUIDANCE_COLUMNS) == memory.GUIDANCE_FLOATS
    sc = config.load("paper-nominal", ["rotational.P=600", "duration_s=60"])
    parts = memory.estimate(sc)
    tracemalloc.start()
    try:
        rotational_mpc(sc)
        mpc_peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        res = simulate(config.load("paper-nominal", ["duration_s=60"]), progress=False)
        summarise(res)
        log_peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    assert mpc_peak <= parts["rotational.P"][0] <= 2 * mpc_peak
    logs = memory.estimate(res.scenario)["duration_s"][0]
    assert 0.2 * logs <= log_peak <= logs


# -- bad input ---------------------------------------------------------------------------------------------

def test_unreadable_scenario_sources_are_one_line(capsys, tmp_path):
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    for source, match in [(deep, "nested too deeply"), ("/dev/zero", "not a regular file"),
                          (tmp_path, "not a regular file")]:
        code, _, err = run_cli(capsys, "run", source, *SHORT)
        assert code == 2 and match in one_line(err)
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    res = subprocess.run([sys.executable, "-m", "gmt_mpc.cli", "show", str(fifo)], capture_output=True, text=True,
                         timeout=60)  # a FIFO with no writer must not block
    assert res.returncode == 2 and "not a regular file" in res.stderr
    with pytest.raises(ConfigError, match="nested too deeply"):
        config.load("paper-nominal", ["translational.qp_settings=" + "[" * 5000 + "]" * 5000])


def test_a_long_segment_list_names_the_bad_one():
    segs = [{"start_s": float(i)} for i in range(10_000)]
    segs[7000]["start_s"] = 1.5
    with pytest.raises(ConfigError) as exc:
        config.from_dict({"target": {"segments": segs}})
    assert str(exc.value) == ("target.segments[7000].start_s (1.5) is before target.segments[6999].start_s "
                              "(6999.0): start_s must be in increasing order")


@pytest.mark.parametrize(("argv", "code", "match"), [
    (["run", "--out", "."], 2, "must name a folder of its own"),
    (["run", "--out", ""], 2, "must name a folder of its own"),
    (["run", "--out", "/"], 2, "must name a folder of its own"),
    (["run", "--out", "a/.."], 2, "must name a folder of its own"),
    (["sweep", "paper-nominal", "--grid", "seed=0", "--out", "/dev/null"], 3, "exists and is not a folder"),
    (["sweep", "paper-nominal", "--grid", "seed=0", "--out", "FILE"], 3, "exists and is not a folder"),
    (["bench", "qp", "--quick", "--json", "FILE/x.json"], 3, "--json 'FILE' exists and is not a folder"),
    (["bench", "qp", "--quick", "--json", "x.png"], 2, "--json ('x.png') must end in .json"),
    (["bench", "qp", "--quick", "--budget-us", "nan"], 2, "must be a finite number > 0"),
    (["run", "--qp-solver", ""], 2, "translational.qp_solver"),
    (["sweep", "paper-nominal", "--grid", "seed=0", "--dask", ""], 2, "--dask ('') must be a scheduler address"),
    (["run", "--set", "name=x\nseed=3"], 2, "holds a newline"),
])
def test_bad_paths_and_flags_are_one_line(capsys, tmp_path, monkeypatch, argv, code, match, no_simulation):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "FILE").write_text("")
    got, out, err = run_cli(capsys, *argv, *(["--set", "duration_s=2"] if argv[0] != "bench" else []))
    assert got == code and match in one_line(err) and out == ""
    assert sorted(os.listdir(tmp_path)) == ["FILE"]  # nothing written


def test_solver_options_keep_their_types_and_nest():
    sc = config.load("paper-nominal", ["translational.qp_solver=osqp", "translational.qp_settings.max_iter=1",
                                       "translational.qp_settings.eps_abs=1e-6"])
    assert sc.translational.qp_settings == {"max_iter": 1, "eps_abs": 1e-6}
    assert type(sc.translational.qp_settings["max_iter"]) is int
    with pytest.raises(ConfigError, match=r"unknown key translational\.qp_settings\.a\.b"):
        config.load("paper-nominal", ["translational.qp_settings.a.b=1"])


def test_a_bundled_name_is_the_bundled_scenario_and_says_so(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper-literal").mkdir()
    assert config.load("paper-literal").name == "paper-literal"  # a folder cannot hide it
    (tmp_path / "terrain").write_text('name = "mine"\n')
    with pytest.warns(UserWarning, match=r"'terrain' is the bundled scenario, not the file 'terrain' here"):
        assert config.load("terrain").name == "terrain"
    assert config.load("./terrain").name == "mine"


def test_api_type_errors_are_the_packages_own():
    with pytest.raises(ParameterTypeError, match=r"source \(123\) must be a bundled scenario name or a path"):
        gmt_mpc.load_scenario(123)
    with pytest.raises(ParameterTypeError, match=r"overrides \(5\) must be a list of 'KEY=VALUE' strings"):
        gmt_mpc.load_scenario("paper-nominal", 5)
    assert gmt_mpc.load_scenario("paper-nominal", "seed=3").seed == 3  # one string is one override
    with pytest.raises(ParameterTypeError, match=r"e \('abc'\) must be a vector of 3 real numbers"):
        gmt_mpc.LinearMPC(gmt_mpc.ErrorModel(0.1), 10, 3, (1.0, 1.0, 1.0), 1.0).solve("abc")
    with pytest.raises(ParameterTypeError, match=r"scenario \(3.5\) must be a Scenario"):
        simulate(3.5)
    with pytest.raises(ConfigError, match=r"seed \(1.5\) must be int"):
        simulate(config.Scenario(seed=1.5, duration_s=1.0))
    with pytest.raises(ConfigError, match=r"rates.plant_substeps \('2'\) must be int"):
        config.Scenario(rates=config.Rates(plant_substeps="2")).validate()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        by_name = simulate("paper-literal", progress=False)  # diverges within seconds: a quick full run
    assert by_name.scenario == config.load("paper-literal") and by_name.diverged_at_s is not None
