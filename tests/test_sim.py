"""The closed loop: the shipped scenarios' claims, the stored reference run, and the inner loop."""

import dataclasses
import math
import time

import numpy as np
import pytest

from gmt_mpc import build, config
from gmt_mpc.metrics import WALL_TIME_FIELDS, summarise
from gmt_mpc.qp import QPStatus, registry
from gmt_mpc.sim import camera, exogenous, loop
from gmt_mpc.sim.loop import GUIDANCE_COLUMNS, simulate
from tests import reference
from tests.conftest import LOW_START

QP_US = GUIDANCE_COLUMNS.index("qp_us")


def summary(name, *overrides):
    result = simulate(config.load(name, list(overrides)), progress=False)
    return result, summarise(result)


def test_paper_nominal_quad1_keeps_the_target():
    result, s = summary("paper-nominal")
    q1 = s["vehicles"]["proposed"]
    assert s["complete"] and s["diverged_at_s"] is None
    assert q1["gamma_min"] > 0  # gamma > 0 at every guidance step
    assert q1["fov_retention"] == 1.0 and q1["first_loss_s"] is None
    assert q1["saturated_steps"] == 0
    assert q1["motor_min"] >= 0.0 and q1["motor_max"] <= 1.0
    assert result.vehicles["proposed"].guidance.shape[0] == 2500


@pytest.mark.parametrize("seed", range(10))
def test_paper_accel_error_quad1_keeps_quad2_loses(seed):
    _, s = summary("paper-accel-error", f"seed={seed}")
    q1, q2 = s["vehicles"]["proposed"], s["vehicles"]["fixed-altitude"]
    assert q1["gamma_min"] > 0 and q1["fov_retention"] == 1.0
    assert q2["lambda_min"] < 0 and q2["fov_retention"] < 1.0
    assert q1["saturated_steps"] == 0 and q2["saturated_steps"] == 0


def test_terrain_quad1_keeps_the_target():
    _, s = summary("terrain")
    assert s["vehicles"]["proposed"]["fov_retention"] == 1.0


def test_paper_literal_diverges_and_keeps_partial_results():
    result, s = summary("paper-literal")
    assert s["diverged_at_s"] is not None and not s["complete"]
    assert s["simulated_s"] == pytest.approx(s["diverged_at_s"])
    assert result.steps == round(s["diverged_at_s"] * 100)
    for log in result.vehicles.values():
        assert log.control.shape[0] == result.steps


def test_reproducible_and_seeded():
    a, sa = summary("paper-nominal", "duration_s=20")
    b, sb = summary("paper-nominal", "duration_s=20")
    for key in WALL_TIME_FIELDS:
        sa.pop(key), sb.pop(key)
    for s in (sa, sb):
        for v in s["vehicles"].values():
            v.pop("qp_solve_us")
    assert sa == sb
    for name in a.vehicles:
        np.testing.assert_array_equal(a.vehicles[name].control, b.vehicles[name].control)
        ga, gb = a.vehicles[name].guidance, b.vehicles[name].guidance
        np.testing.assert_array_equal(np.delete(ga, QP_US, 1), np.delete(gb, QP_US, 1))
    c, _ = summary("paper-nominal", "duration_s=20", "seed=1")
    assert not np.array_equal(a.exo.uav_error, c.exo.uav_error)


def test_stored_reference_run():
    """An accidental change to the dynamics, guidance or control shows here (to 1e-9)."""
    stored = np.load(reference.PATH)
    now = reference.arrays(reference.run())
    assert set(stored.files) == set(now)
    for key in stored.files:
        a, b = stored[key], now[key][:, : stored[key].shape[1]]  # columns added since are appended
        if key.endswith(".guidance"):
            a, b = np.delete(a, QP_US, 1), np.delete(b, QP_US, 1)
        np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-9, err_msg=key)
    assert stored["proposed.guidance"][:, GUIDANCE_COLUMNS.index("fallback")].sum() > 0


