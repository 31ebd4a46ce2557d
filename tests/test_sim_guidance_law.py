"""The guidance step of the closed loop (sim/loop.py) computes §3's quantities as the paper defines them.

Each logged guidance row is checked by hand against eq. (9)-(10), (20), (29), Lemma 3 (gamma, eq. 19) and
Lemma 4 (lambda, eq. 28), the reference filter, and the altitude QP's parameter (eq. 19 as a lower bound)
and integral state: a second computation from the log and the exogenous sequences, not a stored snapshot.
"""

import numpy as np
import pytest

from gmt_mpc import config
from gmt_mpc.guidance import ReferenceFilter
from gmt_mpc.models.quadrotor import X, Y, Z
from gmt_mpc.sim.loop import simulate
from tests.conftest import LOW_START, mutation_scope

OVERRIDES = ["duration_s=6.0", "seed=5", *LOW_START, "guidance.dz0_m=3.1", "guidance.epsilon_m=1.7",
             "translational.input_bounds=true"]


@pytest.fixture(scope=mutation_scope)
def run():
    return simulate(config.load("paper-accel-error", OVERRIDES), progress=False)


def columns(run, vehicle):
    log = run.vehicles[vehicle]
    return {name: log.guidance_column(name) for name in ("e_x", "e_y", "e_z", "z_hat", "z_0", "z_r_law", "z_r",
                                                         "gamma", "lambda", "fallback", "u_min_z", "u_max_z")}


@pytest.mark.parametrize("vehicle", ["proposed", "fixed-altitude"])
def test_measured_target_altitude_and_z0(run, vehicle):
    """z_0 = z_mt + delta_z^mt + dz0 (eq. 10 and Table 3's offset) at every guidance instant."""
    c = columns(run, vehicle)
    n = run.scenario.rates.steps_per_guidance
    k = np.arange(c["z_0"].size) * n
    z_mt_hat = run.exo.target[k, Z] + run.exo.mt_error[: k.size, 2]
    np.testing.assert_allclose(c["z_0"], z_mt_hat + 3.1, rtol=0, atol=1e-12)


@pytest.mark.parametrize("vehicle", ["proposed", "fixed-altitude"])
def test_laws_and_criteria_by_hand(run, vehicle):
    c = columns(run, vehicle)
    eps = 1.7
    # eq. (20), logged for both vehicles; gamma is Lemma 3's criterion with eq. (20)'s z_r (eq. 19)
    np.testing.assert_allclose(c["z_r_law"], 2 * np.maximum(abs(c["e_x"]), abs(c["e_y"])) + c["z_0"], atol=1e-12)
    np.testing.assert_allclose(c["gamma"], c["z_hat"] - c["z_r_law"] + eps, atol=1e-12)
    # Lemma 4 (eq. 28) with z_r = z_0 (eq. 29)
    np.testing.assert_allclose(c["lambda"], c["z_hat"] - c["z_0"] + eps - 2 * np.minimum(abs(c["e_x"]),
                                                                                        abs(c["e_y"])), atol=1e-12)
    np.testing.assert_allclose(c["e_z"], c["z_hat"] - c["z_r"], atol=1e-12)
    assert not np.allclose(c["gamma"], c["lambda"])  # the run tells the two criteria apart


@pytest.mark.parametrize("vehicle", ["proposed", "fixed-altitude"])
def test_the_altitude_reference_is_the_filtered_law(run, vehicle):
    """z_r is the reference filter of eq. (20)'s z_r (proposed) or of z_0 (eq. 29, fixed-altitude)."""
    c = columns(run, vehicle)
    law = c["z_r_law"] if vehicle == "proposed" else c["z_0"]
    tr = run.scenario.translational
    filt = ReferenceFilter(tr.alpha, 1 / run.scenario.rates.guidance_hz, initial=law[0])
    np.testing.assert_allclose(c["z_r"], [filt.update(r)[0] for r in law], atol=1e-10)
    if vehicle == "fixed-altitude":
        assert not np.allclose(c["z_r"], columns(run, "proposed")["z_r"])


@pytest.mark.parametrize("vehicle", ["proposed", "fixed-altitude"])
def test_altitude_qp_parameters(run, vehicle):
    """Each altitude QP gets [e_z, de_z, int e_z, lower, u_min, u_max] with eq. (19)'s bound on the law's
    z_r, written in the MPC's error coordinates: e_z >= -epsilon + (z_r_law - z_r), and the integral
    advanced by Ts e_z at every guidance step before it."""
    c = columns(run, vehicle)
    calls = run.qp_calls[vehicle]
    rows = np.flatnonzero(c["fallback"] > 0.5)
    assert rows.size >= 3 and calls.shape == (rows.size, 6)
    law = c["z_r_law"] if vehicle == "proposed" else c["z_0"]
    ts = 1 / run.scenario.rates.guidance_hz
    integral = ts * np.concatenate([[0.0], np.cumsum(c["e_z"])[:-1]])
    np.testing.assert_allclose(calls[:, 0], c["e_z"][rows], atol=1e-12)
    np.testing.assert_allclose(calls[:, 2], integral[rows], atol=1e-9)
    np.testing.assert_allclose(calls[:, 3], -1.7 + law[rows] - c["z_r"][rows], atol=1e-12)
    np.testing.assert_allclose(calls[:, 4:], np.column_stack([c["u_min_z"], c["u_max_z"]])[rows], atol=0)


def test_measured_horizontal_errors(run):
    """eq. (9)-(10): the measured offset is the true one plus the quadrotor's and the target's sensor errors."""
    n = run.scenario.rates.steps_per_guidance
    for vehicle in run.vehicles:
        c = columns(run, vehicle)
        k = np.arange(c["e_x"].size) * n
        log = run.vehicles[vehicle]
        x_true, y_true = log.control_column("x")[k], log.control_column("y")[k]  # the state at step k
        ue, me = run.exo.uav_error[: k.size], run.exo.mt_error[: k.size]
        np.testing.assert_allclose(c["e_x"], x_true + ue[:, 0] - run.exo.target[k, X] - me[:, 0], atol=1e-9)
        np.testing.assert_allclose(c["e_y"], y_true + ue[:, 1] - run.exo.target[k, Y] - me[:, 1], atol=1e-9)
