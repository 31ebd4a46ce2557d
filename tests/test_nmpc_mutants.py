"""Independent checks that kill round five's surviving hand mutants of the NMPC (docs/nmpc.md, "Results
(round six)"): the footprint rows per axis against a hand-integrated prediction with different fields of
view and margins on the two axes, the margins the scenario gives, the shift of the multipliers and slacks by
hand, the yaw of the shifted plan through eq. (6) in the world frame, the deadline's unit and the fallback
after it."""

import math
import time

import casadi as ca
import numpy as np
import pytest

from gmt_mpc import build
from gmt_mpc.nmpc import Outcome
from gmt_mpc.nmpc import solver as nsolver
from gmt_mpc.nmpc.ocp import ROWS, FovOCP, InputLimits, acceleration, inputs_of
from gmt_mpc.nmpc.vehicle import build_ocp

TS, P, G = 0.1, 6, 9.81
LIMITS = InputLimits(3.9, 15.7, 0.4, 0.4)
TAN_X, TAN_Y = math.tan(math.radians(35)), math.tan(math.radians(30))  # a 70 x 60 degree camera
M_X, M_Y = 0.3, 0.55


@pytest.fixture(scope="module")
def problem():
    return FovOCP(TS, P, (30.0, 10.0, 30.0), (30.0, 10.0, 0.0), 1.0, (TAN_X, TAN_Y), (M_X, M_Y), LIMITS, G, 1e4)


def params(r, v=(0.0, 0.0, 0.0), a_mt=(0.0, 0.0, 0.0), psi=0.0, h_pref=2.0):
    return np.array([*r, *v, 0.0, 0.0, 0.0, *a_mt, psi, h_pref], dtype=float)


def test_the_footprint_rows_per_axis_match_a_hand_integrated_prediction(problem):
    """A plan of world accelerations, integrated by hand (zero-order hold: r += Ts v + Ts^2/2 e_a, v += Ts
    e_a) and turned into the yawed camera's axes: each axis's room is its own height times its own
    tan(fov/2) less its own margin (the x and y rows differ in both)."""
    rng = np.random.default_rng(3)
    psi = 0.6
    c, s = math.cos(psi), math.sin(psi)
    r, v, a_mt = np.array([0.4, -0.3, 2.5]), np.array([0.2, 0.1, -0.1]), np.array([0.3, -0.2, 0.1])
    e_world = rng.uniform(-1.0, 1.0, (P, 3))  # relative accelerations, world frame
    w = np.array([[c * a[0] + s * a[1], -s * a[0] + c * a[1], a[2] + G] for a in e_world + a_mt])  # yaw frame
    x = np.concatenate([w.reshape(-1), np.zeros(2 * P)])
    p = params(r, v, a_mt, psi)
    got = np.array(problem.predict(x, p)[1])
    rows = np.array(ca.Function("g", [problem.nlp["x"], problem.nlp["p"]], [problem.nlp["g"]])(x, p))
    rows = rows.reshape(P, ROWS)[:, :4]  # the four footprint rows of each step, <= 0 when inside
    expected = []
    for k in range(P):
        r = r + TS * v + TS**2 / 2 * e_world[k]
        v = v + TS * e_world[k]
        xb, yb = c * r[0] + s * r[1], -s * r[0] + c * r[1]
        expected.append([r[2] * TAN_X - M_X - abs(xb), r[2] * TAN_Y - M_Y - abs(yb)])
    np.testing.assert_allclose(got.T, expected, atol=1e-12)
    # the constraint rows themselves (slacks zero): the larger of each axis's two rows is minus its margin
    np.testing.assert_allclose(np.maximum(rows[:, 0], rows[:, 1]), -np.array(expected)[:, 0], atol=1e-12)
    np.testing.assert_allclose(np.maximum(rows[:, 2], rows[:, 3]), -np.array(expected)[:, 1], atol=1e-12)


def test_the_scenario_gives_each_axis_its_fov_and_margin():
    """camera.fov_deg per axis, the error bounds of guidance.bound_* and nmpc.margin_m (hand values)."""
    sc = build.load("paper-nominal", ['vehicles=["nmpc-fov"]', "camera.fov_deg=[70.0, 60.0]",
                                      "guidance.bound_uav_m=[0.1, 0.2, 0.3]", "guidance.bound_mt_m=[0.05, 0.1, 0.2]",
                                      "nmpc.margin_m=0.07"])
    problem = build_ocp(sc)
    assert problem.tan_half == pytest.approx((TAN_X, TAN_Y), rel=1e-12)
    d_xy, d_z = math.hypot(0.15, 0.3), 0.5
    assert problem.margins == pytest.approx((d_xy + d_z * TAN_X + 0.07, d_xy + d_z * TAN_Y + 0.07), rel=1e-12)


def test_shift_moves_each_block_one_stage_and_repeats_the_last():
    values = np.arange(15.0)  # P = 3: three stages of width 3 (0..8), then three of width 2 (9..14)
    np.testing.assert_array_equal(nsolver._shift(values, 3, (3, 2)),
                                  [3, 4, 5, 6, 7, 8, 6, 7, 8, 11, 12, 13, 14, 13, 14])


class Recording:
    """Wraps a chain's solver: keeps each call's arguments and result."""

    def __init__(self, solver):
        self.solver, self.calls = solver, []

    def __call__(self, **args):
        res = self.solver(**args)
        self.calls.append((args, {k: np.array(v).ravel() for k, v in res.items()}))
        return res

    def stats(self):
        return self.solver.stats()


