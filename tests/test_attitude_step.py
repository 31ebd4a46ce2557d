"""One period of the attitude loop (control.attitude_step, eq. 55 + 37 + 38 + T^-1) against a hand composition
with an independent gain (least squares, tests/test_mpc.py) and the model's mixing matrix."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

import gmt_mpc as g
from gmt_mpc.control import attitude_step
from gmt_mpc.models import quadrotor as qm
from tests.test_mpc import lstsq_optimum

P = qm.QuadrotorParams()
vec3 = st.tuples(*[st.floats(-0.5, 0.5)] * 3)


def first_move_gain(mpc, q, r):
    """K_0 with the first move u_0 = K_0 e, column by column from unit errors (no use of mpc.gain)."""
    m = mpc.model
    return np.array([lstsq_optimum(m.A, m.B, mpc.P, mpc.N, np.array(q), np.full(mpc.N, r), unit)[0]
                     for unit in np.eye(3)])


@given(angles=vec3, rates=vec3, integral=vec3, eta_r=vec3, deta_r=vec3, ddeta_r=vec3, a_z=st.floats(-2, 2))
def test_one_period_by_hand(angles, rates, integral, eta_r, deta_r, ddeta_r, a_z):
    q, r = [1e4, 10.0, 1e3], 0.1
    mpc = g.LinearMPC(g.ErrorModel(0.01, "exact"), P=20, N=5, Q=q, R=r)
    k0 = first_move_gain(mpc, q, r)
    x = np.zeros(12)
    x[[qm.PHI, qm.THETA, qm.PSI]] = angles
    x[[qm.DPHI, qm.DTHETA, qm.DPSI]] = rates
    integral, eta_r, deta_r, ddeta_r = map(np.array, (integral, eta_r, deta_r, ddeta_r))
    e = np.array(angles) - eta_r
    # eq. (55): each angle's first move on its error state [e, de, int e], plus the reference's acceleration
    a_eta = ddeta_r + k0[0] * e + k0[1] * (np.array(rates) - deta_r) + k0[2] * integral
    # eq. (37) with the corrected coefficients (docs/paper-notes.md), eq. (38), then v = T^-1 u
    (a1, a2, a3), (c1, c2, c3) = P.a, P.c
    p_, q_, r_ = rates
    u = [(a_eta[0] - a1 * q_ * r_) / c1, (a_eta[1] - a2 * p_ * r_) / c2, (a_eta[2] - a3 * p_ * q_) / c3,
         P.m * (P.g + a_z) / (P.k1 * np.cos(angles[0]) * np.cos(angles[1]))]
    v_expected = np.linalg.solve(qm.MIXING, u)
    out = attitude_step(P, mpc).call({"x": x, "integral": integral, "eta_r": eta_r, "deta_r": deta_r,
                                      "ddeta_r": ddeta_r, "a_z": a_z})
    np.testing.assert_allclose(np.array(out["v_raw"]).ravel(), v_expected, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(np.array(out["integral_next"]).ravel(), integral + 0.01 * e, rtol=0, atol=1e-15)


def test_gyroscopic_terms_use_their_own_rates():
    """An asymmetric vehicle (Ixx != Iyy) has all three of eq. (37)'s terms: a1 q r, a2 p r, a3 p q."""
    p = qm.QuadrotorParams(Ixx=0.005, Iyy=0.008, Izz=0.0137)
    from gmt_mpc.control import FeedbackLinearisation

    fl = FeedbackLinearisation(p)
    rates = np.array([0.7, -1.1, 1.9])
    (a1, a2, a3), c = p.a, np.array(p.c)
    expected = -np.array([a1 * rates[1] * rates[2], a2 * rates[0] * rates[2], a3 * rates[0] * rates[1]]) / c
    np.testing.assert_allclose(np.array(fl.attitude_inputs(np.zeros(3), rates)).ravel(), expected, rtol=1e-12)
