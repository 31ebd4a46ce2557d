"""Eq. (54)'s thrust output u_z and the attitude references, through the nonlinear model (eq. 1-3)."""

import math

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from gmt_mpc.control import FeedbackLinearisation
from gmt_mpc.models import quadrotor as qm

accel = st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3))


@st.composite
def vehicles(draw):
    m = draw(st.floats(0.3, 3.0))
    g = draw(st.sampled_from([9.81, 9.80665, 11.0]))
    k1 = m * g / 4 * draw(st.floats(1.5, 4.0))  # enough lift for 1.5-4 times the weight
    return qm.QuadrotorParams(m=m, g=g, k1=k1)


@given(params=vehicles(), a=accel, psi=st.floats(-math.pi, math.pi))
def test_eq54_thrust_at_the_reference_attitude_gives_the_commanded_acceleration(params, a, psi):
    """The u_z of eq. (54), the four motors at u_z / 4 each, the attitude at (phi_r, theta_r, psi): the model's
    translational acceleration is a (eq. 54 is exact once the attitude has reached its reference)."""
    fl = FeedbackLinearisation(params)
    a = np.array(a)
    phi_r, theta_r, u_z = np.array(fl.attitude_reference(a, psi)).ravel()
    assert max(abs(phi_r), abs(theta_r)) < math.pi / 4  # the clip is not reached with these a
    # hand value: k1 u_z / m = |a + g e_z|
    assert u_z == pytest.approx(params.m * math.hypot(a[0], a[1], a[2] + params.g) / params.k1, rel=1e-12)
    v = np.array(fl.motors(np.array([0.0, 0.0, 0.0, u_z]))).ravel()
    np.testing.assert_allclose(v, u_z / 4, rtol=1e-12)  # no moment: equal motors
    x = np.zeros(12)
    x[[qm.PHI, qm.THETA, qm.PSI]] = phi_r, theta_r, psi
    dx = np.array(qm.dynamics(params)(x, v, np.zeros(6))).ravel()
    np.testing.assert_allclose(dx[[qm.DX, qm.DY, qm.DZ]], a, atol=1e-9)


@given(params=vehicles(), a=accel, psi=st.floats(-math.pi, math.pi))
def test_eq54_and_eq38_agree_at_the_reference_attitude(params, a, psi):
    """Eq. (38)'s u_z = m (g + a_z) / (k1 cos(phi) cos(theta)) at (phi_r, theta_r) is eq. (54)'s u_z."""
    fl = FeedbackLinearisation(params)
    phi_r, theta_r, u_z = np.array(fl.attitude_reference(np.array(a), psi)).ravel()
    assert float(fl.thrust(a[2], phi_r, theta_r)) == pytest.approx(u_z, rel=1e-9)


def test_hover_thrust_by_hand():
    p = qm.QuadrotorParams(m=1.3, k1=6.0)
    phi_r, theta_r, u_z = np.array(FeedbackLinearisation(p).attitude_reference(np.zeros(3), 0.7)).ravel()
    assert (phi_r, theta_r) == (0.0, 0.0)
    assert u_z == pytest.approx(1.3 * 9.81 / 6.0, rel=1e-15)  # sum of the motors: m g / k1


@pytest.mark.parametrize("limits", [(math.pi / 4, math.pi / 4), (0.3, 0.5)])
def test_references_are_clipped_at_both_tilt_limits(limits):
    """A large acceleration of either sign along either axis saturates its angle at +-limit, never beyond,
    and leaves the other angle at 0 (psi = 0: a_x tilts theta, a_y tilts phi with the opposite sign)."""
    fl = FeedbackLinearisation(qm.QuadrotorParams(attitude_limits=(*limits, math.pi)))
    lim_phi, lim_theta = limits
    cases = {(50.0, 0.0): (0.0, lim_theta), (-50.0, 0.0): (0.0, -lim_theta),
             (0.0, 50.0): (-lim_phi, 0.0), (0.0, -50.0): (lim_phi, 0.0)}
    for (ax, ay), (phi, theta) in cases.items():
        phi_r, theta_r, _ = np.array(fl.attitude_reference(np.array([ax, ay, 0.0]), 0.0)).ravel()
        assert phi_r == pytest.approx(phi, abs=1e-12) and theta_r == pytest.approx(theta, abs=1e-12)
    # just inside the limit nothing is clipped: tan(theta) = a_x / g
    ax = 0.9 * 9.81 * math.tan(lim_theta)
    _, theta_r, _ = np.array(fl.attitude_reference(np.array([ax, 0.0, 0.0]), 0.0)).ravel()
    assert theta_r == pytest.approx(math.atan(ax / 9.81), rel=1e-12)


@example(ax=1.066357757671799, ay=2.294965609839984, psi=0.27410390540137985)  # sin theta rounds to 1 + 2e-16
@example(ax=1.9262452176420504, ay=0.4743552827598301, psi=1.8122509915502087)  # sin phi rounds to 1 + 2e-16
@given(ax=st.floats(-5, 5).filter(lambda v: abs(v) > 0.1), ay=st.floats(-5, 5).filter(lambda v: abs(v) > 0.1),
       psi=st.floats(-math.pi, math.pi))
def test_free_fall_with_a_lateral_command_gives_finite_clipped_references(ax, ay, psi):
    """a_z = -g: the thrust is all lateral, so the body-x tilt asks for 90 degrees (sin theta = +-1, which
    rounding may put just past 1): theta_r is the limit with the sign of the body-x command, never NaN.
    (Past -1 the clip cannot be seen: asin gives NaN and the outer fmax(NaN, -limit) is -limit, the answer.)"""
    p = qm.QuadrotorParams()
    phi_r, theta_r, u_z = np.array(FeedbackLinearisation(p).attitude_reference(np.array([ax, ay, -p.g]), psi)).ravel()
    body_x = ax * math.cos(psi) + ay * math.sin(psi)
    body_y = ax * math.sin(psi) - ay * math.cos(psi)
    lim = p.attitude_limits[1]
    if abs(body_x) > 1e-6:
        assert theta_r == pytest.approx(math.copysign(lim, body_x), abs=1e-12)
    assert phi_r == pytest.approx(np.clip(math.asin(np.clip(body_y / math.hypot(ax, ay), -1, 1)), -lim, lim),
                                  abs=1e-9)
    assert u_z == pytest.approx(p.m * math.hypot(ax, ay) / p.k1, rel=1e-12)


def test_the_maps_take_their_documented_argument_names():
    """The CasADi Functions can be called by the names their docstrings give (a_eta, rates; a_z, phi, theta;
    a_des, psi; u) and return theirs (u_rot; u_z; ref; v)."""
    fl = FeedbackLinearisation(qm.QuadrotorParams())
    rates = np.array([0.1, -0.2, 0.3])
    by_name = fl.attitude_inputs.call({"a_eta": np.ones(3), "rates": rates})["u_rot"]
    np.testing.assert_array_equal(by_name, fl.attitude_inputs(np.ones(3), rates))
    by_name = fl.thrust.call({"a_z": 0.5, "phi": 0.1, "theta": -0.2})["u_z"]
    np.testing.assert_array_equal(by_name, fl.thrust(0.5, 0.1, -0.2))
    by_name = fl.attitude_reference.call({"a_des": np.array([1.0, -1.0, 0.5]), "psi": 0.4})["ref"]
    np.testing.assert_array_equal(by_name, fl.attitude_reference(np.array([1.0, -1.0, 0.5]), 0.4))
    by_name = fl.motors.call({"u": np.arange(4.0)})["v"]
    np.testing.assert_array_equal(by_name, fl.motors(np.arange(4.0)))