def test_the_next_solve_starts_from_the_shifted_solution_and_multipliers(problem):
    """After a solve, the next one starts from its plan, slacks, bound and row multipliers each moved one
    stage (the last repeated), computed here by hand from the recorded result; at a state where the
    footprint binds, so that slacks and multipliers are not zero."""
    s = nsolver.NMPCSolver(problem, "sqpmethod:piqp", {}, math.inf, 50, 1e-8)
    rec = Recording(s.chain[0][0])
    s.chain[0] = (rec, True)
    p = params((0.9, -0.5, 0.8), (0.0, 0.3, 0.0), psi=0.0, h_pref=0.5)
    assert s.step(p).outcome == Outcome.OK
    s.step(p)
    (_, res), (args, _) = rec.calls[0], rec.calls[1]
    x, lam_x, lam_g = res["x"], res["lam_x"], res["lam_g"]
    assert np.max(x[3 * P:]) > 1e-3 and np.max(np.abs(lam_g)) > 1.0  # slacks and rows in play
    w, sl = x[:3 * P].reshape(P, 3), x[3 * P:].reshape(P, 2)
    np.testing.assert_array_equal(args["x0"], np.concatenate([w[1:].ravel(), w[-1], sl[1:].ravel(), sl[-1]]))
    lw, ls = lam_x[:3 * P].reshape(P, 3), lam_x[3 * P:].reshape(P, 2)
    np.testing.assert_array_equal(args["lam_x0"], np.concatenate([lw[1:].ravel(), lw[-1], ls[1:].ravel(), ls[-1]]))
    lg = lam_g.reshape(P, ROWS)
    np.testing.assert_array_equal(args["lam_g0"], np.concatenate([lg[1:].ravel(), lg[-1]]))


class Failing:
    """A solver that fails (after ``sleep_s``), counting its calls."""

    def __init__(self, sleep_s=0.0, success=False):
        self.sleep_s, self.success, self.calls = sleep_s, success, 0

    def __call__(self, **args):
        self.calls += 1
        time.sleep(self.sleep_s)
        return {"x": args["x0"], "lam_x": np.zeros_like(args["x0"]), "lam_g": np.zeros(ROWS * P)}

    def stats(self):
        return {"success": self.success, "iter_count": 1}


def test_a_shifted_plan_at_a_new_yaw_keeps_its_world_thrust(problem):
    """The plan is in the yaw frame of the step that solved it; after a failed step at another yaw, the input
    applied gives the same world acceleration (eq. 6 at the new yaw) as the plan's next row did at the old
    one."""
    s = nsolver.NMPCSolver(problem, "sqpmethod:piqp", {}, math.inf, 50, 1e-8)
    p = params((0.4, -0.3, 2.5), (0.3, -0.2, 0.0), a_mt=(0.5, 0.2, 0.0), psi=0.2)
    s.step(p)
    plan = s.last_x[:3 * P].reshape(P, 3)
    s.chain = [(Failing(), True)]
    move = s.step(params((0.4, -0.3, 2.5), psi=1.1))
    assert move.outcome == Outcome.FAILED
    world_then = np.array(acceleration(inputs_of(plan[1]), 0.2, G)).ravel()
    world_now = np.array(acceleration(move.u, 1.1, G)).ravel()
    np.testing.assert_allclose(world_now, world_then, atol=1e-12)


def test_the_deadline_is_in_seconds():
    """A solve well inside the deadline is on time, one past it is late (a solver that sleeps: the deadline
    is compared in the same unit as the clock)."""
    problem = FovOCP(TS, 2, (30.0, 10.0, 30.0), (30.0, 10.0, 0.0), 1.0, (TAN_X, TAN_Y), (M_X, M_Y), LIMITS, G, 1e4)
    s = nsolver.NMPCSolver(problem, "sqpmethod:piqp", {}, 1.0, 10, 1e-8)
    s.chain = [(Failing(sleep_s=0.003, success=True), True)]
    assert s.step(params((0.1, 0.0, 2.0))).outcome == Outcome.OK  # 3 ms of a 1 s deadline
    s.deadline_s = 0.002
    assert s.step(params((0.1, 0.0, 2.0))).outcome == Outcome.LATE  # 3 ms of a 2 ms deadline


def test_no_fallback_is_started_after_the_deadline():
    """The solver fails after the deadline has passed: the fallback is not called, the step is late."""
    problem = FovOCP(TS, 2, (30.0, 10.0, 30.0), (30.0, 10.0, 0.0), 1.0, (TAN_X, TAN_Y), (M_X, M_Y), LIMITS, G, 1e4)
    s = nsolver.NMPCSolver(problem, "sqpmethod:piqp", {}, 0.002, 10, 1e-8)
    slow, fallback = Failing(sleep_s=0.005), Failing(success=True)
    s.chain = [(slow, True), (fallback, True)]
    assert s.step(params((0.1, 0.0, 2.0))).outcome == Outcome.LATE
    assert slow.calls == 1 and fallback.calls == 0
    s.deadline_s = 1.0  # before the deadline, the same failure is recovered by the fallback
    assert s.step(params((0.1, 0.0, 2.0))).outcome == Outcome.RECOVERED and fallback.calls == 1
