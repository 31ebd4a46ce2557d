"""The comparison's table over seeds (gmt_mpc.nmpc.compare.seeds_table): k/n, Wilson intervals, same runs."""

import importlib.util
import sys
from pathlib import Path

import pandas as pd
import pytest
from scipy.stats import binomtest

from gmt_mpc.nmpc import compare


def row(case, seed, kept, diverged=None, factor="hills", level="2 m / 20 m"):
    r = {"set": "stress", "case": case, "seed": seed, "factor": factor, "level": level, "error": None,
         "diverged_vehicle": diverged}
    for name, k in zip(compare.THREE, kept, strict=True):
        r[f"{name}.fov_retention"] = 1.0 if k else 0.9
    return r


def test_counts_kept_runs_on_the_runs_both_sets_hold_with_wilson_intervals():
    rt = [row("a", 0, (1, 0, 1)), row("a", 1, (1, 1, 1), diverged="nmpc-fov"), row("b", 0, (0, 0, 0)),
          row("c", 0, (1, 1, 1))]  # "c" has no converged run: left out of every column
    conv = [row("a", 0, (1, 0, 0)), row("a", 1, (1, 1, 1)), row("b", 0, (1, 1, 1))]
    text = compare.seeds_table(rt, conv)
    ci = binomtest(2, 3).proportion_ci(method="wilson")
    assert f"2/3 [{ci.low:.2f}, {ci.high:.2f}]" in text
    all_row = next(line for line in text.splitlines() if line.startswith("| **all**"))
    # proposed 2/3; fixed-altitude 1/3; converged NMPC 2/3 (a/0 lost, b/0 kept); real-time 1/3 (a/1 diverged)
    assert [c.strip("* ").split(" ")[0] for c in all_row.split("|")[2:-1]] == ["2/3", "1/3", "2/3", "1/3"]
    assert all_row.split("|")[2].strip("* ").endswith("; 0.967")  # proposed: (1 + 1 + 0.9) / 3
    assert "3 runs (seeds 0, 1)" in text
    assert "| diverged | 0 | 0 | 0 | 1 |" in text


def full_row(label, retention=1.0):
    """A finished run's row as compare.run_one writes it (the numbers are placeholders for the table)."""
    r = {**label, "error": None, "diverged_at_s": None, "diverged_vehicle": None, "budget_us": 1e5, "solver": "x"}
    for name in compare.THREE:
        r.update({f"{name}.{k}": 0 for k in compare.FIELDS})
        r.update({f"{name}.fov_retention": retention, f"{name}.footprint_margin_min": 0.5,
                  f"{name}.nlp_median_us": 1.0, f"{name}.nlp_p99_us": 2.0, f"{name}.nlp_max_us": 3.0})
    return r


SETTINGS = ["nmpc.max_iter=200"]


def test_resume_keeps_finished_rows_and_leaves_the_missing_and_errored_runs():
    job_list = compare.jobs(["paper-nominal", "terrain"], True, range(2), SETTINGS, [1.0])
    labels = [j[0] for j in job_list]
    old = [full_row(labels[0]), {**labels[1], "error": "RuntimeError: x"}, full_row(labels[3])]
    old[2]["seed"] = float(old[2]["seed"])  # as a CSV gives it back
    kept, todo = compare.resume(job_list, old)
    assert kept == [old[0], old[2]]
    assert [j[0] for j in todo] == [labels[1], labels[2], *labels[4:]]
    assert len(todo) == len(job_list) - 2


def test_resume_refuses_other_settings_and_other_runs():
    job_list = compare.jobs(["paper-nominal"], None, range(1), SETTINGS)
    other = compare.jobs(["paper-nominal"], None, range(1), ["nmpc.max_iter=100"])
    with pytest.raises(ValueError, match=r"max_iter=100.*same --set"):
        compare.resume(job_list, [full_row(other[0][0])])
    with pytest.raises(ValueError, match=r"'terrain'.*same --grid"):
        compare.resume(job_list, [full_row({**job_list[0][0], "case": "terrain"})])
    without = full_row(job_list[0][0])
    del without["settings"]  # a row written before the settings column
    with pytest.raises(ValueError, match=r"settings of 'paper-nominal' seed None in rows\.csv = None"):
        compare.resume(job_list, [without])


