"""The nmpc-fov vehicle (issue 15): the footprint constraint, agreement with the linear MPC, the deadline and
failure policy, and one-line errors for bad settings."""

import json
import math

import jsonschema
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from gmt_mpc import build, cli, schema
from gmt_mpc.errors import UnknownNameError
from gmt_mpc.metrics import summarise
from gmt_mpc.models.error_dynamics import ErrorModel
from gmt_mpc.mpc import LinearMPC
from gmt_mpc.nmpc import Outcome
from gmt_mpc.nmpc import solver as nsolver
from gmt_mpc.nmpc.ocp import FovOCP, InputLimits, acceleration, inputs_for, inputs_of
from gmt_mpc.nmpc.vehicle import build_ocp
from gmt_mpc.sim.loop import simulate

TS, P, G = 0.1, 10, 9.81
TAN = math.tan(math.radians(30))
MARGIN = 0.415  # Delta_xy + Delta_z tan(30 deg) for Table 3's bounds
LIMITS = InputLimits(3.9, 15.7, 0.4, 0.4)
Q, QZ, R = (30.0, 10.0, 30.0), (30.0, 10.0, 0.0), 1.0
SOLVERS = ("ipopt", "sqpmethod:qpoases")
TIGHT = {"ipopt": {"ipopt": {"tol": 1e-10}}, "sqpmethod:qpoases": {"tol_pr": 1e-8, "tol_du": 1e-8},
         "sqp-rti:qpoases": {}}


def ocp(rho=1e4):
    return FovOCP(TS, P, Q, QZ, R, (TAN, TAN), (MARGIN, MARGIN), LIMITS, G, rho)


def params(r, v=(0.0, 0.0, 0.0), i=(0.0, 0.0, 0.0), a_mt=(0.0, 0.0, 0.0), psi=0.0, h_pref=2.8):
    return np.array([*r, *v, *i, *a_mt, psi, h_pref], dtype=float)


def solve(problem, name, p, max_iter=100):
    s = nsolver.NMPCSolver(problem, name, TIGHT[name], math.inf, max_iter, 1e-10)
    move = s.step(p)
    return s, move


def hard_feasible(problem, p):
    """Whether the footprint constraint can hold with no slack at all (IPOPT on the hard problem)."""
    s = nsolver.NMPCSolver(problem, "ipopt", {}, math.inf, 200, 1e-9)
    ub = problem.ubx.copy()
    ub[3 * problem.P:] = 0.0  # slacks fixed at 0
    res = s.solver(x0=problem.guess(s.plan), p=p, lbx=problem.lbx, ubx=ub, ubg=problem.ubg)
    return bool(s.solver.stats()["success"]) and np.all(np.array(res["g"]) <= 1e-7)


#: Relative states (x, y, h, v, a_mt, psi, h_pref) with a preferred height below what the constraint allows,
#: so that it binds within the horizon on about half of them (with rho = 1 instead of 1e4, about a third of
#: the feasible ones break it: the penalty is then not exact).
states = st.tuples(st.floats(-0.8, 0.8), st.floats(-0.8, 0.8), st.floats(1.0, 2.5), st.floats(-0.5, 0.5),
                   st.floats(-0.5, 0.5), st.floats(-0.3, 0.3), st.floats(-1.5, 1.5), st.floats(-1.5, 1.5),
                   st.floats(-0.5, 0.5), st.floats(0.2, 0.8))


@pytest.mark.parametrize("name", SOLVERS)
@settings(max_examples=15)
@given(s=states)
def test_prediction_meets_the_footprint_at_feasible_states(name, s):
    """Where the hard constraint has a solution, the soft one (exact L1 penalty) has no slack and every
    predicted step is inside the footprint with its margin, to the solver's tolerance."""
    x, y, h, vx, vy, vz, ax, ay, psi, h_pref = s
    problem = ocp()
    p = params((x, y, h), (vx, vy, vz), a_mt=(ax, ay, 0.0), psi=psi, h_pref=h_pref)
    assume(hard_feasible(problem, p))
    solver, move = solve(problem, name, p)
    assert move.outcome == Outcome.OK
    _, margin, _ = problem.predict(solver.last_x, p)
    assert np.min(np.array(margin)) >= -1e-6
    assert np.max(solver.last_x[3 * P:]) <= 1e-6


