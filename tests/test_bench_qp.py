"""The QP benchmark (issue 14): own call beside the toolkit's call, warm and cold profiles, counted warnings,
raw times and machine info, explained columns, and the qpbenchmark export checked by independent solvers."""

import importlib.util
import json
import warnings

import numpy as np
import pytest
import qpsolvers

from gmt_mpc import bench, cli
from gmt_mpc.bench.export import MODULE, export
from gmt_mpc.bench.report import COLUMNS
from gmt_mpc.qp import available, make_backend, register
from gmt_mpc.qp.problem import QPResult, QPStatus


@pytest.fixture(scope="module")
def small_sets():
    return bench.random_sets(6, seed=3)


def test_sets_include_every_bound_layout_of_eq_50(small_sets):
    layouts = {s.layout_name for s in small_sets}
    assert layouts == {"lower", "lower+u_min+u_max", "lower+upper+u_min+u_max"}
    two_sided = next(s for s in small_sets if s.layout_name == "lower+upper+u_min+u_max")
    assert two_sided.xs.shape[1] == 3 + 4  # e, lower, upper, u_min, u_max
    assert np.all(two_sided.xs[:, 4] > 0) and np.all(two_sided.xs[:, 3] < 0)  # upper > 0 > lower


def test_export_solutions_agree_with_two_independent_solvers(small_sets, tmp_path):
    qpbenchmark = pytest.importorskip("qpbenchmark")
    counts = export(small_sets, tmp_path)
    solutions = json.loads((tmp_path / "solutions.json").read_text())
    files = sorted((tmp_path / "data").glob("*.npz"))
    assert counts["exported"] == len(solutions) == len(files) > 0
    assert counts["exported"] + counts["skipped_softened"] == sum(len(s.xs) for s in small_sets)
    assert {p.stem for p in files} == set(solutions)
    seen_bounds = set()
    for path in files[:: max(1, len(files) // 12)]:
        problem = qpbenchmark.Problem.load(str(path))
        seen_bounds.add((problem.lb is not None, problem.ub is not None))
        for solver in ("quadprog", "daqp"):
            x = qpsolvers.solve_problem(problem, solver=solver).x
            assert np.allclose(x, solutions[problem.name]["x"], atol=1e-6), (problem.name, solver)
    assert (True, True) in seen_bounds and (False, False) in seen_bounds


def test_export_module_is_a_qpbenchmark_test_set(small_sets, tmp_path):
    pytest.importorskip("qpbenchmark")
    export(small_sets[:2], tmp_path)
    spec = importlib.util.spec_from_file_location("gmt_mpc_qpbenchmark", tmp_path / MODULE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    test_set = mod.GmtMpcQpbenchmark()  # the class name qpbenchmark derives from the file name
    names = [p.name for p in test_set]
    assert names == sorted(test_set.solutions()) and names


def test_profiles_warm_and_cold_only_where_the_backend_can_warm_start():
    rows = bench.variants(["exact", "daqp", "osqp", "qpsolvers:quadprog", "qpsolvers:proxqp"], True, True, False)
    labels = {label: settings for label, _, _, settings in rows}
    assert set(labels) == {"exact [warm]", "daqp [warm]", "daqp [cold]", "osqp [warm]", "osqp [cold]",
                           "qpsolvers:quadprog [cold]", "qpsolvers:proxqp [warm]", "qpsolvers:proxqp [cold]"}
    assert labels["daqp [warm]"] == {"warm_start": True} and labels["exact [warm]"] == {}


@pytest.mark.parametrize("name", ["daqp", "osqp", "qpsolvers:daqp", "casadi:qpoases"])
def test_warm_started_backends_give_exact_answers(name, small_sets):
    if name not in available():
        pytest.skip(f"{name} not installed")
    iset = next(s for s in small_sets if s.layout_name == "lower+u_min+u_max")
    qp = iset.loop.qp
    exact = make_backend("exact", qp)
    warm = make_backend(name, qp, {"warm_start": True, **bench.TIGHT.get(name, {})})
    assert warm.warm
    for x in np.vstack([iset.xs, iset.xs]):  # the second pass starts from the first pass's answers
        ref, res = exact.solve(x), warm.solve(x)
        if ref.status == QPStatus.OPTIMAL:
            assert np.allclose(res.u, ref.u, atol=1e-6)


def test_qpsolvers_warm_start_passes_the_previous_answer(monkeypatch, small_sets):
    qp = small_sets[0].loop.qp
    backend = make_backend("qpsolvers:quadprog", qp, {"warm_start": True})
    seen = []
    real = qpsolvers.solve_problem

    def spy(problem, solver, initvals=None, **kw):
        seen.append(None if initvals is None else np.array(initvals))
        return real(problem, solver=solver, **kw)

    monkeypatch.setattr(qpsolvers, "solve_problem", spy)
    first = backend.solve(small_sets[0].xs[0])
    backend.solve(small_sets[0].xs[1])
    assert seen[0] is None and np.array_equal(seen[1], first.u)


class _Noisy:
    """A backend that warns and prints on every solve (exact's answers)."""

    name = "noisy"
    build_s = 0.0

    def __init__(self, qp, settings=None):
        self._exact = make_backend("exact", qp)

    def solve(self, x) -> QPResult:
        warnings.warn("noisy backend says hello", UserWarning, stacklevel=1)
        print("noisy banner")
        return self._exact.solve(x)

    def solve_u(self, x):
        return self.solve(x).u


def test_benchmark_counts_warnings_and_prints_instead_of_showing_them(small_sets, capfd):
    register("noisy", _Noisy)
    sets = small_sets[:2]
    result = bench.qp_benchmark(["exact", "noisy"], sets=sets, progress=False, tight=False)
    out = capfd.readouterr()
    assert "noisy banner" not in out.out + out.err and "hello" not in out.out + out.err
    n = sum(len(s.xs) for s in sets)
    counts = result["backends"]["noisy [cold]"]["warnings"]
    # solver_us (solve_u) and call_us (solve) each warn and print once per instance
    assert counts == {"UserWarning: noisy backend says hello": 2 * n, "printed: noisy banner": 2 * n}
    assert result["backends"]["noisy [cold]"]["success_rate"] == 1.0
    assert result["_raw"]["set"].shape == (n,) and result["_raw"]["noisy [cold].call_us"].shape == (n,)


def test_bench_qp_cli_writes_raw_times_machine_and_explains_every_column(tmp_path, capsys):
    path = tmp_path / "b.json"
    code = cli.main(["bench", "qp", "--quick", "--quiet", "--no-tight", "--solvers", "exact,daqp", "--json", str(path),
                     "--export", str(tmp_path / "qpb")])
    out = capsys.readouterr().out
    assert code == 0
    header = next(line for line in out.splitlines() if line.startswith("| backend [start]"))
    assert [c.strip() for c in header.strip("|").split("|")] == list(COLUMNS)
    for column in COLUMNS:
        assert f"- **{column}**:" in out
    data = json.loads(path.read_text())
    raw = np.load(tmp_path / "b_raw.npz")
    assert raw["set"].size == data["instances"] and raw["set_labels"].size == len(data["sets"])
    for label, row in data["backends"].items():
        assert raw[f"{label}.call_us"].size == data["instances"]
        assert {"solver_median_us", "call_median_us", "wrapper_us", "solver_api", "warnings", "start"} <= set(row)
    assert {"cpu", "cores", "python", "versions"} <= set(data["machine"])
    assert data["machine"]["versions"]["daqp"] != "not installed"
    sizes = {(r["P"], r["N"]) for r in data["exact_against_daqp"]}
    assert sizes == set(bench.SIZES)
    for r in data["exact_against_daqp"]:
        assert r["ratio"] == pytest.approx(r["exact_solve_u_us"] / r["daqp_model_cold_us"])
        assert r["public_ratio"] == pytest.approx(r["exact_public_us"] / r["daqp_solve_us"])
    claims = [line for line in out.splitlines() if line.startswith("- P=")]
    assert len(claims) == 2 * len(bench.SIZES)
    assert sum("exact.solve_u" in c and "daqp.Model" in c and "first pass" in c for c in claims) == len(bench.SIZES)
    assert sum("the public call" in c and "daqp.solve" in c for c in claims) == len(bench.SIZES)
    assert (tmp_path / "qpb" / MODULE).is_file() and (tmp_path / "b.png").is_file()


def test_ecdf_panels_cover_every_row_once_and_stay_readable():
    from gmt_mpc.bench.report import PER_PANEL, ecdf_panels

    names = ["exact", "daqp", "osqp", *[f"qpsolvers:s{i}" for i in range(12)], "casadi:qpoases"]
    rows = {f"{n} [{s}]": {"backend": n} for n in names for s in ("warm", "cold")}
    panels = ecdf_panels(rows)
    labels = [lb for _, lbs in panels for lb in lbs]
    assert sorted(labels) == sorted(rows)
    for _, lbs in panels:
        assert len({rows[lb]["backend"] for lb in lbs}) <= PER_PANEL
    assert [t for t, _ in panels if t.startswith("qpsolvers")] == ["qpsolvers (1/3)", "qpsolvers (2/3)",
                                                                    "qpsolvers (3/3)"]


@pytest.mark.parametrize("args, message", [
    (["--export", "FILE"], "--export ('FILE'): 'FILE' exists and is not a folder"),
])
def test_bench_qp_bad_input_is_one_line(args, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "FILE").write_text("x")
    assert cli.main(["bench", "qp", "--solvers", "exact", *args]) == 2
    err = capsys.readouterr().err
    assert err == f"gmt-mpc: error: {message}\n"


class _Broken:
    """A backend that cannot be built: every instance fails, and the report still writes (no NaN in JSON)."""

    def __init__(self, qp, settings=None):
        raise RuntimeError("no such solver here")


def test_a_backend_that_cannot_be_built_fails_every_instance_and_the_json_is_valid(small_sets, tmp_path):
    import math

    from gmt_mpc.output import write_json

    register("broken", _Broken)
    result = bench.qp_benchmark(["exact", "broken"], sets=small_sets[:1], progress=False, tight=False)
    row = result["backends"]["broken [cold]"]
    assert row["failures"] == len(small_sets[0].xs) and row["success_rate"] == 0.0
    assert row["call_median_us"] is None and any("no such solver here" in e for e in row["errors"])
    assert all(not (isinstance(v, float) and math.isnan(v)) for v in row.values())
    write_json(tmp_path / "b.json", {k: v for k, v in result.items() if not k.startswith("_")})
    assert "| broken [cold] | - | - |" in bench.markdown(result)