def test_vehicles_share_exogenous_sequences_and_differ_only_in_altitude_law():
    result, s = summary("paper-nominal", "duration_s=30")
    g1 = result.vehicles["proposed"].guidance
    g2 = result.vehicles["fixed-altitude"].guidance
    np.testing.assert_array_equal(g1[:, GUIDANCE_COLUMNS.index("z_0")], g2[:, GUIDANCE_COLUMNS.index("z_0")])
    assert np.all(g1[:, GUIDANCE_COLUMNS.index("z_r_law")] >= g1[:, GUIDANCE_COLUMNS.index("z_0")])
    assert s["vehicles"]["proposed"]["z_max"] > s["vehicles"]["fixed-altitude"]["z_max"]


@pytest.mark.parametrize("name", ["paper-nominal", "paper-accel-error"])
def test_inner_loop_graph_equals_the_step_by_step_reference(name):
    """One inner-loop call per period == attitude_step, clip, RK4 and footprint called step by step."""
    sc = config.load(name, ["duration_s=6", *LOW_START, "rotational.alpha=0.5"])
    a = simulate(sc, progress=False, engine="python")
    b = simulate(sc, progress=False, engine="stepwise")
    assert a.steps == b.steps == 600
    for v in a.vehicles:
        np.testing.assert_allclose(a.vehicles[v].control, b.vehicles[v].control, rtol=1e-10, atol=1e-11)
        ga, gb = (np.delete(r.vehicles[v].guidance, QP_US, 1) for r in (a, b))
        np.testing.assert_allclose(ga, gb, rtol=1e-10, atol=1e-11)


def test_camera_footprint_by_hand():
    f = camera.footprint(config.Camera(fov_deg=(60.0, 90.0)))
    x = np.zeros(12)
    x[0] = 3.0  # 3 m above flat ground: half-sides 3 tan 30 = 1.732 (body x), 3 tan 45 = 3 (body y)
    def view(tp, psi=0.0):
        x[10] = psi
        return np.array(f(x, tp)).ravel()
    assert view([1.7, 0.0, 0.0])[0] == 1 and view([1.75, 0.0, 0.0])[0] == 0
    assert view([0.0, 2.9, 0.0])[0] == 1 and view([0.0, 3.1, 0.0])[0] == 0
    assert view([1.0, 0.0, 0.0])[1] == pytest.approx(1.0 / (3 * math.tan(math.radians(30))))
    # yawed by 90 degrees the long side is along earth x
    assert view([2.9, 0.0, 0.0], psi=math.pi / 2)[0] == 1
    assert view([0.0, 0.0, 3.5])[0] == 0  # target above the camera


def test_exogenous_sequences():
    sc = config.load("paper-nominal", ["duration_s=10"])
    ex = exogenous.generate(sc)
    assert ex.w.shape == (1000, 6) and ex.uav_error.shape == (100, 3)
    assert np.all(np.abs(ex.uav_error) <= np.array(sc.sensors.uav_error_m))
    assert np.all(np.abs(ex.mt_error) <= np.array(sc.sensors.mt_error_m))
    # target: 0.4 m/s^2 for 5 s, then cruise at 2 m/s: x(10) = 5 + 10 = 15 m
    assert ex.target[-1, 2] == pytest.approx(15.0)
    assert ex.target[-1, 3] == pytest.approx(2.0)
    late = config.load("paper-nominal", ["duration_s=80"])
    w = exogenous.generate(late).w
    t = np.arange(8000) * 0.01
    np.testing.assert_allclose(w[:, 1], 2.0 * (t >= 70) * np.cos(t))  # w_x = 2 u(t - 70) cos t
    np.testing.assert_allclose(w[:, 0], 1.0 * (t >= 40) * np.sin(t))  # w_z = u(t - 40) sin t
    bias = exogenous.generate(config.load("paper-nominal", ["duration_s=2", "sensors.mode=bias"]))
    assert np.all(bias.uav_error == bias.uav_error[0])