def test_a_low_start_climbs_to_meet_the_constraint():
    """From 1 m with the target 0.5 m off (outside the margin), the plan climbs: the first input's thrust is
    above hover, the slack is used only where the constraint cannot hold yet, and later steps are inside."""
    problem = ocp()
    p = params((0.5, 0.5, 1.0), h_pref=1.0)
    solver, move = solve(problem, "ipopt", p)
    assert move.outcome == Outcome.OK
    _, margin, _ = problem.predict(solver.last_x, p)
    margin = np.array(margin)
    assert margin[:, 0].min() < 0  # the first steps cannot meet it: room = h tan - margin < 0.5 at h ~ 1 m
    assert margin[:, -1].min() >= -1e-6  # by the end of the horizon it holds
    assert move.u[0] > G  # climbing


@pytest.mark.parametrize("name", [*SOLVERS, "sqp-rti:qpoases"])
@pytest.mark.parametrize("psi", [0.0, 0.4])
def test_agrees_with_the_linear_mpc_without_active_constraints(name, psi):
    """No active constraint, small angles: the first relative acceleration is eq. (51)'s with N = P, per axis.

    The cost depends on the inputs only through the relative accelerations and u -> a is one to one, so the
    agreement is exact up to the solver's tolerance (ocp.py's docstring); with the thrust row inactive, the
    real-time iteration's one step is the solution too.
    """
    problem = ocp()
    r, v, i, a_mt = (0.05, -0.03, 3.02), (0.02, 0.01, -0.01), (0.01, 0.02, 0.0), (0.1, -0.05, 0.0)
    p = params(r, v, i, a_mt, psi=psi, h_pref=3.0)
    solver, _ = solve(problem, name, p)
    _, margin, e_a = problem.predict(solver.last_x, p)
    assert np.min(np.array(margin)) > 0.5  # the constraint is far from active
    angles = np.array([inputs_of(w)[1:] for w in solver.last_x[:3 * P].reshape(P, 3)])
    assert np.all(np.abs(angles) < 0.05)  # small angles
    model = ErrorModel(TS, "exact")
    lin_xy, lin_z = LinearMPC(model, P, P, Q, R), LinearMPC(model, P, P, QZ, R)
    expected = [lin_xy.solve([r[0], v[0], i[0]]), lin_xy.solve([r[1], v[1], i[1]]),
                lin_z.solve([r[2] - 3.0, v[2], i[2]])]
    got = np.array(e_a)
    for axis in range(3):
        np.testing.assert_allclose(got[axis], expected[axis], atol=1e-5)


def test_inputs_for_inverts_the_acceleration_map():
    """Eq. (6) forward, then back (the yaw-frame thrust vector in between)."""
    u = np.array([11.0, 0.2, -0.3])
    a = np.array(acceleration(u, 0.7, G)).ravel()
    np.testing.assert_allclose(inputs_for(a, 0.7, G), u, atol=1e-12)


def test_the_prediction_is_eq6_with_the_plan_in_the_yaw_frame():
    """A plan of thrust vectors in the yaw frame gives the world relative accelerations of eq. (6)."""
    problem = ocp()
    u = np.array([11.0, 0.2, -0.3])
    a = np.array(acceleration(u, 0.7, G)).ravel()
    c, s = math.cos(0.7), math.sin(0.7)
    w = np.array([c * a[0] + s * a[1], -s * a[0] + c * a[1], a[2] + G])
    np.testing.assert_allclose(inputs_of(w), u, atol=1e-12)
    p = params((0.0, 0.0, 3.0), a_mt=(0.3, -0.2, 0.1), psi=0.7)
    e_a = np.array(problem.predict(problem.guess(np.tile(w, (P, 1))), p)[2])
    np.testing.assert_allclose(e_a, np.tile((a - [0.3, -0.2, 0.1])[:, None], (1, P)), atol=1e-12)


