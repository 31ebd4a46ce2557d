"""The nmpc-fov vehicle's fallback chain: the qpOASES failure the stress grid met, its fix (the same QP on a
fresh solver), the fallback solver, the shifted plan up to nmpc.plan_max_age, then the safe input; all counted.

The stored pair of QPs (tests/data/nmpc_qpoases_tq_pair.npz) is the real-time iteration's QPs of two
consecutive guidance steps of the stress-grid run "hills 2 m / 20 m, burst 0.9 at 30 s", seed 0, with late
steps injected (30 % of steps, numpy seed 1) in the round-three code, where that run lost its QP for good:
solved cold, the second QP is easy (qpOASES and HiGHS agree); hot-started from the first, qpOASES stops
with "TQ factorisation" and then refuses every later QP (docs/nmpc.md, "The fallback chain").
"""

import json
import math

import casadi as ca
import jsonschema
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gmt_mpc import build, schema
from gmt_mpc.bench import stress
from gmt_mpc.metrics import summarise
from gmt_mpc.nmpc import Outcome
from gmt_mpc.nmpc import solver as nsolver
from gmt_mpc.nmpc.ocp import InputLimits, acceleration, inputs_of
from gmt_mpc.nmpc.vehicle import NMPCVehicle, build_ocp
from gmt_mpc.qp.base import silent_stdout
from gmt_mpc.sim.loop import simulate

DATA = "tests/data/nmpc_qpoases_tq_pair.npz"


@pytest.fixture(scope="module")
def grid_ocp():
    return build_ocp(stress.load(stress.BASE, list(stress.BASE_OVERRIDES)))


@pytest.fixture(scope="module")
def pair(grid_ocp):
    """The two stored QPs as conic arguments (the OCP's sparsity, bounds)."""
    d = np.load(DATA)
    sh, sa = grid_ocp.qp_data.sparsity_out("h"), grid_ocp.qp_data.sparsity_out("a")
    assert d["h"].shape[1] == sh.nnz() and d["a"].shape[1] == sa.nnz()  # the data fit this OCP
    return [{"h": ca.DM(sh, d["h"][k]), "a": ca.DM(sa, d["a"][k]), "g": d["g"][k], "lba": -ca.inf,
             "uba": d["uba"][k], "lbx": grid_ocp.lbx, "ubx": grid_ocp.ubx, "x0": d["x0"][k],
             "lam_x0": d["lam_x0"][k], "lam_a0": d["lam_a0"][k]} for k in range(2)]


def conic(ocp, plugin):
    sp = {"h": ocp.qp_data.sparsity_out("h"), "a": ocp.qp_data.sparsity_out("a")}
    with silent_stdout():
        return ca.conic("t", plugin, sp, nsolver._qp_options(plugin))


def cold(ocp, plugin, qp):
    c = conic(ocp, plugin)
    x = np.array(c(**qp)["x"]).ravel()
    assert c.stats()["success"]
    return x


def test_casadi_qpoases_fails_for_good_after_one_failed_hot_start(grid_ocp, pair):
    """The root cause: the second QP solved cold is easy, hot-started from the first it fails, and the same
    solver then refuses every later QP, the easy one included."""
    x_highs = cold(grid_ocp, "highs", pair[1])
    np.testing.assert_allclose(cold(grid_ocp, "qpoases", pair[1]), x_highs, atol=1e-7)
    c = conic(grid_ocp, "qpoases")
    with silent_stdout():
        c(**pair[0])
        assert c.stats()["success"]
        c(**pair[1])
        assert not c.stats()["success"] and "TQ" in c.stats()["return_status"]
        c(**pair[0])
    assert not c.stats()["success"] and "not solved" in c.stats()["return_status"]


def test_the_real_time_iteration_retries_on_a_fresh_solver(grid_ocp, pair):
    rti = nsolver.RealTimeIteration(grid_ocp, "qpoases", {})
    with silent_stdout():
        _, ok, retried = rti.solve_qp(pair[0])
        assert ok and not retried
        res, ok, retried = rti.solve_qp(pair[1])
        assert ok and retried
        np.testing.assert_allclose(np.array(res["x"]).ravel(), cold(grid_ocp, "highs", pair[1]), atol=1e-7)
        _, ok, retried = rti.solve_qp(pair[0])  # and the solver is not stuck
    assert ok and not retried


def params(r=(0.3, -0.2, 3.0), v=(0.2, 0.0, 0.0), i=(0.0, 0.0, 0.0), a_mt=(0.1, 0.0, 0.0), psi=0.2, h=2.8):
    return np.array([*r, *v, *i, *a_mt, psi, h], dtype=float)


def failing(monkeypatch, plugin):
    """Every QP of ``plugin``'s real-time iterations fails (the fresh solver's retry too)."""
    real = nsolver.RealTimeIteration.solve_qp

    def solve_qp(self, qp):
        res, ok, retried = real(self, qp)
        return (res, False, True) if self._plugin == plugin else (res, ok, retried)

    monkeypatch.setattr(nsolver.RealTimeIteration, "solve_qp", solve_qp)