class _Fault:
    """A backend that raises, returns garbage, or is too slow, to check the closed loop's fallback."""

    def __init__(self, qp, settings, kind):
        from gmt_mpc.qp import ExactSolver

        self.name, self.kind, self.exact, self.build_s = f"fault-{kind}", kind, ExactSolver(qp), 0.0

    def solve(self, x):
        if self.kind == "raise":
            raise RuntimeError("backend crashed")
        good = self.exact.solve(x)
        if self.kind == "garbage":  # says "optimal", but u breaks the KKT conditions
            return dataclasses.replace(good, u=good.u + 5.0)
        if self.kind == "short":  # says "optimal", but u is one input short
            return dataclasses.replace(good, u=good.u[:-1])
        time.sleep(0.12)  # longer than the 0.1 s guidance period
        return good

    solve_u = solve


@pytest.mark.parametrize(("kind", "counter"), [("raise", "qp_backend_errors"), ("garbage", "qp_invalid"),
                                                ("short", "qp_invalid"), ("late", "qp_deadline_misses")])
def test_a_faulty_backend_falls_back_to_exact_and_is_counted(monkeypatch, kind, counter):
    monkeypatch.setitem(registry._CUSTOM, "faulty", lambda qp, settings: _Fault(qp, settings, kind))
    _, s = summary("paper-nominal", *reference.OVERRIDES, "translational.qp_solver=faulty")
    _, ok = summary("paper-nominal", *reference.OVERRIDES)
    q1, q1_ok = s["vehicles"]["proposed"], ok["vehicles"]["proposed"]
    assert q1["fallback_count"] == q1_ok["fallback_count"] > 0
    assert q1[counter] == q1["fallback_count"] == q1["qp_failures"]
    assert q1["gamma_min"] == q1_ok["gamma_min"]  # the exact solver took over


def test_dataframe_accessors_name_the_columns():
    res, _ = summary("paper-nominal", "duration_s=2")
    g = res.guidance_frame("proposed")
    c = res.control_frame("fixed-altitude")
    assert list(g.columns) == list(GUIDANCE_COLUMNS) and len(g) == 20
    assert c.columns[:4].tolist() == ["t", "z", "dz", "x"] and len(c) == 200
    np.testing.assert_array_equal(c["z"].to_numpy(), res.vehicles["fixed-altitude"].control[:, 0])
    np.testing.assert_array_equal(c["t"].to_numpy(), res.t)


def test_constrained_scenario_binds_and_quad1_keeps_the_target():
    """The bundled scenario where eq. (50)'s bounds bind (seed 0): the altitude QP runs on >= 5 % of the
    guidance steps, its input bounds hold, Quad1 keeps the target without motor saturation, Quad2 does not."""
    result, s = summary("constrained")
    q1, q2 = s["vehicles"]["proposed"], s["vehicles"]["fixed-altitude"]
    steps = result.vehicles["proposed"].guidance.shape[0]
    assert q1["fallback_count"] >= 0.05 * steps and q1["qp_softened"] > 0 and q1["qp_failures"] == 0
    assert q1["fov_retention"] == 1.0 and q1["saturated_steps"] == 0
    assert q2["fov_retention"] < 1.0
    log = result.vehicles["proposed"]
    # the summary's QP counts, against the raw log and the simulator's own record of QP parameters
    for axis, column in (("z", "qp_status"), ("x", "qp_status_x"), ("y", "qp_status_y")):
        codes = log.guidance_column(column)
        assert q1["qp_calls"][axis] == int(np.sum(codes != QPStatus.NONE.code))
        assert q1["qp_outcomes"][axis]["softened"] == int(np.sum(codes == QPStatus.SOFTENED.code))
    assert q1["qp_calls"]["z"] == q1["fallback_count"] == len(result.qp_calls["proposed"])
    assert q1["qp_calls"]["x"] != q1["qp_calls"]["z"]
    assert q1["qp_softened"] == q1["qp_outcomes"]["z"]["softened"]
    assert q1["qp_outcomes"]["z"]["optimal"] + q1["qp_softened"] + q1["qp_failures"] == q1["fallback_count"]
    q, tr = result.scenario.quadrotor, result.scenario.translational
    a_x, a_y, a_z = (log.guidance_column(c) for c in ("a_x", "a_y", "a_z"))
    # x-y: the tilt authority g tan(limit) (eq. 54 at a_z = 0), by hand from the scenario
    assert np.max(np.abs(a_x)) <= q.g * np.tan(q.attitude_limits[1]) * (1 + 1e-9)
    assert np.max(np.abs(a_y)) <= q.g * np.tan(q.attitude_limits[0]) * (1 + 1e-9)
    # altitude: the thrust magnitude |a + g e_z| of eq. (54) inside the collective range of 4 k1 / m
    thrust = np.sqrt(a_x**2 + a_y**2 + (q.g + a_z) ** 2)
    full = 4 * q.k1 / q.m
    assert np.max(thrust) <= tr.collective_range[1] * full * (1 + 1e-9)
    assert np.min(thrust) >= tr.collective_range[0] * full * (1 - 1e-9)