def test_a_deadline_miss_applies_the_shifted_plan_and_is_counted():
    problem = ocp()
    p = params((0.3, -0.2, 3.0), (0.2, 0.0, 0.0))
    s = nsolver.NMPCSolver(problem, "sqpmethod:qpoases", {}, math.inf, 50, 1e-8)
    first = s.step(p)
    assert first.outcome == Outcome.OK
    plan = s.last_x[:3 * P].reshape(P, 3)
    np.testing.assert_array_equal(first.u, inputs_of(plan[0]))
    s.deadline_s = 0.0  # every solve is now late
    for k in (1, 2):
        move = s.step(p)
        assert move.outcome == Outcome.LATE
        np.testing.assert_array_equal(move.u, inputs_of(plan[k]))


def test_a_failed_solve_applies_the_shifted_plan():
    problem = ocp()
    s = nsolver.NMPCSolver(problem, "ipopt", {}, math.inf, 50, 1e-8)
    s.step(params((0.3, -0.2, 3.0)))
    plan = s.last_x[:3 * P].reshape(P, 3)
    move = s.step(params((math.nan, 0.0, 3.0)))
    assert move.outcome == Outcome.FAILED
    np.testing.assert_array_equal(move.u, inputs_of(plan[1]))


def short(*overrides):
    return build.load("paper-nominal", ['vehicles=["proposed", "nmpc-fov"]', "duration_s=2.0", *overrides])


def test_deadline_misses_and_failures_are_counted_in_the_summary_and_the_run_completes():
    late = summarise(simulate(short("nmpc.deadline_fraction=1e-9"), progress=False))
    v = late["vehicles"]["nmpc-fov"]
    assert late["complete"] and v["nlp_solves"] == 20 and v["nlp_deadline_misses"] == 20
    assert late["vehicles"]["proposed"]["nlp_solves"] == 0
    failed = summarise(simulate(short('nmpc.solver="ipopt"', "nmpc.max_iter=1", "nmpc.fallback=[]"), progress=False))
    v = failed["vehicles"]["nmpc-fov"]
    assert failed["complete"] and v["nlp_failures"] > 0 and v["nlp_failures"] + v["nlp_deadline_misses"] <= 20
    assert set(v["nlp_solve_us"]) == {"median", "p95", "p99", "max"}
    # the same failures, each solved by the fallback (the real-time iteration with PIQP)
    recovered = summarise(simulate(short('nmpc.solver="ipopt"', "nmpc.max_iter=1"), progress=False))
    w = recovered["vehicles"]["nmpc-fov"]
    assert w["nlp_recovered"] == v["nlp_failures"] and w["nlp_failures"] == 0


def test_the_vehicle_keeps_the_target_on_a_short_run():
    s = summarise(simulate(short(), progress=False))
    jsonschema.validate(json.loads(json.dumps(s)), schema.summary_schema())  # the new fields are in the schema
    v = s["vehicles"]["nmpc-fov"]
    assert v["fov_retention"] == 1.0 and v["nlp_failures"] == 0 and v["footprint_margin_min"] > 0


def test_the_longest_horizon_is_accepted():
    """The bound is inclusive: 100 steps (10 s at 10 Hz) loads, with plan_max_age checked against it."""
    from gmt_mpc.config import ConfigError, load
    from gmt_mpc.config.schema import MAX_HORIZON_STEPS

    assert load("paper-nominal", ['vehicles=["nmpc-fov"]', 'nmpc.horizon="10s"']).nmpc.horizon == "10s"
    assert load("paper-nominal", ['vehicles=["nmpc-fov"]', f"nmpc.horizon={MAX_HORIZON_STEPS}",
                 "nmpc.plan_max_age=99"]).nmpc.horizon == 100
    with pytest.raises(ConfigError, match=r"^nmpc.horizon \(101, 101 steps\) must be at most 100 steps"):
        load("paper-nominal", ['vehicles=["nmpc-fov"]', f"nmpc.horizon={MAX_HORIZON_STEPS + 1}"])
    # the bound is the NMPC's: a run without it at 100 Hz keeps the default 2 s (200 steps) it never builds
    assert load("paper-nominal", ['vehicles=["proposed"]', "rates.guidance_hz=100.0"]).rates.guidance_hz == 100.0
    with pytest.raises(ConfigError, match=r"^nmpc.horizon \('2s', 200 steps\) must be at most 100 steps"):
        load("paper-nominal", ['vehicles=["nmpc-fov"]', "rates.guidance_hz=100.0"])


