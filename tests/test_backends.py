"""Every installed QP backend on fixed instances, checked against the exact solver; registry errors."""

import json

import numpy as np
import pytest

import gmt_mpc as g
from gmt_mpc import bench, cli
from gmt_mpc.errors import SolverError
from gmt_mpc.mpc import Layout
from gmt_mpc.qp import BackendUnavailableError, ParametricQP, available, check, make_backend, validate
from gmt_mpc.qp.base import ExternalBackend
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
    """Whatever a backend says: a validated answer is feasible and optimal to 1e-6 (cost against exact). The
    exact answer itself always validates, and a backend that must be accurate validates on every instance."""
    validated = 0
    for mpc, x, _ in instances():
        x = np.array(x)
        data = mpc.constraint_qp.instance(x)
        ref = make_backend("exact", mpc.constraint_qp).solve(x)
        assert validate(ref, data).validated
        backend = make_backend(name, mpc.constraint_qp, bench.TIGHT.get(name))
        try:
            res = validate(backend.solve(x), data)
        except Exception:  # a raising backend is handled by the closed loop (tests/test_sim.py)
            continue
        validated += bool(res.validated)
        if res.validated:
            kept = list(mpc.constraint_qp.kept)
            assert np.all(data.A[kept] @ res.u - data.b[kept] <= 1e-6 * (1 + np.abs(data.b[kept]).max()))
            assert cost(data, res.u) - cost(data, ref.u) <= 1e-6 * (1 + abs(cost(data, ref.u)))
            assert res.status == ref.status
    assert validated == len(instances()) or name not in ACCURATE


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


def bounded_instances(layout, count=20, seed=0):
    """(qp, xs): eq. (50) with an output bound and input bounds, and random parameters ``[e, lower, u_min
    (, u_max)]``: most of them have an input bound active at the optimum."""
    mpc = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=10, N=3, Q=[30, 10, 30], R=1.0)
    qp = mpc.constrained(layout).qp
    rng = np.random.default_rng(seed)
    xs = []
    for _ in range(count):
        bounds = [-rng.uniform(0.0, 3.0), -rng.uniform(0.2, 3.0)] + [rng.uniform(0.2, 3.0)] * layout.u_max
        xs.append(np.r_[rng.normal(size=3) * [1.5, 2.0, 0.5], bounds])
    return qp, xs


#: Both input bounds (a full box), and only the lower one (``ub = +inf`` for every input).
BOX_LAYOUTS = [Layout(lower=1, u_min=1, u_max=1), Layout(lower=1, u_min=1)]


@pytest.mark.parametrize("name", [n for n in ACCURATE if n != "exact"])
@pytest.mark.parametrize("layout", BOX_LAYOUTS, ids=["box", "lower-only"])
def test_backends_with_input_bounds_agree_with_exact(name, layout):
    """Bounds passed as bounds: the answer validates, matches exact, and its multipliers (mapped back to
    the bound rows) satisfy the KKT conditions."""
    if name not in available():
        pytest.skip(f"{name} is not installed here")
    qp, xs = bounded_instances(layout)
    ref_backend, backend = make_backend("exact", qp), make_backend(name, qp, bench.TIGHT.get(name))
    hard_active = 0
    for x in xs:
        ref = ref_backend.solve(x)
        if ref.status != "optimal":
            continue
        hard_active += bool(set(ref.active) & set(qp.hard))
        data = qp.instance(x)
        res = backend.solve(x)
        checked = validate(res, data)
        assert checked.validated, (name, x, checked)
        np.testing.assert_allclose(res.u, ref.u, rtol=0, atol=1e-6, err_msg=f"{name} {x}")
        assert res.multipliers is not None and res.multipliers.shape == (qp.A.shape[0],)
        scale = 1.0 + np.abs(data.f).max() + np.abs(data.H @ res.u).max()
        r = res.residuals(data)
        for key in ("stationarity", "dual", "complementarity"):
            assert r[key] <= 1e-6 * scale, (name, key, r)
    assert hard_active >= 5  # the instances do exercise the bounds


def _external(name, qp):
    backend = make_backend(name, qp, bench.TIGHT.get(name))
    assert isinstance(backend, ExternalBackend)
    return backend