def test_resume_refuses_the_short_grids_rows_under_the_full_grid():
    """The two grids share case labels (a reviewer's finding: 60 s rows were kept as 150 s runs)."""
    short = compare.jobs([], True, range(1), SETTINGS, [1.0])
    full = compare.jobs([], False, range(1), SETTINGS, [1.0])
    shared = {compare._run_key(j[0]) for j in short} & {compare._run_key(j[0]) for j in full}
    assert shared  # the same (set, case, seed) in both
    label = next(j[0] for j in short if compare._run_key(j[0]) in shared)
    with pytest.raises(ValueError, match=r"in this job list = .*same --grid, --seeds and --ratios$"):
        compare.resume(full, [full_row(label)])
    kept, _ = compare.resume(short, [full_row(label)])  # under its own grid it is kept
    assert kept == [full_row(label)]


@pytest.mark.parametrize(("damage", "message"), [
    (lambda r: r.pop("set"), r"^rows\.csv has no set column"),
    (lambda r: r.update(seed="x"), r"seed 'x', not a whole number$"),
    (lambda r: r.update({"nmpc-fov.fov_retention": None}), r"nmpc-fov\.fov_retention = None, not a number"),
    (lambda r: r.update({"proposed.fov_retention": "abc"}), r"proposed\.fov_retention = 'abc', not a number"),
])
def test_resume_refuses_a_cut_or_edited_row_in_one_line(damage, message):
    job_list = compare.jobs([], True, range(1), SETTINGS, [1.0])
    bad = full_row(job_list[0][0])
    damage(bad)
    with pytest.raises(ValueError, match=message):
        compare.resume(job_list, [full_row(job_list[1][0]), bad])


def test_resume_refuses_a_duplicated_row():
    job_list = compare.jobs([], True, range(1), SETTINGS, [1.0])
    with pytest.raises(ValueError, match=r"twice: remove one$"):
        compare.resume(job_list, [full_row(job_list[0][0]), full_row(job_list[0][0])])