def test_the_ocp_follows_the_scenario():
    sc = short("nmpc.horizon=\"1.5s\"", "quadrotor.attitude_limits=[0.3, 0.2, 3.14]", "translational.tilt_fraction=0.5")
    problem = build_ocp(sc)
    assert problem.P == 15
    assert problem.limits.phi_max == pytest.approx(math.atan(0.5 * math.tan(0.3)))
    assert problem.limits.theta_max == pytest.approx(math.atan(0.5 * math.tan(0.2)))


@pytest.mark.parametrize(("setting", "words"), [
    ("nmpc.horizon=0", ["nmpc.horizon", ">= 1"]),
    ('nmpc.horizon="0.25s"', ["nmpc.horizon", "whole number"]),
    ("nmpc.horizon=101", ["nmpc.horizon (101, 101 steps) must be at most 100 steps"]),
    ('nmpc.horizon="1e9s"', ["nmpc.horizon ('1e9s', 10000000000 steps) must be at most 100 steps"]),
    ('nmpc.horizon="10.1s"', ["nmpc.horizon ('10.1s', 101 steps)"]),
    ('nmpc.solver="snopt"', ["nmpc.solver", "'snopt'", "sqpmethod:<qp>"]),
    ('nmpc.solver="sqpmethod:exact"', ["'exact'", "no CasADi conic plugin"]),
    ('nmpc.solver="sqpmethod:cplex"', ["'cplex'", "conic plugin"]),
    ("nmpc.R=0", ["nmpc.R", "> 0"]),
    ('nmpc.solver="sqpmethod:hpipm"', ["'sqpmethod:hpipm'", "cannot use 'hpipm'", "stage structure"]),
    ('nmpc.solver="fatrop"', ["nmpc.solver ('fatrop') cannot solve this OCP", "no stages", "did not converge"]),
    ('nmpc.fallback=["fatrop"]', ["nmpc.fallback ('fatrop') cannot solve this OCP"]),
    ('nmpc.settings={nonsense=1}', ["could not be built", "nonsense"]),
    ('nmpc.solver="sqp-rti"', ["nmpc.solver", "'sqp-rti'", "sqp-rti:<qp>"]),
    ('nmpc.solver="sqp-rti:exact"', ["'exact'", "no CasADi conic plugin"]),
    ('nmpc.solver="ipopt:qpoases"', ["nmpc.solver", "'ipopt:qpoases'"]),
    ("nmpc.jit=true", ["nmpc.jit", "'sqp-rti:qpoases'"]),  # the default solver: no JIT
    ("nmpc.plan_max_age=0", ["nmpc.plan_max_age", ">= 1"]),
    ("nmpc.plan_max_age=20", ["nmpc.plan_max_age", "shorter than nmpc.horizon", "20 steps"]),
    ('nmpc.plan_max_age="0.25s"', ["nmpc.plan_max_age", "whole number"]),
    ('nmpc.safe_input="land"', ["nmpc.safe_input", "'land'", "'linear-mpc'"]),
    ('nmpc.fallback=["snopt"]', ["nmpc.fallback", "'snopt'"]),
    ('nmpc.fallback=["sqp-rti:cplex"]', ["nmpc.fallback", "'cplex'"]),
    ('nmpc.fallback=["sqp-rti:qpoases"]', ["nmpc.fallback", "must not repeat"]),
    ('nmpc.fallback=["ipopt", "ipopt"]', ["nmpc.fallback", "must not repeat"]),
    ('nmpc.fallback=["sqpmethod:hpipm"]', ["nmpc.fallback", "cannot use 'hpipm'"]),
    ('nmpc.fallback="ipopt"', ["nmpc.fallback"]),
])
def test_bad_settings_give_one_line_errors(capsys, setting, words):
    code = cli.main(["run", "--no-plots", "--quiet", "--set", 'vehicles=["nmpc-fov"]', "--set", setting])
    err = capsys.readouterr().err.strip()
    assert code != 0 and len(err.splitlines()) == 1 and "Traceback" not in err
    for w in words:
        assert w in err


