"""summary.json from a hand-made log whose every figure is known (metrics.vehicle_summary, summarise)."""

import math
import warnings

import numpy as np
import pytest

from gmt_mpc import config, metrics
from gmt_mpc.qp.problem import QPStatus
from gmt_mpc.sim.record import CONTROL_COLUMNS, GUIDANCE_COLUMNS, VehicleLog

T = np.arange(8) * 0.01  # eight control steps
IN_VIEW = [1, 1, 0, 1, 0, 0, 1, 1]  # lost at steps 2, 4 and 5: first loss at t = 0.02 s
MOTORS = {"v1": [0.5, 0.5, 1.3, 0.5, 0.5, 0.5, 0.5, 0.5], "v2": [0.5] * 8,
          "v3": [0.5, -0.2, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5], "v4": [0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.7]}
SATURATED = [0, 1, 1, 0, 0, 0, 0, 0]
# four guidance steps; gamma and lambda differ everywhere, so reading one for the other shows
GUIDANCE = {
    "t": [0.0, 0.02, 0.04, 0.06],
    "gamma": [1.5, 0.25, -0.75, 2.0],
    "lambda": [3.0, -1.0, 0.5, -4.0],
    "e_x": [0.3, -1.2, 0.0, 0.4],
    "e_y": [-0.4, 0.5, 2.0, 0.0],
    "z_hat": [5.0, 4.5, 6.25, 3.5],
    "fallback": [0, 1, 1, 1],
    "qp_us": [np.nan, 30.0, 10.0, 20.0],
    "held": [0, 0, 1, 0],
    "qp_status": [QPStatus.NONE.code, QPStatus.SOFTENED.code, QPStatus.OPTIMAL.code, QPStatus.LATE.code],
    "qp_status_x": [QPStatus.INVALID.code, QPStatus.NONE.code, QPStatus.RAISED.code, QPStatus.NONE.code],
    "qp_status_y": [QPStatus.FAILED.code, QPStatus.NONE.code, QPStatus.NONE.code, QPStatus.OPTIMAL.code],
}


def known_log():
    control = np.zeros((T.size, len(CONTROL_COLUMNS)))
    control[:, CONTROL_COLUMNS.index("in_view")] = IN_VIEW
    control[:, CONTROL_COLUMNS.index("saturated")] = SATURATED
    for name, values in MOTORS.items():
        control[:, CONTROL_COLUMNS.index(name)] = values
    guidance = np.zeros((4, len(GUIDANCE_COLUMNS)))
    for name, values in GUIDANCE.items():
        guidance[:, GUIDANCE_COLUMNS.index(name)] = values
    return VehicleLog(control, guidance)


def test_every_figure_of_a_known_log():
    s = metrics.vehicle_summary(known_log(), T)
    assert s["gamma_min"] == -0.75
    assert s["lambda_min"] == -4.0
    assert s["fov_retention"] == pytest.approx(5 / 8, abs=0)
    assert s["first_loss_s"] == pytest.approx(0.02, abs=0)
    assert s["lost_steps"] == 3
    assert s["max_abs_ex"] == 1.2
    assert s["max_abs_ey"] == 2.0
    rms = math.sqrt((0.3**2 + 0.4**2 + 1.2**2 + 0.5**2 + 2.0**2 + 0.4**2) / 4)
    assert s["rms_exy"] == pytest.approx(rms, rel=1e-15)
    assert (s["motor_min"], s["motor_max"]) == (-0.2, 1.3)
    assert s["saturated_steps"] == 2
    assert s["fallback_count"] == 3
    assert s["qp_solve_us"] == {"median": 20.0, "p99": pytest.approx(20.0 + 0.98 * 10.0), "max": 30.0}
    assert s["sensor_holds"] == 1
    assert (s["z_min"], s["z_max"]) == (3.5, 6.25)


