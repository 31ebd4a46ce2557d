"""The nmpc-fov OCP's solvers (issue 15, round two): the lifted, condensed problem against an independent
multiple-shooting one, convergence from far starts with the camera constraint active, and the real-time
iteration against the fully converged solve along a trajectory."""

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import gmt_mpc as g
from gmt_mpc.nmpc import Outcome
from gmt_mpc.nmpc import solver as nsolver
from gmt_mpc.nmpc.ocp import FovOCP, InputLimits, acceleration

TS, P, G = 0.1, 10, 9.81
TAN = math.tan(math.radians(30))
MARGIN = 0.415
LIMITS = InputLimits(3.9, 15.7, 0.4, 0.4)
Q, QZ, R, RHO = (30.0, 10.0, 30.0), (30.0, 10.0, 0.0), 1.0, 1e4
SQP = {"tol_pr": 1e-9, "tol_du": 1e-9}
#: PIQP's own accuracy (its default eps) is about 1e-8: an SQP asked for 1e-9 on top of it stops with
#: "Search_Direction_Becomes_Too_Small" on some far starts; at 1e-7 it converges on all of them.
CONVERGED = {"ipopt": {"ipopt": {"tol": 1e-10}}, "sqpmethod:qpoases": SQP,
             "sqpmethod:piqp": {"tol_pr": 1e-7, "tol_du": 1e-7}}


def ocp():
    return FovOCP(TS, P, Q, QZ, R, (TAN, TAN), (MARGIN, MARGIN), LIMITS, G, RHO)


def params(r, v=(0.0, 0.0, 0.0), i=(0.0, 0.0, 0.0), a_mt=(0.0, 0.0, 0.0), psi=0.0, h_pref=1.0):
    return np.array([*r, *v, *i, *a_mt, psi, h_pref], dtype=float)


def multiple_shooting(p):
    """The same OCP written independently: world-frame states ``(r, v, i)`` as decision variables with the
    dynamics as equality constraints, the inputs ``u = [f, phi, theta]`` of eq. (6) in their box (with the low
    thrust bound on ``f cos(phi) cos(theta)``, as ocp.py's docstring says), the camera frame yawed by ``psi``;
    IPOPT, tight.
    Returns the first input."""
    opti = ca.Opti()
    X, U, S = opti.variable(9, P + 1), opti.variable(3, P), opti.variable(2, P)
    r0, v0, i0, a_mt, psi, h = p[0:3], p[3:6], p[6:9], p[9:12], p[12], p[13]
    opti.subject_to(X[:, 0] == np.concatenate([r0, v0, i0]))
    off = ca.vertcat(0, 0, h)
    cost = 0
    c, s = math.cos(psi), math.sin(psi)
    for k in range(P):
        r, v, i, u = X[0:3, k], X[3:6, k], X[6:9, k], U[:, k]
        e_a = acceleration(u, psi, G) - a_mt
        opti.subject_to(X[:, k + 1] == ca.vertcat(r + TS * v + TS**2 / 2 * e_a, v + TS * e_a,
                                                  i + TS * (r - off) + TS**2 / 2 * v + TS**3 / 6 * e_a))
        r1, v1, i1 = X[0:3, k + 1], X[3:6, k + 1], X[6:9, k + 1]
        e1 = r1 - off
        for ax, w in ((0, Q), (1, Q), (2, QZ)):
            cost += w[0] * e1[ax] ** 2 + w[1] * v1[ax] ** 2 + w[2] * i1[ax] ** 2
        cost += R * ca.sumsqr(e_a) + RHO * ca.sum1(S[:, k]) + 0.5e-4 * ca.sumsqr(S[:, k])
        xb, yb = c * r1[0] + s * r1[1], -s * r1[0] + c * r1[1]
        room = r1[2] * TAN - MARGIN
        opti.subject_to([ca.fabs(xb) <= room + S[0, k], ca.fabs(yb) <= room + S[1, k], S[:, k] >= 0])
        f, phi, theta = u[0], u[1], u[2]
        opti.subject_to([f <= LIMITS.f_max, f * ca.cos(phi) * ca.cos(theta) >= LIMITS.f_min,
                         ca.fabs(theta) <= LIMITS.theta_max, ca.fabs(phi) <= LIMITS.phi_max])
        opti.set_initial(U[:, k], [G, 0.0, 0.0])
    opti.minimize(cost)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "tol": 1e-11, "max_iter": 500})
    sol = opti.solve()
    return np.array(sol.value(U[:, 0])).ravel()


def first_input(name, p, max_iter=200):
    s = nsolver.NMPCSolver(ocp(), name, CONVERGED[name], math.inf, max_iter, 1e-10)
    move = s.step(p)
    return s, move