def test_a_missing_plugin_gives_a_one_line_error(capsys, monkeypatch):
    monkeypatch.setattr(nsolver.casadi_backend, "installed", lambda: ("qrqp",))
    code = cli.main(["run", "--no-plots", "--quiet", "--set", 'vehicles=["nmpc-fov"]', "--set",
                     'nmpc.solver="sqpmethod:casadi:osqp"'])
    err = capsys.readouterr().err.strip()
    assert code != 0 and len(err.splitlines()) == 1 and "'osqp'" in err and "does not load here" in err
    assert ": the QP 'osqp': its CasADi plugin does not load here" in err  # not "plugin 'osqp' its CasADi plugin"


@pytest.mark.parametrize("name", ["ipopt:", "sqpmethod:", "sqp-rti:"])
def test_a_colon_with_no_qp_is_refused(name):
    with pytest.raises(UnknownNameError, match=rf"^nmpc.solver \('{name}'\) must be 'ipopt', 'sqpmethod:<qp>'"):
        nsolver.parse(name)


def test_a_horizon_under_one_step_shows_the_value_as_written_and_in_steps():
    from gmt_mpc.config import ConfigError, load

    with pytest.raises(ConfigError, match=r"^nmpc.horizon \('0.0s', 0 steps\) must be at least 1 step \(0.1 s\)$"):
        load("paper-nominal", ['vehicles=["nmpc-fov"]', 'nmpc.horizon="0.0s"'])


@pytest.mark.parametrize(("args", "message"), [
    (["--horizon", "101"], r"--horizon \('101'\): nmpc.horizon \(101, 101 steps\) must be at most 100 steps"),
    (["--h-pref", "nan"], r"--h-pref \(nan\) must be a finite number > 0"),
])
def test_nmpc_peer_refuses_bad_arguments_in_one_line(args, message):
    import re
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).parents[1] / "benchmarks" / "nmpc_peer.py"
    proc = subprocess.run([sys.executable, str(script), *args, "--no-peer", "--steps", "1"], capture_output=True,
                          text=True, timeout=120)
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert re.search(message, err[-1]) and err[-1].startswith("nmpc_peer.py: error: ")


def test_registry_names_map_to_conic_plugins():
    assert nsolver.parse("sqpmethod:osqp") == ("sqpmethod", "osqp")
    assert nsolver.parse("sqpmethod:casadi:qrqp") == ("sqpmethod", "qrqp")
    assert nsolver.parse("sqpmethod:qpsolvers:proxqp") == ("sqpmethod", "proxqp")
    assert nsolver.parse("ipopt") == ("ipopt", None)


def test_bench_closed_loop_covers_the_nmpc_solvers(capsys):
    code = cli.main(["bench", "closed-loop", "--solvers", "exact", "--nmpc", "ipopt,sqpmethod:qrqp",
                     "--set", "duration_s=1"])
    out = capsys.readouterr().out
    assert code == 0 and "| nmpc:ipopt |" in out and "| nmpc:sqpmethod:qrqp |" in out
    code = cli.main(["bench", "closed-loop", "--solvers", "exact", "--nmpc", "nope", "--set", "duration_s=1"])
    err = capsys.readouterr().err.strip()
    assert code != 0 and len(err.splitlines()) == 1 and "nmpc.solver ('nope')" in err


