"""Every installed QP backend on fixed instances, checked against the exact solver; registry errors."""

import json

import numpy as np
import pytest

import gmt_mpc as g
from gmt_mpc import bench, cli
from gmt_mpc.errors import SolverError
from gmt_mpc.qp import BackendUnavailableError, available, check, make_backend, validate
from tests.conftest import LOW_START

#: Backends that must be exact to 1e-6 on these instances (at bench.TIGHT settings where listed).
ACCURATE = ["exact", "daqp", "osqp", "qpsolvers:daqp", "qpsolvers:quadprog", "qpsolvers:piqp",
            "qpsolvers:proxqp", "qpsolvers:qpalm", "qpsolvers:scs", "qpsolvers:osqp", "casadi:qpoases",
            "casadi:daqp", "casadi:ipqp", "casadi:osqp"]


def instances():
    """(mpc, x, kind): feasible-inactive, active, and infeasible (Euler's row 1) instances."""
    euler = g.LinearMPC(g.ErrorModel(0.1, "euler"), P=3, N=2, Q=[500, 500, 1000], R=1.0)
    exact = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=10, N=3, Q=[30, 10, 30], R=1.0)
    return [(euler, [-1.0, 0.0, 0.0, -2.0], "inactive"), (euler, [-1.78, -2.2, 0.0, -2.0], "active"),
            (euler, [-2.5, 0.0, 0.0, -2.0], "infeasible"), (exact, [-1.0, 0.5, 0.0, -2.0], "inactive"),
            (exact, [-1.95, -2.0, 0.0, -2.0], "active"), (exact, [-1.69, -3.7, 0.5, -2.0], "active")]


def cost(data, u):
    return 0.5 * u @ data.H @ u + data.f @ u


def test_instances_are_what_they_say():
    for mpc, x, kind in instances():
        r = make_backend("exact", mpc.constraint_qp).solve(np.array(x))
        assert r.status == ("softened" if kind == "infeasible" else "optimal")
        assert bool(r.active) == (kind != "inactive")


@pytest.mark.parametrize("name", available())
def test_validation_is_honest(name):
    """Whatever a backend says: a validated answer is feasible and optimal to 1e-6 (cost against exact)."""
    for mpc, x, _ in instances():
        x = np.array(x)
        data = mpc.constraint_qp.instance(x)
        ref = make_backend("exact", mpc.constraint_qp).solve(x)
        backend = make_backend(name, mpc.constraint_qp, bench.TIGHT.get(name))
        try:
            res = validate(backend.solve(x), data)
        except Exception:  # a raising backend is handled by the closed loop (tests/test_sim.py)
            continue
        if res.validated:
            kept = list(mpc.constraint_qp.kept)
            assert np.all(data.A[kept] @ res.u - data.b[kept] <= 1e-6 * (1 + np.abs(data.b[kept]).max()))
            assert cost(data, res.u) - cost(data, ref.u) <= 1e-6 * (1 + abs(cost(data, ref.u)))
            assert res.status == ref.status


@pytest.mark.parametrize("name", ACCURATE)
def test_accurate_backends_agree_with_exact(name):
    if name not in available():
        pytest.skip(f"{name} is not installed here")
    for mpc, x, kind in instances():
        x = np.array(x)
        ref = make_backend("exact", mpc.constraint_qp).solve(x)
        res = make_backend(name, mpc.constraint_qp, bench.TIGHT.get(name)).solve(x)
        checked = validate(res, mpc.constraint_qp.instance(x))
        assert checked.validated, (name, kind, checked)
        assert res.status == ref.status
        np.testing.assert_allclose(res.u, ref.u, rtol=1e-5, atol=1e-6, err_msg=f"{name} {kind}")
        assert res.slack == pytest.approx(ref.slack, abs=1e-9)


def test_wrong_answers_and_false_alarms_are_caught():
    """The validator fails 'solved' answers that are wrong and passes failures that are right."""
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=10, N=3, Q=[30, 10, 30], R=1.0)
    x = np.array([-1.95, -2.0, 0.0, -2.0])
    data = mpc.constraint_qp.instance(x)
    good = make_backend("exact", mpc.constraint_qp).solve(x)
    import dataclasses

    wrong = dataclasses.replace(good, u=good.u * 1.01, solver="liar")
    assert validate(good, data).validated and not validate(wrong, data).validated
    alarm = dataclasses.replace(good, status="failed", solver="pessimist")
    checked = validate(alarm, data)
    assert not checked.validated and checked.kkt_residual < 1e-12  # exact, but it said failed


def test_registry_errors():
    with pytest.raises(g.UnknownNameError, match=r"solver \('qpsolver:daqp'\) is unknown .*available: exact"):
        check("qpsolver:daqp")
    with pytest.raises(BackendUnavailableError, match="known but not installed"):
        check("qpsolvers:mosek")
    mpc = g.LinearMPC(g.ErrorModel(0.1), P=3, N=2, Q=[1, 1, 1], R=1.0)
    with pytest.raises(SolverError, match="'exact' takes no settings"):
        make_backend("exact", mpc.constraint_qp, {"tol": 1})
    if "osqp" in available():
        with pytest.raises(SolverError, match=r"solver 'osqp' could not be set up"):
            make_backend("osqp", mpc.constraint_qp, {"no_such_setting": 1})


def test_bench_qp_quick_json(tmp_path, capsys):
    path = tmp_path / "bench.json"
    code = cli.main(["bench", "qp", "--quick", "--solvers", "exact,daqp,qpsolvers:quadprog", "--json", str(path)])
    out = capsys.readouterr().out
    assert code == 0 and "| backend |" in out
    data = json.loads(path.read_text())
    assert {"instances", "reference", "budget_us", "backends"} <= set(data)
    assert data["reference"] == "exact" and data["instances"] > 400
    keys = {"median_us", "p95_us", "p99_us", "max_us", "shgeom_us", "success_rate", "max_violation", "max_deviation",
            "failures", "within_budget"}
    for name in ("exact", "daqp", "qpsolvers:quadprog"):
        assert keys <= set(data["backends"][name])
        assert data["backends"][name]["success_rate"] == 1.0
    assert path.with_suffix(".png").is_file()
    assert any(s["source"] == "recorded" for s in data["sets"].values())
    fractions = [s["active_fraction"] for s in data["sets"].values() if s["source"] == "random"]
    assert all(f == pytest.approx(0.5) for f in fractions)


def test_bench_closed_loop_same_outcome(capsys):
    overrides = ["duration_s=8", *LOW_START]
    table = bench.closed_loop_benchmark("paper-nominal", ["exact", "daqp", "qpsolvers:quadprog"], overrides)
    assert table["exact"]["proposed.fallback_count"] > 0
    assert bench.same_outcome(table) == {"exact": True, "daqp": True, "qpsolvers:quadprog": True}
    sets = [arg for o in overrides for arg in ("--set", o)]
    assert cli.main(["bench", "closed-loop", "--solvers", "exact,daqp", *sets]) == 0
    assert "same outcome as exact" in capsys.readouterr().out


def test_cli_rejects_bad_solver_lists(capsys):
    assert cli.main(["bench", "qp", "--solvers", "exact,nope"]) == 2
    assert "solver ('nope') is unknown" in capsys.readouterr().err