def test_paper_accel_error_with_input_bounds():
    """docs/paper-notes.md, "Input bounds": with the bounds on (seed 0) Quad1 still keeps the target and
    Quad2 still loses it, but only briefly; the altitude QP is softened (the climb needs more thrust)."""
    _, s = summary("paper-accel-error", "translational.input_bounds=true")
    q1, q2 = s["vehicles"]["proposed"], s["vehicles"]["fixed-altitude"]
    assert q1["fov_retention"] == 1.0 and 0.98 < q2["fov_retention"] < 1.0
    assert q1["gamma_min"] < 0 and q1["qp_softened"] > 0 and q1["qp_failures"] == 0


def test_steep_hills_diverge_without_input_bounds_and_not_with_them():
    """4 m hills at 30 m under the paper-accel-error burst: the unbounded QP saturates the motors and Quad1
    diverges; with eq. (50)'s bounds neither diverges and Quad1 keeps the target better than Quad2."""
    hills = ("terrain.kind=hills", "terrain.amplitude_m=4.0", "terrain.wavelength_m=30.0")
    _, off = summary("paper-accel-error", *hills)
    assert off["diverged_at_s"] is not None and off["diverged_vehicle"] == "proposed"
    _, on = summary("paper-accel-error", *hills, "translational.input_bounds=true")
    q1, q2 = on["vehicles"]["proposed"], on["vehicles"]["fixed-altitude"]
    assert on["diverged_at_s"] is None and q1["fov_retention"] > q2["fov_retention"]
    assert q1["saturated_steps"] <= 0.01 * on["simulated_s"] * 100


def test_anti_windup_integrates_a_command_exactly_at_the_tilt_limit():
    """The lift floor puts a saturated x command exactly at tan(theta_max) (g + a_z): that is not beyond the
    limit, so the axis integrates (docs/paper-notes.md, "Anti-windup at the limit")."""
    sc = build.load("constrained")
    mpc = build.translational_mpc(sc)
    guid = loop.VehicleGuidance(sc, True, mpc)
    guid.thrust_min = 0.0
    guid.z_loop.first_move = lambda xz: (float(xz[4]), QPStatus.OPTIMAL, 0.0, 0.0)  # a_z on the lift floor
    x = np.zeros(12)
    x[0], x[2] = 5.0, 3.0  # z = 5 m, x - x_mt = 3 m
    target = np.zeros(6)
    row = np.zeros(len(GUIDANCE_COLUMNS))
    a_x, _, a_z = guid.step(0.0, x, target, np.array([50.0, 0.0, 0.0]), np.zeros(3), np.zeros(3), np.zeros(3), row)
    assert abs(a_x) == pytest.approx(guid.tan_theta * (guid.g + a_z), rel=1e-12)  # at the limit
    assert guid.ix == pytest.approx(guid.Ts * 3.0)  # and integrated