@pytest.mark.parametrize("name", [n for n in available() if n != "exact"])
def test_backends_receive_bounds_as_bounds(name):
    """Every external backend holds only the non-bound kept rows as rows; the solver gets the rest as bounds."""
    qp, _ = bounded_instances(BOX_LAYOUTS[0], count=0)
    backend = _external(name, qp)
    bound_rows = {row for row, _, _ in qp.bounds}
    general = [i for i in qp.kept if i not in bound_rows]
    n = qp.H.shape[0]
    assert len(bound_rows) == 2 * n and len(general) == 10
    assert backend.general.size == len(general) and backend.A_general.shape == (len(general), n)
    np.testing.assert_array_equal(backend.kept[backend.general], general)
    family = name.partition(":")[0]
    if name == "daqp":
        assert backend._a.shape[0] == len(general) and backend._upper.size == n + len(general)
    elif name == "osqp":
        assert backend._m == len(general) + n  # each input's two bound rows merged into one l <= u_j <= u
    elif family == "qpsolvers":
        assert backend._G.shape[0] == len(general)
    elif family == "casadi":
        assert backend._lam.size == len(general) and backend.function.size1_in(0) == qp.B_q.shape[1]


def test_box_takes_the_tighter_of_repeated_bound_rows():
    """Two upper bounds on u0 and a lower one given twice: the tighter holds and gets the multiplier."""
    H = np.array([[2.0, 0.5], [0.5, 1.0]])
    A = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, -1.0], [1.0, 1.0]])
    qp = ParametricQP(H=H, A=A, F_q=np.hstack([np.eye(2), np.zeros((2, 5))]),
                      B_q=np.hstack([np.zeros((5, 2)), np.eye(5)]), hard=(0, 1, 2, 3))
    x = np.array([-4.0, 4.0, 1.0, 0.5, -1.0, -2.0, 5.0])  # u0 <= 1, u0 <= 0.5, -u1 <= -1, -u1 <= -2
    if "daqp" not in available():
        pytest.skip("daqp is not installed here")
    backend = _external("daqp", qp)
    b = qp.B_q[backend.kept] @ x
    lb, ub = backend.box(b)
    np.testing.assert_array_equal(lb, [-np.inf, 2.0])
    np.testing.assert_array_equal(ub, [0.5, np.inf])
    lam = backend.kept_multipliers(b, np.array([0.0]), np.array([3.0, -4.0]))
    np.testing.assert_array_equal(lam, [0.0, 3.0, 0.0, 4.0, 0.0])
    ref = make_backend("exact", qp).solve(x)
    for name in [n for n in ACCURATE if n != "exact" and n in available()]:
        res = make_backend(name, qp, bench.TIGHT.get(name)).solve(x)
        data = qp.instance(x)
        assert validate(res, data).validated, name
        np.testing.assert_allclose(res.u, ref.u, atol=1e-6, err_msg=name)
        assert res.multipliers[[0, 2]] == pytest.approx([0.0, 0.0], abs=1e-9), name  # the looser rows


@pytest.mark.parametrize("name", ["osqp", "daqp", "casadi:qpoases", "qpsolvers:quadprog"])
def test_crossed_bounds_fail(name):
    """``u_min > u_max`` (possible for a ParametricQP used directly): failed, not "solved" nor raised."""
    if name not in available():
        pytest.skip(f"{name} is not installed here")
    qp, _ = bounded_instances(BOX_LAYOUTS[0], count=0)
    res = make_backend(name, qp).solve(np.array([0.5, 0.0, 0.0, -1.0, 1.0, 0.5]))
    assert res.status == "failed"
    assert not validate(res, qp.instance(np.array([0.5, 0.0, 0.0, -1.0, 1.0, 0.5]))).validated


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
    assert code == 0 and "| backend [start] |" in out
    data = json.loads(path.read_text())
    assert {"instances", "reference", "budget_us", "backends"} <= set(data)
    assert data["reference"] == "exact" and data["instances"] > 400
    keys = {"call_median_us", "call_p95_us", "call_p99_us", "call_max_us", "call_shgeom_us", "solver_median_us",
            "success_rate", "max_violation", "max_deviation", "failures", "within_budget"}
    for name in ("exact [warm]", "daqp [cold]", "daqp [warm]", "qpsolvers:quadprog [cold]"):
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