def test_qp_counts_of_a_known_log():
    """Counts over the three loops: z has softened, optimal, late; x invalid, raised; y failed, optimal."""
    s = metrics.vehicle_summary(known_log(), T)
    assert s["qp_calls"] == {"z": 3, "x": 2, "y": 2}
    assert s["qp_outcomes"] == {"z": {"optimal": 1, "softened": 1, "late": 1, "failed": 0, "raised": 0,
                                      "invalid": 0},
                                "x": {"optimal": 0, "softened": 0, "late": 0, "failed": 0, "raised": 1,
                                      "invalid": 1},
                                "y": {"optimal": 1, "softened": 0, "late": 0, "failed": 1, "raised": 0,
                                      "invalid": 0}}
    assert s["qp_softened"] == 1  # the altitude loop's only
    assert s["qp_backend_errors"] == 2  # x raised, y failed
    assert s["qp_invalid"] == 1
    assert s["qp_deadline_misses"] == 1
    assert s["qp_failures"] == 4  # every replaced answer: late, invalid, raised, failed


def test_a_log_that_never_loses_the_target_and_never_calls_a_qp():
    log = known_log()
    log.control[:, CONTROL_COLUMNS.index("in_view")] = 1.0
    log.guidance[:, GUIDANCE_COLUMNS.index("fallback")] = 0.0
    s = metrics.vehicle_summary(log, T)
    assert s["first_loss_s"] is None and s["lost_steps"] == 0 and s["fov_retention"] == 1.0
    assert s["fallback_count"] == 0
    assert s["qp_solve_us"] == {"median": None, "p99": None, "max": None}


def test_an_empty_log_gives_json_safe_nothing():
    """A run stopped before its first step: no figure, and no numpy warning about empty means."""
    log = VehicleLog(np.zeros((0, len(CONTROL_COLUMNS))), np.zeros((0, len(GUIDANCE_COLUMNS))))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = metrics.vehicle_summary(log, np.zeros(0))
    assert s["gamma_min"] is None and s["fov_retention"] is None and s["rms_exy"] is None
    assert s["max_abs_ex"] is None and s["motor_max"] is None and s["first_loss_s"] is None


def test_summarise_a_short_run():
    """The run-level fields of summary.json, from a short real run."""
    from importlib import metadata

    from gmt_mpc.sim.loop import simulate

    run = simulate(config.load("paper-nominal", ["duration_s=0.5", "seed=11"]), progress=False)
    s = metrics.summarise(run)
    assert s["scenario"] == "paper-nominal" and s["seed"] == 11 and s["duration_s"] == 0.5
    assert s["simulated_s"] == pytest.approx(0.5) and s["complete"] is True and s["interrupted"] is False
    assert (s["diverged_at_s"], s["diverged_vehicle"]) == (None, None) and s["sim_wall_s"] == run.sim_wall_s
    assert s["realtime_factor"] == pytest.approx(0.5 / run.sim_wall_s)
    assert s["qp_solver"] == "exact" and s["qp_solver_version"] == metadata.version("gmt-mpc")
    assert s["versions"] == metrics.versions()
    for name, log in run.vehicles.items():
        assert s["vehicles"][name].items() >= metrics.vehicle_summary(log, run.t).items()


def test_versions_of_the_packages_a_result_depends_on():
    import platform
    from importlib import metadata

    import gmt_mpc

    assert metrics.versions() == {"gmt_mpc": gmt_mpc.__version__, "python": platform.python_version(),
                                  **{p: metadata.version(p) for p in ("casadi", "numpy", "scipy", "qpsolvers",
                                                                      "osqp")}}


def test_backend_versions_name_the_package_behind_a_backend():
    from importlib import metadata

    assert metrics.backend_version("osqp") == metadata.version("osqp")
    assert metrics.backend_version("daqp") == metadata.version("daqp")
    assert metrics.backend_version("qpsolvers:quadprog") == metadata.version("quadprog")
    assert metrics.backend_version("casadi:qpoases") == metadata.version("casadi")
    assert metrics.backend_version("exact") == metadata.version("gmt-mpc")
    assert metrics.backend_version("nonsense") == "unknown"
    assert metrics.backend_version("qpsolvers:proxqp") == metadata.version("proxsuite")  # package != solver
    assert metrics.backend_version("qpsolvers:nonsense") == "unknown"  # no such package
