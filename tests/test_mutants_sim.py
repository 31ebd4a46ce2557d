"""sim/'s behaviours that its mutation run (tools/mutation.py sim) found untested: the plant's RK4 substeps in
both inner-loop engines, the thinned log's row map, the frames' default vehicle, the python engine's record
of QP calls and the divergence test by hand."""

import numpy as np
import pytest

from gmt_mpc import config
from gmt_mpc.errors import ParameterError
from gmt_mpc.models.quadrotor import PHI, THETA, X, Y, Z
from gmt_mpc.sim.loop import simulate
from gmt_mpc.sim.record import CONTROL_COLUMNS, GUIDANCE_COLUMNS
from gmt_mpc.sim.vehicle import DIVERGED_RANGE, DIVERGED_TILT, diverged
from tests.conftest import LOW_START
from tests.test_sim_guidance_law import OVERRIDES

QP_US = GUIDANCE_COLUMNS.index("qp_us")  # a wall time


def run(*overrides, **kwargs):
    return simulate(config.load("paper-nominal", ["duration_s=1", *LOW_START, *overrides]), progress=False, **kwargs)


def test_plant_substeps_split_the_control_period_in_both_inner_engines():
    # two RK4 steps of h/2 per control period: the graph (python engine) and the step-by-step reference agree,
    # and differ from one step of h (by RK4's local error, far above rounding) but not by much
    a = run("rates.plant_substeps=2", engine="python")
    b = run("rates.plant_substeps=2", engine="stepwise")
    one = run(engine="python")
    for v in a.vehicles:
        np.testing.assert_allclose(a.vehicles[v].control, b.vehicles[v].control, rtol=1e-10, atol=1e-11)
        ga, gb = (np.delete(r.vehicles[v].guidance, QP_US, 1) for r in (a, b))
        np.testing.assert_allclose(ga, gb, rtol=1e-10, atol=1e-11)
        diff = np.abs(a.vehicles[v].control - one.vehicles[v].control).max()
        assert 1e-12 < diff < 1e-3, diff


def test_thinned_log_maps_steps_to_rows_and_refuses_steps_it_did_not_keep():
    res = run(engine="python", log_rate_hz=5.0)  # every 20th control step of 100 Hz
    assert res.log_stride == 20
    np.testing.assert_array_equal(res.logged([0, 20, 60]), [0, 1, 3])
    rows = res.logged(np.array([0.0, 40.0]))  # step numbers computed as floats index as integers
    assert rows.dtype.kind == "i" and rows.tolist() == [0, 2]
    with pytest.raises(ParameterError, match=r"^log_rate_hz: the control-rate log keeps every 20th step, not every "
                                             r"guidance step; choose a log rate that is a multiple of "
                                             r"rates\.guidance_hz$"):
        res.logged([0, 10])


def test_frames_default_to_the_proposed_vehicle():
    res = run(engine="python")
    np.testing.assert_array_equal(res.guidance_frame().to_numpy(), res.vehicles["proposed"].guidance)
    control = res.control_frame()
    assert list(control.columns) == ["t", *CONTROL_COLUMNS]
    np.testing.assert_array_equal(control.to_numpy()[:, 1:], res.vehicles["proposed"].control)
    assert not np.array_equal(res.vehicles["proposed"].guidance, res.vehicles["fixed-altitude"].guidance)


def test_python_engine_records_each_altitude_qp_call_and_only_those():
    # the compiled engine keeps its own record (tests/test_sim_guidance_law.py); the python engine's comes from
    # VehicleGuidance.solve: one row per guidance step whose altitude loop called the QP, none for x-y
    res = simulate(config.load("paper-accel-error", [*OVERRIDES, "duration_s=3"]), progress=False, engine="python")
    for v, log in res.vehicles.items():
        fallback = log.guidance_column("fallback") > 0.5
        calls = res.qp_calls[v]
        assert 3 <= calls.shape[0] == fallback.sum() < fallback.size
        np.testing.assert_array_equal(calls[:, 0], log.guidance_column("e_z")[fallback])
        np.testing.assert_array_equal(calls[:, 1], log.guidance_column("de_z")[fallback])


@pytest.mark.parametrize(("axis", "name"), [(0, "x"), (1, "y"), (2, "z")])
def test_divergence_is_the_distance_from_the_target_on_each_axis(axis, name):
    # a target far from the origin, so that the distance and the sum of positions differ
    target = [5e3, -4e3, 3e3]
    index = (X, Y, Z)[axis]
    x = [0.0] * 12
    x[X], x[Y], x[Z] = target
    assert diverged(x, *target) == 0.0
    x[index] = target[axis] + DIVERGED_RANGE  # exactly at the range: still calm
    assert diverged(x, *target) == 0.0, name
    x[index] = target[axis] + DIVERGED_RANGE * 1.001
    assert diverged(x, *target) == 1.0, name
    x[index] = target[axis] - DIVERGED_RANGE * 1.001
    assert diverged(x, *target) == 1.0, name


def test_divergence_by_tilt_and_by_non_finite_state():
    for index in (PHI, THETA):
        for angle, flipped in ((DIVERGED_TILT, 0.0), (-DIVERGED_TILT, 0.0), (DIVERGED_TILT + 1e-9, 1.0),
                               (-DIVERGED_TILT - 1e-9, 1.0)):
            x = [0.0] * 12
            x[index] = angle
            assert diverged(x, 0.0, 0.0, 0.0) == flipped, (index, angle)
    x = [0.0] * 12
    x[5] = float("nan")
    assert diverged(x, 0.0, 0.0, 0.0) == 1.0


