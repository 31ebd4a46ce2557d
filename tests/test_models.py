"""The quadrotor (eq. 1-7) and target (eq. 8) models."""

import math

import casadi as ca
import numpy as np
import pytest
import scipy.integrate
from hypothesis import given
from hypothesis import strategies as st

import gmt_mpc as g
from gmt_mpc import build, config
from gmt_mpc.models import quadrotor as qm
from gmt_mpc.models.target import TargetModel, Terrain
from gmt_mpc.sim import exogenous

P = qm.QuadrotorParams()


def test_default_parameters_and_hover():
    assert (P.Ixx, P.Iyy, P.Izz, P.l) == (0.0069, 0.0069, 0.0137, 0.27)
    assert P.k1 == pytest.approx(P.m * P.g / 2)
    assert P.hover_voltage == pytest.approx(0.5)
    dx = np.array(qm.dynamics(P)(np.zeros(12), np.full(4, 0.5), np.zeros(6))).ravel()
    np.testing.assert_allclose(dx, 0.0, atol=1e-15)
    assert P.attitude_limits == pytest.approx((np.pi / 4, np.pi / 4, np.pi))


def test_mixing_matrix_and_inverse():
    np.testing.assert_array_equal(qm.MIXING, [[-1, 0, 1, 0], [0, -1, 0, 1], [-1, 1, -1, 1], [1, 1, 1, 1]])
    np.testing.assert_allclose(qm.MIXING @ qm.MIXING_INV, np.eye(4), atol=1e-15)


def test_single_motor_moments_by_hand():
    """Motor 3 alone: roll acceleration b1 k1 v3, yaw -b3 k1 v3, thrust k1 v3 / m."""
    v = np.array([0.0, 0.0, 0.3, 0.0])
    dx = np.array(qm.dynamics(P)(np.zeros(12), v, np.zeros(6))).ravel()
    k1 = P.k1
    assert dx[qm.DPHI] == pytest.approx(P.l / P.Ixx * k1 * 0.3)
    assert dx[qm.DPSI] == pytest.approx(-P.c_yaw / P.Izz * k1 * 0.3)
    assert dx[qm.DZ] == pytest.approx(-P.g + k1 * 0.3 / P.m)
    assert dx[qm.DTHETA] == 0.0


def test_disturbances_enter_as_accelerations():
    w = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    dx = np.array(qm.dynamics(P)(np.zeros(12), np.full(4, 0.5), w)).ravel()
    np.testing.assert_allclose(dx[[qm.DZ, qm.DX, qm.DY, qm.DPHI, qm.DTHETA, qm.DPSI]], w, atol=1e-15)


def test_rk4_matches_scipy_integration():
    f = qm.dynamics(P)
    step = qm.rk4_step(P, 0.01)
    x = np.zeros(12)
    x[[qm.PHI, qm.THETA, qm.DPSI, qm.DX]] = [0.1, -0.05, 0.3, 1.0]
    v = np.array([0.52, 0.49, 0.5, 0.51])
    w = np.array([0.1, -0.1, 0.0, 0.2, 0.0, -0.1])
    xk = x.copy()
    for _ in range(50):
        xk = np.array(step(xk, v, w)).ravel()
    ref = scipy.integrate.solve_ivp(lambda t, y: np.array(f(y, v, w)).ravel(), (0, 0.5), x,
                                    rtol=1e-12, atol=1e-12).y[:, -1]
    np.testing.assert_allclose(xk, ref, atol=1e-8)


def test_duty_cycle_eq4():
    np.testing.assert_allclose(qm.duty_cycle([0.0, 0.5, 1.0, 0.25], P), [0.05, 0.075, 0.1, 0.0625])


@pytest.mark.parametrize(("kwargs", "match"), [({"m": 0.0}, "m"), ({"k1": 1.0}, "k1"), ({"Ixx": -1}, "Ixx"),
                                                ({"attitude_limits": (1.0, 1.0)}, "attitude_limits")])
def test_bad_quadrotor_params(kwargs, match):
    with pytest.raises(g.ParameterError, match=match) as exc:
        qm.QuadrotorParams(**kwargs)
    assert exc.value.field == match  # a loader names the field by its own key (quadrotor.m)


@given(s=st.tuples(st.floats(-50, 50), st.floats(-5, 5), st.floats(-50, 50), st.floats(-5, 5)),
       a=st.tuples(st.floats(-2, 2), st.floats(-2, 2)))
