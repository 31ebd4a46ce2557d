"""Feedback linearisation (eq. 37, 38, 54) through the nonlinear model, and the attitude loop (eq. 55)."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import gmt_mpc as g
from gmt_mpc.control import FeedbackLinearisation, attitude_step
from gmt_mpc.models import quadrotor as qm

P = qm.QuadrotorParams()
F = qm.dynamics(P)


@given(a=st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3)), psi=st.floats(-np.pi, np.pi))
def test_translational_feedback_linearisation(a, psi):
    """eq. (54) references + eq. (38) thrust, then the model: the commanded accelerations, to 1e-9."""
    FL = FeedbackLinearisation(P)  # built in the test, so that a mutation run sees its construction
    a = np.array(a)
    phi_r, theta_r, _ = np.array(FL.attitude_reference(a, psi)).ravel()
    assert max(abs(phi_r), abs(theta_r)) < np.pi / 4  # away from the tilt limits
    u_z = float(FL.thrust(a[2], phi_r, theta_r))
    v = np.array(FL.motors(np.array([0.0, 0.0, 0.0, u_z]))).ravel()
    x = np.zeros(12)
    x[[qm.PHI, qm.THETA, qm.PSI]] = phi_r, theta_r, psi
    dx = np.array(F(x, v, np.zeros(6))).ravel()
    np.testing.assert_allclose(dx[[qm.DX, qm.DY, qm.DZ]], a, atol=1e-9)


@given(a_eta=st.tuples(*[st.floats(-20, 20)] * 3), rates=st.tuples(*[st.floats(-3, 3)] * 3),
       a_z=st.floats(-2, 2), att=st.tuples(st.floats(-0.7, 0.7), st.floats(-0.7, 0.7)))
def test_rotational_feedback_linearisation(a_eta, rates, a_z, att):
    """eq. (37) with the mixing inverse, then the model: the commanded angular accelerations, to 1e-9."""
    FL = FeedbackLinearisation(P)
    u_rot = np.array(FL.attitude_inputs(np.array(a_eta), np.array(rates))).ravel()
    u_z = float(FL.thrust(a_z, att[0], att[1]))
    v = np.array(FL.motors(np.append(u_rot, u_z))).ravel()
    x = np.zeros(12)
    x[[qm.PHI, qm.THETA]] = att
    x[[qm.DPHI, qm.DTHETA, qm.DPSI]] = rates
    dx = np.array(F(x, v, np.zeros(6))).ravel()
    np.testing.assert_allclose(dx[[qm.DPHI, qm.DTHETA, qm.DPSI]], a_eta, atol=1e-9)
    assert dx[qm.DZ] == pytest.approx(a_z, abs=1e-9)


def test_attitude_loop_tracks_a_step_on_the_nonlinear_model():
    """Eq. (55) + (37) at 100 Hz hold a 0.2 rad roll step and a 0.5 rad yaw step within 2 s."""
    mpc = g.LinearMPC(g.ErrorModel(0.01, "exact"), P=20, N=5, Q=[1e4, 10, 1e3], R=0.1)
    step_fn = attitude_step(P, mpc)
    plant = qm.rk4_step(P, 0.01)
    x, integral = np.zeros(12), np.zeros(3)
    ref, zero = np.array([0.2, 0.0, 0.5]), np.zeros(3)
    for _ in range(200):
        v_raw, integral = step_fn(x, integral, ref, zero, zero, 0.0)
        x = np.array(plant(x, np.clip(np.array(v_raw).ravel(), 0.0, 1.0), np.zeros(6))).ravel()
    np.testing.assert_allclose(x[[qm.PHI, qm.THETA, qm.PSI]], ref, atol=2e-3)
    assert abs(x[qm.DZ]) < 0.05  # eq. (38) keeps the altitude while tilting
    assert np.all(np.abs(mpc.poles) < 1.0)