#: (r, v, a_mt, psi, h_pref): a centred start, one where the footprint binds, a low far start where the
#: thrust and the footprint bind together, a yawed one with a moving target.
STARTS = [((0.1, -0.1, 2.5), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 2.5),
          ((0.8, 0.3, 1.8), (0.3, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 1.0),
          ((2.0, -1.5, 1.0), (1.0, 0.0, 0.0), (2.0, -1.0, 0.0), 0.7, 0.9),
          ((-1.0, 0.6, 2.0), (0.0, -0.5, 0.2), (-1.0, 0.5, 0.0), -1.2, 1.2)]


@pytest.mark.parametrize("start", STARTS)
@pytest.mark.parametrize("name", ["ipopt", "sqpmethod:qpoases"])
def test_the_lifted_problem_agrees_with_multiple_shooting(name, start):
    """Ours (condensed, lifted to the yaw-frame thrust vector) and an independent multiple-shooting NLP in
    ``u`` give the same first input, to the solvers' tolerance."""
    r, v, a_mt, psi, h = start
    p = params(r, v, a_mt=a_mt, psi=psi, h_pref=h)
    _, move = first_input(name, p)
    assert move.outcome == Outcome.OK
    np.testing.assert_allclose(move.u, multiple_shooting(p), atol=1e-6)


def test_the_starts_exercise_the_constraints():
    """Of STARTS, the second makes the footprint bind and the third the thrust limit too, so the agreement
    above covers active rows, not only the unconstrained optimum."""
    margins, thrusts = [], []
    for r, v, a_mt, psi, h in STARTS:
        p = params(r, v, a_mt=a_mt, psi=psi, h_pref=h)
        s, move = first_input("ipopt", p)
        margins.append(float(np.min(np.array(ocp().predict(s.last_x, p)[1]))))
        thrusts.append(move.u[0])
    assert margins[0] > 0.1 and margins[1] < 1e-6 and margins[2] < 0
    assert thrusts[2] == pytest.approx(LIMITS.f_max, abs=1e-6)


far = st.tuples(st.floats(1.0, 3.0), st.floats(-3.0, 3.0), st.floats(0.5, 1.5), st.floats(-1.5, 1.5),
                st.floats(-1.5, 1.5), st.floats(-2.5, 2.5), st.floats(-2.5, 2.5), st.floats(-math.pi, math.pi))


@settings(max_examples=12, deadline=None)
@given(s=far)
def test_far_starts_converge_with_the_camera_constraint_active(s):
    """From the hover plan, low and far off the target (the footprint cannot hold at first), the SQP and
    IPOPT both converge, to the same first input. (The SQP's subproblems with PIQP: with qpOASES, some of
    these starts fail, e.g. (1, 0, 0.5, 1, 0, 0, 0, 0): docs/nmpc.md.)"""
    x, y, h, vx, vy, ax, ay, psi = s  # |x| >= 1 m at h <= 1.5 m: outside the footprint (and its margin)
    p = params((x, y, h), (vx, vy, 0.0), a_mt=(ax, ay, 0.0), psi=psi, h_pref=0.8)
    ip, m_ip = first_input("ipopt", p)
    _, m_sqp = first_input("sqpmethod:piqp", p)
    assert m_ip.outcome == Outcome.OK and m_sqp.outcome == Outcome.OK
    assert np.max(ip.last_x[3 * P:]) > 1e-3  # the slack is used: the constraint is active (and violated)
    np.testing.assert_allclose(m_sqp.u, m_ip.u, atol=1e-6)


def test_the_real_time_iteration_converges_to_the_full_solve_along_a_trajectory():
    """A closed loop of the prediction model from a low, far start (thrust and footprint active): one SQP
    step per period from the shifted plan. Its first input is off the converged one (IPOPT at the same
    state) where the thrust row's tangent plane is not exact, and that error falls to the tolerance as the
    trajectory settles; the step it takes (``step_norm``) falls with it."""
    problem = ocp()
    rti = nsolver.NMPCSolver(problem, "sqp-rti:qpoases", {}, math.inf, 1, 1e-10)
    full = nsolver.NMPCSolver(problem, "ipopt", CONVERGED["ipopt"], math.inf, 200, 1e-10)
    state, h = np.array([1.5, -1.0, 1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0]), 0.9
    errors, steps = [], []
    for _ in range(60):
        p = np.concatenate([state, [0.5, 0.0, 0.0, 0.3, h]])
        m_rti, m_full = rti.step(p), full.step(p)
        assert m_rti.outcome == Outcome.OK and m_full.outcome == Outcome.OK
        errors.append(float(np.max(np.abs(m_rti.u - m_full.u))))
        steps.append(m_rti.step_norm)
        e_a = np.array(problem.predict(rti.last_x, p)[2])[:, 0]  # the plant: the model, driven by the RTI
        r, v, i = state[0:3], state[3:6], state[6:9]
        state = np.concatenate([r + TS * v + TS**2 / 2 * e_a, v + TS * e_a,
                                i + TS * (r - [0, 0, h]) + TS**2 / 2 * v + TS**3 / 6 * e_a])
    assert 1e-4 < max(errors) < 0.1  # off where a linearisation is inexact (the cold first steps)
    assert max(errors[-10:]) < 1e-6
    assert max(steps[-10:]) < 2e-2 < 1.0 < max(steps[:5])


@pytest.mark.parametrize(("name", "match"), [("sqpmethod:superscs", "never return"), ("sqp-rti:hpipm", "stage"),
                                             ("sqpmethod:hpipm", "stage")])
def test_unsuitable_qp_plugins_are_refused_by_name(name, match):
    """Found by a review: sqpmethod with superscs never returned (and ignored SIGTERM); hpipm failed with
    CasADi's internal assertion."""
    from gmt_mpc.errors import ConfigError

    with pytest.raises(ConfigError, match=match):
        g.load_scenario("paper-nominal", [f"nmpc.solver={name}", 'vehicles=["proposed", "nmpc-fov"]'])


def test_a_misspelt_nmpc_solver_is_refused_even_when_no_nmpc_vehicle_flies():
    from gmt_mpc.errors import ConfigError

    with pytest.raises(ConfigError, match=r"nmpc.solver \('nosuch'\)"):
        g.load_scenario("paper-nominal", ["nmpc.solver=nosuch"])