def test_target_on_hills_matches_analytic_derivatives(s, a):
    A, L = 1.5, 40.0
    t = TargetModel(Terrain.hills(A, L))
    xi, az = t.full_state(np.array(s), np.array(a))
    xi = np.array(xi).ravel()
    x, vx, y, vy = s
    k, ky = 2 * np.pi / L, 2 * np.pi / (1.3 * L)
    h = A * np.sin(k * x) * np.cos(ky * y)
    hx, hy = A * k * np.cos(k * x) * np.cos(ky * y), -A * ky * np.sin(k * x) * np.sin(ky * y)
    hxx, hyy = -k * k * h, -ky * ky * h
    hxy = -A * k * ky * np.cos(k * x) * np.sin(ky * y)
    assert xi[0] == pytest.approx(h, abs=1e-12)
    assert xi[1] == pytest.approx(hx * vx + hy * vy, abs=1e-12)
    np.testing.assert_allclose(xi[2:], s, atol=0)
    ref = hxx * vx * vx + 2 * hxy * vx * vy + hyy * vy * vy + hx * a[0] + hy * a[1]
    assert float(az) == pytest.approx(ref, abs=1e-10)


def test_flat_and_custom_terrain():
    t = TargetModel()
    xi, az = t.full_state([1.0, 2.0, 3.0, 4.0], [0.5, 0.5])
    assert float(az) == 0.0 and float(xi[0]) == 0.0
    ramp = Terrain(lambda x, y: 0.1 * x + 0.0 * y, name="ramp")
    xi, az = TargetModel(ramp).full_state([10.0, 2.0, 0.0, 0.0], [0.5, 0.0])
    assert float(xi[0]) == pytest.approx(1.0) and float(xi[1]) == pytest.approx(0.2)
    assert float(az) == pytest.approx(0.05)
    assert ramp(10.0, 0.0) == pytest.approx(1.0)


def test_bad_terrain():
    with pytest.raises(g.ParameterTypeError, match="CasADi"):
        Terrain(lambda x, y: "hill" + x, name="broken")
    with pytest.raises(g.ParameterError, match="not finite"):
        Terrain(lambda x, y: math.sin(x) + y, name="math-module")
    with pytest.raises(g.ParameterError, match="scalar"):
        Terrain(lambda x, y: ca.vertcat(x, y), name="vector")


@pytest.mark.parametrize("ground", ["kind=flat", "kind=hills"])
def test_simulated_target_is_the_exact_double_integrator(ground):
    """exogenous.generate's target against eq. (8) solved by hand for two constant-acceleration pieces."""
    sc = config.load("paper-nominal", [
        "duration_s=3", "target.position_m=[1.0,-2.0]", "target.velocity_mps=[0.5,1.0]",
        "target.segments=[{start_s=0.0,accel_mps2=[0.4,-0.2]},{start_s=1.5,accel_mps2=[-0.3,0.6]}]",
        f"terrain.{ground}", "terrain.height_m=1.5"])
    exo = exogenous.generate(sc)
    t = exo.t
    first, tau = t <= 1.5 + 1e-9, t - 1.5
    # 0 <= t <= 1.5 s: p = p0 + v0 t + a t^2 / 2 with a = (0.4, -0.2); at 1.5 s p = (2.2, -0.725), v = (1.1, 0.7)
    # then a = (-0.3, 0.6) from there
    x = np.where(first, 1.0 + 0.5 * t + 0.2 * t**2, 2.2 + 1.1 * tau - 0.15 * tau**2)
    dx = np.where(first, 0.5 + 0.4 * t, 1.1 - 0.3 * tau)
    y = np.where(first, -2.0 + t - 0.1 * t**2, -0.725 + 0.7 * tau + 0.3 * tau**2)
    dy = np.where(first, 1.0 - 0.2 * t, 0.7 + 0.6 * tau)
    np.testing.assert_allclose(exo.target[:, 2:], np.column_stack([x, dx, y, dy]), rtol=0, atol=1e-9)
    np.testing.assert_allclose(exo.target[-1, 2:], [3.5125, 0.65, 1.0, 1.6], rtol=0, atol=1e-9)  # t = 3 s
    accel = np.where(t[:, None] < 1.5 - 1e-9, [0.4, -0.2], [-0.3, 0.6])  # a segment's accel from start_s on
    np.testing.assert_allclose(exo.target_accel[:, :2], accel)
    ground_height = build.terrain(sc)
    heights = [ground_height(a, b) for a, b in zip(x[::50], y[::50], strict=True)]
    np.testing.assert_allclose(exo.target[::50, 0], heights)  # z_mt = h(x, y)
    if ground == "kind=flat":
        np.testing.assert_allclose(exo.target[:, 0], 1.5)
        np.testing.assert_allclose(exo.target[:, 1], 0.0)
        np.testing.assert_allclose(exo.target_accel[:, 2], 0.0)