@pytest.mark.parametrize("engine", ["python", "compiled"])
def test_the_acceleration_estimate_error_adds_to_the_feedforward(engine):
    # eq. (52)-(53): a_x = (a_mt,x + da_x) + u_x, likewise y. At the first guidance step nothing else depends on
    # da (the state, the errors, the integrals are those of the start), so a run with the paper's bias and one
    # without it differ there in a_x, a_y by the bias (-0.5, -0.4) exactly
    logs = {mode: simulate(config.load("paper-accel-error", ["duration_s=0.2", f"sensors.accel_error_mode={mode}"]),
                           progress=False, engine=engine).vehicles for mode in ("bias", "none")}
    for vehicle, log in logs["bias"].items():
        plain = logs["none"][vehicle]
        assert log.guidance_column("e_x")[0] == plain.guidance_column("e_x")[0]
        assert log.guidance_column("a_x")[0] - plain.guidance_column("a_x")[0] == pytest.approx(-0.5, abs=1e-12)
        assert log.guidance_column("a_y")[0] - plain.guidance_column("a_y")[0] == pytest.approx(-0.4, abs=1e-12)


def test_each_vehicle_kind_gets_its_guidance():
    # the Python engines' vehicles: eq. (20) ("proposed"), eq. (29) ("fixed-altitude"), the NMPC ("nmpc-fov")
    from gmt_mpc.nmpc.vehicle import NMPCVehicle
    from gmt_mpc.sim.loop import make_vehicle, translational_mpc
    from gmt_mpc.sim.vehicle import VehicleGuidance

    scenario = config.load("paper-nominal", ['vehicles=["proposed", "fixed-altitude", "nmpc-fov"]'])
    mpc = translational_mpc(scenario)
    kinds = {kind: make_vehicle(scenario, kind, mpc) for kind in scenario.vehicles}
    assert type(kinds["nmpc-fov"]) is NMPCVehicle
    assert type(kinds["proposed"]) is VehicleGuidance and type(kinds["fixed-altitude"]) is VehicleGuidance
    assert kinds["proposed"].adjust != kinds["fixed-altitude"].adjust


def test_anti_windup_holds_the_integral_of_a_command_beyond_the_tilt_limit():
    # As tests/test_sim.py's test at the limit, but with less lift: the z loop's move 1/3 of the floor's lift
    # below the floor, so that g + a_z is 2/3 of it and the same x command asks for 1.5 times the tilt limit:
    # that axis must not integrate (the anti-windup rule, docs/paper-notes.md)
    from gmt_mpc import build
    from gmt_mpc.qp import QPStatus
    from gmt_mpc.sim.vehicle import VehicleGuidance

    scenario = build.load("constrained")
    mpc = build.translational_mpc(scenario)

    def step(drop):
        guid = VehicleGuidance(scenario, True, mpc)
        guid.thrust_min = 0.0
        guid.z_loop.first_move = lambda xz: (float(xz[4]) - drop, QPStatus.OPTIMAL, 0.0, 0.0)
        x = np.zeros(12)
        x[0], x[2] = 5.0, 3.0  # z = 5 m, x - x_mt = 3 m
        a_x, _, a_z = guid.step(0.0, x, np.zeros(6), np.array([50.0, 0.0, 0.0]), np.zeros(3), np.zeros(3),
                                np.zeros(3), np.zeros(len(GUIDANCE_COLUMNS)))
        return guid, a_x, a_z

    guid, a_x, a_z = step(0.0)
    assert guid.ix == pytest.approx(guid.Ts * 3.0)  # at the limit: integrated
    floor = guid.g + a_z
    guid, a_x_low, a_z_low = step(floor / 3)
    assert a_x_low == a_x and guid.g + a_z_low == pytest.approx(2 / 3 * floor, rel=1e-12)
    assert abs(a_x_low) == pytest.approx(1.5 * guid.tan_theta * (guid.g + a_z_low), rel=1e-12)
    assert guid.ix == 0.0  # beyond it: held


@pytest.mark.parametrize("limits", [(2.6, 0.3), (0.3, 2.6), (3.0, 3.1)])
def test_tilt_limits_beyond_1_5_rad_are_clipped_to_1_5_for_the_lateral_bounds(limits):
    """The configuration allows any tilt limit > 0; the lateral acceleration bound
    ``tilt_fraction * g * tan(min(limit, 1.5))`` is positive and finite for any of them (tan of a limit
    past pi/2 would be negative): by hand from tan(1.5) and tan(0.3)."""
    import math

    from gmt_mpc import build
    from gmt_mpc.sim.vehicle import VehicleGuidance

    phi, theta = limits
    scenario = build.load("constrained", [f"quadrotor.attitude_limits=[{phi}, {theta}, 3.14]"])
    guid = VehicleGuidance(scenario, True, build.translational_mpc(scenario))
    frac, grav = scenario.translational.tilt_fraction, scenario.quadrotor.g
    assert guid.a_y_max == pytest.approx(frac * grav * math.tan(min(phi, 1.5)), rel=1e-12) and guid.a_y_max > 0
    assert guid.a_x_max == pytest.approx(frac * grav * math.tan(min(theta, 1.5)), rel=1e-12) and guid.a_x_max > 0