def _script():
    spec = importlib.util.spec_from_file_location("nmpc_compare_script",
                                                  Path(__file__).parents[1] / "benchmarks" / "nmpc_compare.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_script_resumes_running_only_the_missing_runs(tmp_path, monkeypatch, capsys):
    ran = []

    def fake_run_one(label, source, overrides):
        ran.append((label["case"], label["seed"]))
        return full_row(label, retention=0.5)

    monkeypatch.setattr(compare, "run_one", fake_run_one)
    script = _script()
    monkeypatch.setattr(script, "bundled", lambda: ["paper-nominal", "terrain"])
    args = ["nmpc_compare.py", "--grid", "short", "--ratios", "1", "--seeds", "2", "--workers", "1",
            "--out", str(tmp_path), "--resume", *(f"--set={s}" for s in SETTINGS)]
    job_list = compare.jobs(["paper-nominal", "terrain"], True, range(2), SETTINGS, [1.0])
    old = [full_row(job_list[0][0]), full_row(job_list[2][0])]  # two finished runs of a stopped comparison
    pd.DataFrame(old).to_csv(tmp_path / "rows.csv", index=False)
    monkeypatch.setattr(sys, "argv", args)
    assert script.main() == 0
    expected = [(j[0]["case"], j[0]["seed"]) for k, j in enumerate(job_list) if k not in (0, 2)]
    assert ran == expected
    rows = compare.read_rows(tmp_path / "rows.csv")
    assert len(rows) == len(job_list)
    by_key = {compare._run_key(r): r["nmpc-fov.fov_retention"] for r in rows}
    assert by_key[compare._run_key(job_list[0][0])] == 1.0  # kept, not rerun
    assert by_key[compare._run_key(job_list[1][0])] == 0.5  # run now
    # the same --out with another setting: a one-line error, exit 2, nothing run, the rows untouched
    ran.clear()
    monkeypatch.setattr(sys, "argv", [*args[:-1], "--set=nmpc.max_iter=100"])
    capsys.readouterr()
    assert script.main() == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "nmpc.max_iter=100" in err and "--resume" in err
    assert ran == [] and len(compare.read_rows(tmp_path / "rows.csv")) == len(job_list)


def test_markdown_has_the_converged_nmpc_as_a_fourth_vehicle_on_the_runs_both_sets_hold():
    def stress(case, seed, retention, margin):
        r = full_row({"set": "stress", "case": case, "seed": seed, "factor": "hills", "level": "2 m / 20 m"},
                     retention)
        r["nmpc-fov.footprint_margin_min"] = margin
        return r

    rt = [stress("a", 0, 1.0, 0.3), stress("b", 0, 0.8, -2.0), stress("c", 0, 1.0, 0.1)]  # "c": no converged run
    conv = [stress("a", 0, 0.9, -0.5), stress("b", 0, 1.0, 0.2)]
    conv[1]["nmpc-fov.nlp_recovered"] = 7
    text = compare.markdown(rt, conv)
    assert "Stress grid, 2 runs (seeds 0)" in text
    lines = {line.split("|")[1].strip(): line for line in text.splitlines() if line.startswith("| ")}
    lo, hi = (f"{x:.2f}" for x in binomtest(1, 2).proportion_ci(method="wilson"))
    conv_line = lines["nmpc-fov converged (no deadline)"].split("|")
    assert conv_line[2].strip() == f"1/2 [{lo}, {hi}]" and conv_line[3].strip() == "0.9500"
    assert conv_line[4].strip() == "-0.500" and conv_line[-2].strip() == "0 / 0 / 7 / 0"
    rt_line = lines["nmpc-fov real-time"].split("|")
    assert rt_line[2].strip() == f"1/2 [{lo}, {hi}]" and rt_line[4].strip() == "-2.000"
    assert lines["proposed"].split("|")[2].strip().startswith("1/2")  # full_row: every vehicle like the NMPC


def test_the_script_with_no_stress_grid_gives_the_scenario_table_and_no_intervals(tmp_path, monkeypatch, capsys):
    """``--grid none`` (a reviewer's finding: ``wilson(0, 0)`` had raised at the table): the bundled scenarios'
    table, a one-line note instead of the table over seeds, exit 0."""
    monkeypatch.setattr(compare, "run_one", lambda label, source, overrides: full_row(label))
    script = _script()
    monkeypatch.setattr(script, "bundled", lambda: ["paper-nominal", "terrain"])
    monkeypatch.setattr(sys, "argv", ["nmpc_compare.py", "--grid", "none", "--workers", "1", "--out", str(tmp_path)])
    assert script.main() == 0
    text = (tmp_path / "table.md").read_text()
    assert "| paper-nominal | proposed |" in text and "| terrain | nmpc-fov |" in text
    assert "Stress grid" not in text and "Wilson" not in text and "[" not in text
    assert text.strip().splitlines()[-1].startswith("No stress-grid runs")
    assert (tmp_path / "compare.png").stat().st_size > 0


def _bad_rows(tmp_path, kind):
    """A rows.csv that is not one nmpc_compare.py wrote whole (a reviewer's cases), and the message's start."""
    path = tmp_path / "in" / "rows.csv"
    path.parent.mkdir()
    job_list = compare.jobs(["paper-nominal"], None, range(1), SETTINGS)
    good = pd.DataFrame([full_row(job_list[0][0])])
    if kind == "directory":
        path.mkdir()
    elif kind == "empty":
        path.write_text("")
    elif kind == "columns":
        path.write_text("a,b\n1,2\n")
    elif kind == "binary":
        path.write_bytes(bytes(range(256)) * 4)
    elif kind == "cut":  # the last line cut in the middle, as a killed writer leaves it
        text = good.to_csv(index=False)
        path.write_text(text[: len(text) - 40])
    return path, {"missing": "is missing", "directory": "is a directory", "empty": "is empty",
                  "columns": "rows.csv has no set, case, seed", "binary": "", "cut": "not a number"}[kind]


@pytest.mark.parametrize("kind", ["missing", "directory", "empty", "columns", "binary", "cut"])
@pytest.mark.parametrize("flag", ["--from-rows", "--ideal", "--resume"])
def test_the_script_refuses_a_bad_rows_file_in_one_line(tmp_path, monkeypatch, capsys, flag, kind):
    """Exit 2, one line naming the flag and the file, nothing run, no traceback."""
    path, message = _bad_rows(tmp_path, kind)
    monkeypatch.setattr(compare, "run_one", lambda *a: pytest.fail("a run was started"))
    script = _script()
    monkeypatch.setattr(script, "bundled", lambda: [])
    good = tmp_path / "good.csv"
    pd.DataFrame([full_row(compare.jobs(["paper-nominal"], None, range(1), SETTINGS)[0][0])]).to_csv(good, index=False)
    if flag == "--resume":
        if kind == "missing":
            return  # no rows.csv: nothing to resume, a fresh run (tested above)
        argv = ["--grid", "none", "--out", str(path.parent), "--resume", *(f"--set={s}" for s in SETTINGS)]
    else:
        argv = ["--from-rows", str(good), "--ideal", str(path)] if flag == "--ideal" else ["--from-rows", str(path)]
        argv += ["--out", str(tmp_path / "out")]
    monkeypatch.setattr(sys, "argv", ["nmpc_compare.py", *argv])
    capsys.readouterr()
    assert script.main() == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith(f"nmpc_compare.py: error: {flag}: {path}")
    assert message in err