def test_a_failed_qp_is_solved_by_the_fallback_and_counted(grid_ocp, monkeypatch):
    p = params()
    alone = nsolver.NMPCSolver(grid_ocp, "sqp-rti:piqp", {}, math.inf, 1, 1e-8).step(p)
    failing(monkeypatch, "qpoases")
    s = nsolver.NMPCSolver(grid_ocp, "sqp-rti:qpoases", {}, math.inf, 1, 1e-8, fallback=["sqp-rti:piqp"])
    move = s.step(p)
    assert move.outcome == Outcome.RECOVERED and s.age == 0
    np.testing.assert_allclose(move.u, alone.u, atol=1e-9)


def test_with_every_solver_failing_the_plan_is_used_up_to_its_age_then_the_safe_input(grid_ocp, monkeypatch):
    safe_u = np.array([9.0, 0.01, -0.02])
    s = nsolver.NMPCSolver(grid_ocp, "sqp-rti:qpoases", {}, math.inf, 1, 1e-8, fallback=["sqp-rti:piqp"],
                           max_age=3, safe=lambda p: safe_u)
    p = params()
    assert s.step(p).outcome == Outcome.OK
    plan = s.last_x[:3 * grid_ocp.P].reshape(grid_ocp.P, 3)
    failing(monkeypatch, "qpoases")
    failing(monkeypatch, "piqp")
    for k in (1, 2, 3):
        move = s.step(params(psi=0.2))  # same yaw: the plan's rows are applied unrotated
        assert move.outcome == Outcome.FAILED
        np.testing.assert_array_equal(move.u, inputs_of(plan[k]))
    for _ in range(2):
        move = s.step(p)
        assert move.outcome == Outcome.FAILED_SAFE
        np.testing.assert_array_equal(move.u, safe_u)
    monkeypatch.undo()
    assert s.step(p).outcome == Outcome.OK and s.age == 0
    s.deadline_s = 0.0
    for outcome in (Outcome.LATE,) * 3 + (Outcome.LATE_SAFE,):
        assert s.step(p).outcome == outcome


def short(*overrides):
    return build.load("paper-nominal", ['vehicles=["proposed", "nmpc-fov"]', "duration_s=2.0", *overrides])


def test_the_chain_is_counted_in_the_summary_and_never_stops_the_run(monkeypatch):
    failing(monkeypatch, "qpoases")
    s = summarise(simulate(short(), progress=False))
    jsonschema.validate(json.loads(json.dumps(s)), schema.summary_schema())
    v = s["vehicles"]["nmpc-fov"]
    assert s["complete"] and v["nlp_recovered"] == 20 and v["nlp_failures"] == 0 and v["nlp_safe_inputs"] == 0
    failing(monkeypatch, "piqp")
    s = summarise(simulate(short("nmpc.plan_max_age=5"), progress=False))
    v = s["vehicles"]["nmpc-fov"]
    assert s["complete"] and v["nlp_failures"] == 20 and v["nlp_safe_inputs"] == 15 and v["nlp_recovered"] == 0
    # the linear MPC's move alone (eq. 51) keeps the target on the nominal run
    assert v["fov_retention"] == 1.0
    assert s["vehicles"]["proposed"]["nlp_recovered"] == 0


def test_the_safe_input_is_the_linear_mpcs_first_move():
    sc = build.load("paper-nominal", ['vehicles=["nmpc-fov"]'])
    vehicle = NMPCVehicle(sc, build.translational_mpc(sc))
    p = params(r=(0.2, -0.1, 2.9), v=(0.1, 0.05, -0.02), i=(0.03, -0.01, 0.5), a_mt=(0.2, -0.1, 0.05), psi=0.4)
    a = np.array(acceleration(vehicle.linear_move(p), 0.4, sc.quadrotor.g)).ravel()
    e = [(p[0], p[3], p[6]), (p[1], p[4], p[7]), (p[2] - p[13], p[5], 0.0)]  # Q_z[2] = 0: no altitude integral
    expected = [vehicle.mpc.solve(e[k])[0] + p[9 + k] for k in range(3)]
    np.testing.assert_allclose(a, expected, atol=1e-12)


LIM = InputLimits(3.9, 15.7, 0.4, 0.3)
vectors = st.tuples(st.floats(-40, 40), st.floats(-40, 40), st.floats(-40, 40))


def inside(w, tol=1e-9):
    wx, wy, wz = w
    return (abs(wx) <= math.tan(LIM.theta_max) * wz + tol
            and abs(wy) <= math.tan(LIM.phi_max) * math.hypot(wx, wz) + tol
            and wz >= LIM.f_min - tol and np.linalg.norm(w) <= LIM.f_max + tol)


@settings(max_examples=200)
@given(w=vectors)
def test_clip_lands_in_the_input_set_and_keeps_what_is_inside(w):
    out = LIM.clip(np.array(w))
    assert inside(out)
    if inside(np.array(w), tol=0.0):
        np.testing.assert_allclose(out, w, atol=1e-12)
    if w[2] < 0:  # below free fall: the least thrust, never the most
        assert out[2] == pytest.approx(LIM.f_min)
