"""sim/vehicle.py, sim/camera.py and sim/record.py: what round seven's sample of sim's mutants found untested
(the image edge exactly, streamed guidance logs read back, a bad streamed file, a thinned run longer than its
log's window, the columns of vehicles without an NLP, both loops' QP settings)."""

import io
import math

import numpy as np
import pytest

from gmt_mpc import config
from gmt_mpc.errors import ParameterError
from gmt_mpc.models import quadrotor as qm
from gmt_mpc.sim import camera
from gmt_mpc.sim.loop import simulate
from gmt_mpc.sim.record import GUIDANCE_COLUMNS, _data_start
from tests.conftest import LOW_START

WALL = [GUIDANCE_COLUMNS.index(c) for c in ("qp_us", "nlp_us")]


def test_a_target_exactly_on_the_image_edge_is_in_view():
    """|c_x| = 1 or |c_y| = 1 exactly (psi = 0, h = 2 m: c = d / (2 tan(fov / 2)) is 1 to the bit) is on the
    footprint's edge, which counts as inside (camera.footprint: |c| <= 1); a hair further is outside."""
    fov = (60.0, 90.0)
    tan_x, tan_y = (math.tan(math.radians(a) / 2) for a in fov)
    view = camera.footprint(config.Camera(fov_deg=fov))
    x = np.zeros(12)
    x[qm.Z] = 2.0
    for target in ([2.0 * tan_x, 0.0, 0.0], [0.0, 2.0 * tan_y, 0.0], [-2.0 * tan_x, -2.0 * tan_y, 0.0]):
        inside, cx, cy = np.array(view(x, target)).ravel()
        assert max(abs(cx), abs(cy)) == 1.0 and inside == 1.0
        edge = np.array(target)
        beyond = np.where(edge != 0.0, np.nextafter(edge, np.copysign(np.inf, edge)), edge)  # the edge's axes only
        assert np.all(np.isfinite(beyond)) and np.count_nonzero(beyond != edge) == np.count_nonzero(edge)
        assert np.array(view(x, beyond)).ravel()[0] == 0.0


def test_a_streamed_runs_guidance_frame_is_the_in_memory_one(tmp_path):
    sc = config.load("paper-nominal", ["duration_s=2", *LOW_START])
    kept, streamed = simulate(sc, progress=False), simulate(sc, progress=False, stream=tmp_path / "logs")
    for v in kept.vehicles:
        a, b = (np.delete(r.guidance_frame(v).to_numpy(), WALL, axis=1) for r in (kept, streamed))
        assert a.shape == (20, len(GUIDANCE_COLUMNS) - 2)
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("named", [True, False])
def test_a_streamed_log_of_another_kind_is_refused_by_name(tmp_path, named):
    path = tmp_path / "control.proposed.npy"
    np.save(path, np.zeros((3, 4), dtype=np.float32))
    f = open(path, "rb") if named else io.BytesIO(path.read_bytes())  # noqa: SIM115 (closed below)
    try:
        with pytest.raises(ParameterError, match=f"^{str(path) if named else 'log'!r}: a streamed log must be a "
                                                 r"C-ordered 2-D float64 array \(got shape \(3, 4\), dtype float32\)$"):
            _data_start(f)
    finally:
        f.close()


def test_a_thinned_run_longer_than_its_window_keeps_every_guidance_row():
    """130 s at 10 Hz is 1300 guidance periods, more than the log's window (1024 periods and the compiled
    engine's chunk of 128): the window is emptied and refilled, a chunk exactly fills it once, and the kept
    rows are those of the run kept whole (the thinned control rows are every 10th of it)."""
    sc = config.load("paper-nominal", ["duration_s=130"])
    whole, thin = simulate(sc, progress=False), simulate(sc, progress=False, log_rate_hz=10.0)
    for v in whole.vehicles:
        np.testing.assert_array_equal(np.delete(thin.vehicles[v].guidance, WALL, axis=1),
                                      np.delete(whole.vehicles[v].guidance, WALL, axis=1))
        np.testing.assert_array_equal(thin.vehicles[v].control, whole.vehicles[v].control[::10])


def test_vehicles_without_an_nlp_log_no_nlp():
    res = simulate(config.load("paper-nominal", ["duration_s=0.5"]), progress=False)
    for v in res.vehicles:
        g = res.vehicles[v].guidance
        for column, value in (("nlp_us", 0.0), ("nlp_iter", 0.0), ("nlp_status", -1.0)):
            assert np.all(g[:, GUIDANCE_COLUMNS.index(column)] == value), (v, column)


def test_both_loops_get_the_qp_solvers_settings():
    from gmt_mpc.build import translational_mpc
    from gmt_mpc.sim.vehicle import VehicleGuidance

    sc = config.load("constrained", ["translational.qp_solver='osqp'", "translational.qp_settings={eps_abs = 1e-7}"])
    k = VehicleGuidance(sc, True, translational_mpc(sc))
    for loop in (k.z_loop, k.xy_loop):
        assert loop.backend.name == "osqp" and loop.backend.settings["eps_abs"] == 1e-7


def test_the_altitude_loops_input_bounds_by_hand():
    """Eq. (54)'s thrust within the collective range and the tilt limits, row by row of a constrained run:
    hi = sqrt(T_max^2 - a_x^2 - a_y^2) - g, lo = max(sqrt(T_min^2 - a_x^2 - a_y^2), |a_x| / tan(theta_max),
    |a_y| / tan(phi_max)) - g, both shifted by the reference's acceleration ddz_r, which is read off u_max_z
    (u_max_z = hi - ddz_r): so this checks lo against hi, not the shift itself (its sign is not logged)."""
    from gmt_mpc.build import translational_mpc
    from gmt_mpc.sim.vehicle import VehicleGuidance

    sc = config.load("constrained", ["duration_s=4"])
    k = VehicleGuidance(sc, True, translational_mpc(sc))
    g = simulate(sc, progress=False).vehicles["proposed"].guidance
    col = {c: g[:, GUIDANCE_COLUMNS.index(c)] for c in ("a_x", "a_y", "u_min_z", "u_max_z")}
    lateral = col["a_x"] ** 2 + col["a_y"] ** 2
    assert np.all(lateral < k.thrust_min**2)  # the collective floor's square root is the binding term here
    hi = np.sqrt(np.maximum(k.thrust_max**2 - lateral, 0.0)) - k.g
    lo = np.maximum.reduce([np.sqrt(np.maximum(k.thrust_min**2 - lateral, 0.0)), np.abs(col["a_x"]) / k.tan_theta,
                            np.abs(col["a_y"]) / k.tan_phi]) - k.g
    ddz_r = hi - col["u_max_z"]
    np.testing.assert_allclose(col["u_min_z"], np.minimum(lo, hi) - ddz_r, rtol=0.0, atol=1e-12)