def test_jit_gives_the_same_answer_and_is_compiled_once(tmp_path, monkeypatch):
    monkeypatch.setenv("GMT_MPC_CACHE", str(tmp_path))
    problem = FovOCP(TS, 3, Q, QZ, R, (TAN, TAN), (MARGIN, MARGIN), LIMITS, G, 1e4)
    p = params((0.3, -0.2, 3.0), (0.2, 0.0, 0.0))
    plain = nsolver.NMPCSolver(problem, "ipopt", {}, math.inf, 50, 1e-10).step(p)
    jit = nsolver.NMPCSolver(problem, "ipopt", {}, math.inf, 50, 1e-10, jit=True)
    libs = sorted((tmp_path / "nmpc").glob("*.so"))
    assert len(libs) == 1
    stamp = libs[0].stat().st_mtime_ns
    np.testing.assert_allclose(jit.step(p).u, plain.u, atol=1e-8)
    nsolver.NMPCSolver(problem, "ipopt", {}, math.inf, 50, 1e-10, jit=True)  # the same problem again
    assert sorted((tmp_path / "nmpc").glob("*.so")) == libs and libs[0].stat().st_mtime_ns == stamp
    assert not list((tmp_path / "nmpc").glob("*.c"))


def test_the_footprint_margin_covers_the_worst_error_at_any_yaw():
    """Errors in a world-axes box (Table 3: Delta_x 0.2 m, Delta_y 0.3 m), seen in the camera's yawed axes:
    the lateral margin is at least the worst |cos psi| Delta_x + |sin psi| Delta_y over psi (by brute force,
    every corner of the box rotated), plus Delta_z tan(fov/2) (hand values)."""
    from gmt_mpc.guidance import ErrorBounds
    from gmt_mpc.nmpc.ocp import footprint_margins

    bounds = ErrorBounds((0.10, 0.15, 0.10), (0.10, 0.15, 0.10))
    mx, my = footprint_margins(bounds, (0.5, 0.25), extra=0.01)
    worst = 0.0
    for psi in np.linspace(0.0, 2 * np.pi, 3601):
        c, s = np.cos(psi), np.sin(psi)
        for dx in (-0.2, 0.2):
            for dy in (-0.3, 0.3):
                worst = max(worst, abs(c * dx + s * dy), abs(-s * dx + c * dy))
    assert worst == pytest.approx(np.hypot(0.2, 0.3), abs=1e-6)
    assert mx >= worst + 0.2 * 0.5 + 0.01 - 1e-12 and my >= worst + 0.2 * 0.25 + 0.01 - 1e-12
    assert mx == pytest.approx(np.hypot(0.2, 0.3) + 0.1 + 0.01) and my == pytest.approx(np.hypot(0.2, 0.3) + 0.06)


def test_fatrop_is_refused_for_the_reason_given():
    """The evidence behind ``solver.REFUSED["fatrop"]`` (a reviewer's finding: it passed a probe and failed on
    the real OCP): structure detection needs the dynamics as equality constraints, which the condensed OCP
    does not have; as one dense stage, fatrop does not converge at a state where the footprint binds, where
    IPOPT does. If a later fatrop converges here, this test fails: lift the refusal then."""
    import casadi as ca

    problem = FovOCP(TS, 20, Q, QZ, R, (TAN, TAN), (MARGIN, MARGIN), LIMITS, G, 1e4)
    quiet = {"print_time": False, "fatrop": {"print_level": 0, "tol": 1e-8, "max_iter": 300}}
    try:
        fatrop = ca.nlpsol("f", "fatrop", problem.nlp, {**quiet, "structure_detection": "none"})
    except RuntimeError:
        pytest.skip("CasADi's fatrop plugin does not load here")
    with pytest.raises(RuntimeError, match="requires the 'equality' option"):
        ca.nlpsol("f", "fatrop", problem.nlp, {**quiet, "structure_detection": "auto"})
    p = params((0.6, 0.3, 1.2), (0.3, -0.2, 0.0), a_mt=(0.5, 0.3, 0.0), psi=0.4, h_pref=0.8)
    x0 = problem.guess(np.tile(problem.hover, (problem.P, 1)))
    args = {"x0": x0, "p": p, "lbx": problem.lbx, "ubx": problem.ubx, "ubg": problem.ubg}
    ipopt = nsolver.NMPCSolver(problem, "ipopt", TIGHT["ipopt"], math.inf, 200, 1e-10)
    res = ipopt.solver(**args)
    assert ipopt.solver.stats()["success"]
    assert float(np.max(np.array(res["x"])[3 * problem.P:])) > 0.1  # the footprint binds: slack used
    with nsolver.silent_stdout():
        fatrop(**args)
    assert not fatrop.stats()["success"]
