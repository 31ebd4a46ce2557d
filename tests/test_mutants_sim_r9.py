"""sim/vehicle.py and sim/record.py: what round nine's survivors of sim's mutation run found untested.

The guidance step on floats with the QP answers given (the y feed-forward, the held-fix and started flags
read back from the state, the altitude loop's bounds at the edges of the thrust range, the anti-windup's
lift below 1 m/s^2, the held flag's value), each loop's deadline and decision rule as the scenario sets
them, and the run record's contracts: a kept log is one array for the run, a thinned one keeps every
stride-th row, a streamed one is written a window at a time into a folder made with its parents, rows
written past the last final period survive the window being emptied, writes outside the window are refused
by name, any dtype is stored as float64, a zero-row log reads as (0, columns), version-2 headers are read,
streamed reads are copies, float step numbers, frames longer than 32 rows and unknown QP codes.
"""

import numpy as np
import pytest

from gmt_mpc import build
from gmt_mpc.qp import QPStatus, policy
from gmt_mpc.sim.record import (
    CONTROL_COLUMNS,
    GUIDANCE_COLUMNS,
    ChunkedNpy,
    RunLogs,
    SimResult,
    VehicleLog,
    _mapped,
    read_blocks,
    read_rows,
    status_code,
)
from gmt_mpc.sim.vehicle import VehicleGuidance, guidance_law, state_names

NC, NG = len(CONTROL_COLUMNS), len(GUIDANCE_COLUMNS)
NONE = status_code(QPStatus.NONE)


# --- the guidance step on floats, the QP answered by the test --------------------------------------------

def vehicle(*overrides):
    sc = build.load("constrained", list(overrides))
    return VehicleGuidance(sc, True, build.translational_mpc(sc))


def step(k, state=None, x=None, target=None, a_mt=(0.0, 0.0, 0.0), nu=(0.0, 0.0, 0.0), da=(0.0, 0.0, 0.0),
         moves=None):
    """guidance_law on floats; each loop's move is ``moves[loop]`` (default 0), with outcome NONE."""
    moves = {"x": 0.0, "y": 0.0, "z": 0.0, **(moves or {})}
    if x is None:
        x = np.zeros(12)
        x[0], x[2], x[4] = 5.0, 1.5, -0.5  # z, x, y
    target = np.zeros(6) if target is None else target
    state = [0.0] * len(state_names(k.filter.order)) if state is None else state
    meas = (0.0, x, target, np.array(a_mt), np.array(nu), np.zeros(3), np.array(da))
    return guidance_law(k, state, meas, lambda loop, par: (moves[loop], NONE, 0.0, 0.0))


def named(k, **values):
    """A guidance state by name (the others 0)."""
    names = state_names(k.filter.order)
    state = [0.0] * len(names)
    for name, v in values.items():
        state[names.index(name)] = v
    return state


def test_the_y_feed_forward_is_the_targets_y_acceleration_plus_its_estimate_error():
    """Eq. (52)-(53): a_y = a_mt_y + delta_a_y + e_a (here e_a = 0), and the y loop's bounds are
    +-a_y_max less that feed-forward; the target's z acceleration (a different number) plays no part."""
    k = vehicle()
    _, values, (a_x, a_y, _) = step(k, a_mt=(0.7, -1.3, 2.9), da=(0.1, 0.25, 0.5))
    assert a_x == 0.7 + 0.1 and a_y == -1.3 + 0.25
    assert values["u_min_y"] == -k.a_y_max - (-1.3 + 0.25) and values["u_max_y"] == k.a_y_max - (-1.3 + 0.25)


def test_the_held_flag_is_one_when_the_fix_is_missing_and_zero_when_it_is_there():
    k = vehicle()
    assert step(k)[1]["held"] == 0.0
    assert step(k, nu=(np.nan, 0.0, 0.0))[1]["held"] == 1.0


def test_a_held_fix_at_the_origin_is_held():
    """has_fix set and the last fix all zeros (a vehicle and a target at the origin): with the fix missing,
    the errors are those of the held fix (0), not of the truth (x - x_mt = 1.5 m, z = 5 m)."""
    k = vehicle()
    _, values, _ = step(k, state=named(k, has_fix=1.0, started=1.0), nu=(np.nan, np.nan, np.nan))
    assert values["held"] == 1.0
    assert values["z_hat"] == 0.0 and values["e_x"] == 0.0 and values["e_y"] == 0.0
    _, truth, _ = step(k, nu=(np.nan, np.nan, np.nan))  # before any fix: the truth
    assert truth["z_hat"] == 5.0 and truth["e_x"] == 1.5 and truth["e_y"] == -0.5


def test_a_started_filter_goes_on_from_its_stages_whatever_the_last_fix():
    """The reference filter started and resting at 7 m (every stage 7, no feed-through of the law for three
    stages) gives z_r = 7 m, dz_r = 0 (de_z = dz - 0 = 0), even with a last fix of zeros; a filter not
    started restarts at rest at the law (z_r = z_r_law)."""
    k = vehicle()
    assert k.filter.order == 3
    state = named(k, started=1.0, has_fix=1.0, filter0=7.0, filter1=7.0, filter2=7.0)
    _, values, _ = step(k, state=state)
    assert values["z_r"] == 7.0 and values["de_z"] == 0.0
    assert values["z_r_law"] != 7.0
    _, fresh, _ = step(k, state=named(k, filter0=7.0, filter1=7.0, filter2=7.0))  # not started
    assert fresh["z_r"] == fresh["z_r_law"]


def test_the_altitude_bounds_when_the_lateral_command_takes_all_the_thrust():
    """|a_xy| beyond the collective ceiling: sqrt(max(T_max^2 - |a_xy|^2, 0)) = 0, so the ceiling on g + a_z
    is 0 (u_max_z = -g - ddz_r; here ddz_r = a_z since the z move is 0) and the floor is min(lo, hi)."""
    k = vehicle()
    big = 2.0 * k.thrust_max
    _, values, (_, _, a_z) = step(k, a_mt=(big, 0.0, 0.0))
    assert values["u_max_z"] == -k.g - a_z
    assert values["u_min_z"] == values["u_max_z"]  # lo (tilt: |a_x| / tan(theta) - g) is above hi


def test_the_altitude_floor_with_no_collective_floor_and_no_lateral_command():
    """collective_range starting at 0 and a_x = a_y = 0: lo = max(sqrt(0), 0, 0) - g = -g, so
    u_min_z = -g - ddz_r (= -g - a_z with a zero move); the ceiling is T_max - g - ddz_r."""
    k = vehicle("translational.collective_range=[0.0, 0.7]")
    assert k.thrust_min == 0.0
    _, values, (a_x, a_y, a_z) = step(k)
    assert a_x == 0.0 and a_y == 0.0
    assert values["u_min_z"] == -k.g - a_z
    assert values["u_max_z"] == pytest.approx(k.thrust_max - k.g - a_z, rel=1e-15)


def test_anti_windup_with_less_than_1_m_s2_of_lift():
    """g + a_z = 0.5 m/s^2 (the z move brings it there from a filter at rest): a_x = 0.75 tan(theta_max)
    asks for 1.5 times the tilt the lift allows, so the x integral holds; with 2 m/s^2 of lift it
    integrates (ix = Ts e_x)."""
    k = vehicle()

    def run(lift):
        a_x = 0.75 * k.tan_theta
        state, values, (cmd_x, _, a_z) = step(k, a_mt=(a_x, 0.0, 0.0), moves={"z": lift - k.g})
        assert cmd_x == a_x and k.g + a_z == pytest.approx(lift, rel=1e-12)
        return state[0], values["e_x"]

    ix, e_x = run(0.5)
    assert e_x == 1.5 and ix == 0.0
    ix, e_x = run(2.0)
    assert ix == k.Ts * e_x


# --- each loop's deadline and decision rule ------------------------------------------------------------

class _SlowClock:
    """perf_counter_ns advancing one second a call: every solve takes 1 s > the 0.1 s guidance period."""

    def __init__(self):
        self.t = 0

    def perf_counter_ns(self):
        self.t += 1_000_000_000
        return self.t


def _x_needing_a_qp(k, loop):
    """A parameter of ``loop`` whose closed form breaks its input bounds (an error of 100 m)."""
    x = np.array([100.0, 0.0, 0.0, -1.0, 1.0]) if loop != "z" else np.array([-100.0, 0.0, 0.0, -1e9, -1.0, 1.0])
    assert k.loop(loop).needs_qp(x)
    return x


def test_the_exact_solvers_answers_are_never_late(monkeypatch):
    """qp_solver 'exact' (no settings) has no deadline: however long a solve takes, its outcome is its own."""
    k = vehicle()
    monkeypatch.setattr(policy, "time", _SlowClock())
    for loop in ("z", "x", "y"):
        _, status, _, us = k.solve(loop, _x_needing_a_qp(k, loop))
        assert us == 1e6
        assert status in (status_code(QPStatus.OPTIMAL), status_code(QPStatus.SOFTENED)), (loop, status)


def test_another_backends_answers_are_late_after_the_guidance_period(monkeypatch):
    """Any other backend (osqp) has the guidance period as its deadline on every loop: a 1 s solve is LATE
    (and answered by the exact solver)."""
    k = vehicle("translational.qp_solver='osqp'")
    monkeypatch.setattr(policy, "time", _SlowClock())
    for loop in ("z", "x", "y"):
        _, status, _, _ = k.solve(loop, _x_needing_a_qp(k, loop))
        assert status == status_code(QPStatus.LATE), (loop, status)


@pytest.mark.parametrize("rule", ["paper", "horizon"])
def test_each_loop_follows_the_scenarios_decision_rule(rule):
    """§4.2: with the 'paper' rule only the first input (and e(k+1|k)) is checked. The closed form
    E = K x (eq. 51; K the MPC's gain) with the input box around its first move only: the paper rule takes
    it (outcome NONE, u = E_0), the horizon rule sees a later move outside the box and solves the QP."""
    k = vehicle(f"translational.fallback_rule='{rule}'")
    gain = k.z_loop.mpc.gain
    e = np.array([2.0, -1.0, 0.5])
    moves = gain @ e
    assert np.max(np.abs(moves[1:] - moves[0])) > 0.2  # a later move leaves the box below
    box = [moves[0] - 0.1, moves[0] + 0.1]
    for loop, x in (("x", [*e, *box]), ("y", [*e, *box]), ("z", [*e, -1e9, *box])):
        u, status, _, _ = k.solve(loop, x)
        if rule == "paper":
            assert status == NONE and u == pytest.approx(moves[0], rel=1e-12), loop
        else:
            assert status != NONE and box[0] - 1e-9 <= u <= box[1] + 1e-9, loop


# --- the run record ------------------------------------------------------------------------------------

def _fill(logs, j, count, n, nv):
    """Write periods j .. j + count - 1 as an engine does: control row k of vehicle v holds 1000 v + k in
    every column, guidance row j holds 1000 v + j."""
    c, g = logs.control(j, count), logs.guidance(j, count)
    for v in range(nv):
        c[v] = (1000.0 * v + np.arange(j * n, (j + count) * n))[:, None]
        g[v] = (1000.0 * v + np.arange(j, j + count))[:, None]


def _expected(nv, rows, cols):
    return [(1000.0 * v + np.asarray(rows, dtype=float))[:, None] * np.ones(cols) for v in range(nv)]


def test_a_kept_log_is_one_array_for_the_whole_run():
    """stride 1 and no stream: the whole run fits (3000 periods at once, more than a window's 1024)."""
    logs = RunLogs(["a"], n=2, n_c=5999, n_g=3000)
    _fill(logs, 0, 3000, 2, 1)
    logs.done(3000)
    vehicles, paths = logs.close()
    assert paths == {}
    np.testing.assert_array_equal(vehicles["a"].control, _expected(1, range(5999), NC)[0])
    np.testing.assert_array_equal(vehicles["a"].guidance, _expected(1, range(3000), NG)[0])


def test_a_thinned_log_keeps_every_strideth_control_row():
    """stride 2, 5 periods of 3 control steps, 14 steps run: the kept control rows are steps 0, 2, .., 12
    (ceil(14 / 2) = 7 rows); every guidance row is kept."""
    logs = RunLogs(["a", "b"], n=3, n_c=14, n_g=5, stride=2)
    for j in range(5):
        _fill(logs, j, 1, 3, 2)
        logs.done(j + 1)
    vehicles, _ = logs.close()
    for v, name in enumerate("ab"):
        np.testing.assert_array_equal(vehicles[name].control, _expected(2, range(0, 14, 2), NC)[v])
        np.testing.assert_array_equal(vehicles[name].guidance, _expected(2, range(5), NG)[v])


def test_a_streamed_log_is_written_a_window_at_a_time_into_a_new_folder(tmp_path, monkeypatch):
    """A window of 4 periods and a slack of 1 (5 periods): the stream folder is made with its parents; the
    files get their first rows when a period does not fit (the 6th), then every 5 periods, so memory holds
    one window however long the run; closed, they hold every row, and the guidance log reads them."""
    monkeypatch.setattr(RunLogs, "WINDOW", 4)
    folder = tmp_path / "not" / "yet" / "there"
    logs = RunLogs(["a", "b"], n=2, n_c=2 * 23, n_g=23, stream=folder, slack=1)
    seen = []
    for j in range(23):
        _fill(logs, j, 1, 2, 2)
        logs.done(j + 1)
        seen.append(logs.files["guidance.b"].rows)
    assert seen == [0] * 5 + [5] * 5 + [10] * 5 + [15] * 5 + [20] * 3
    vehicles, paths = logs.close()
    assert sorted(p.name for p in folder.iterdir()) == ["control.a.npy", "control.b.npy", "guidance.a.npy",
                                                         "guidance.b.npy"]
    for v, name in enumerate("ab"):
        np.testing.assert_array_equal(np.load(paths[f"control.{name}"]), _expected(2, range(46), NC)[v])
        np.testing.assert_array_equal(vehicles[name].guidance_column("t"), 1000.0 * v + np.arange(23))


def test_rows_written_past_the_last_final_period_survive_the_window_being_emptied(tmp_path, monkeypatch):
    """An engine may write ``slack`` periods past the final ones (the compiled engine's chunk): periods 0-6
    written in one chunk, only 0-3 final, then the window emptied by the next chunk's request (8-9): 4-6
    keep their rows and become final later. Kept (thinned) and streamed logs alike."""
    monkeypatch.setattr(RunLogs, "WINDOW", 4)
    for stride, stream in ((2, None), (1, tmp_path / "s")):
        logs = RunLogs(["a", "b"], n=2, n_c=20, n_g=10, stride=stride, stream=stream, slack=3)
        _fill(logs, 0, 7, 2, 2)
        logs.done(4)
        c = logs.control(7, 3)  # does not fit: the window is emptied of periods 0-3 first
        assert logs.base == 4 and c.shape == (2, 6, NC)
        _fill(logs, 7, 3, 2, 2)
        logs.done(10)
        vehicles, _ = logs.close()
        for v, name in enumerate("ab"):
            np.testing.assert_array_equal(vehicles[name].control, _expected(2, range(0, 20, stride), NC)[v])
            np.testing.assert_array_equal(vehicles[name].guidance_rows(0, 10), _expected(2, range(10), NG)[v])


@pytest.mark.parametrize("stride", [1, 2])
def test_writes_outside_the_window_are_refused_by_name(stride, monkeypatch):
    """Nothing final: a kept log's window is the run plus the slack (6 + 1 periods), a thinned one's a
    window plus the slack (4 + 1): periods past it, or before the window, raise IndexError naming them."""
    monkeypatch.setattr(RunLogs, "WINDOW", 4)
    logs = RunLogs(["a"], n=1, n_c=6, n_g=6, stride=stride, slack=1)
    room = 7 if stride == 1 else 5
    assert logs.guidance(0, room).shape == (1, room, NG)  # the whole window, exactly
    assert logs.guidance(room - 2, 2).shape == (1, 2, NG)
    with pytest.raises(IndexError, match=rf"^periods {room - 1}\.\.{room + 1} are outside the log's window$"):
        logs.guidance(room - 1, 3)
    with pytest.raises(IndexError, match=rf"^periods 1\.\.{room} are outside the log's window$"):
        logs.control(1, room)
    if stride == 2:  # periods already moved out of the window
        _fill(logs, 0, 5, 1, 1)
        logs.done(3)
        logs.guidance(5, 2)  # empties periods 0-2
        assert logs.base == 3
        with pytest.raises(IndexError, match=r"^periods 2\.\.2 are outside the log's window$"):
            logs.guidance(2, 1)


def test_rows_of_any_dtype_are_stored_as_float64(tmp_path):
    f = ChunkedNpy(tmp_path / "log.npy", 3)
    f.append(np.arange(6).reshape(2, 3))  # int64
    f.append(np.array([[0.5, -1.25, 3.0]], dtype=np.float32))
    f.append(np.array([[True, False, True]]))
    f.close()
    back = np.load(tmp_path / "log.npy")
    assert back.dtype == np.float64
    np.testing.assert_array_equal(back, [[0, 1, 2], [3, 4, 5], [0.5, -1.25, 3.0], [1, 0, 1]])


def test_a_streamed_log_with_no_rows_reads_as_zero_rows_of_its_columns(tmp_path):
    ChunkedNpy(tmp_path / "g.npy", NG).close()
    assert _mapped(tmp_path / "g.npy").shape == (0, NG)
    logs = RunLogs(["a"], n=2, n_c=10, n_g=5, stream=tmp_path / "s")
    vehicles, _ = logs.close()  # stopped before its first period
    log = vehicles["a"]
    assert log.guidance.shape == (0, NG) and log.control.shape == (0, NC)
    assert log.guidance_column("t").shape == (0,) and log.guidance_rows(0, 5).shape == (0, NG)


@pytest.mark.parametrize("version", [(1, 0), (2, 0)])
def test_streamed_reads_accept_both_npy_header_versions(tmp_path, version):
    a = np.arange(40.0).reshape(10, 4) / 3
    with open(tmp_path / "v.npy", "wb") as f:
        np.lib.format.write_array(f, a, version=version)
    np.testing.assert_array_equal(read_rows(tmp_path / "v.npy", 2, 7), a[2:7])
    blocks = list(read_blocks(tmp_path / "v.npy", 1, 10, rows=4))
    assert [s for s, _ in blocks] == [0, 4, 8]
    np.testing.assert_array_equal(np.vstack([b for _, b in blocks]), a[1:])


def _streamed_log(tmp_path, rows):
    f = ChunkedNpy(tmp_path / "guidance.npy", NG)
    f.append(rows)
    f.close()
    path = tmp_path / "guidance.npy"
    return VehicleLog(np.empty((0, NC)), _mapped(path), {"guidance": path})


def test_a_streamed_logs_reads_are_copies(tmp_path):
    """VehicleLog: a streamed guidance log is read from its file in blocks into new arrays ("a copy when it
    is streamed"): the caller may write into them, and the log is unchanged."""
    g = np.arange(5.0 * NG).reshape(5, NG)
    log = _streamed_log(tmp_path, g)
    col = log.guidance_column("e_x")
    np.testing.assert_array_equal(col, g[:, GUIDANCE_COLUMNS.index("e_x")])
    col[:] = -1.0
    rows = log.guidance_rows(1, 4)
    np.testing.assert_array_equal(rows, g[1:4])
    rows[:] = -1.0
    np.testing.assert_array_equal(log.guidance_column("e_x"), g[:, GUIDANCE_COLUMNS.index("e_x")])
    np.testing.assert_array_equal(log.guidance_rows(0, 5), g)


def _result(vehicles, steps=0, stride=1):
    # control_at and guidance_frame read the vehicles' logs only (no scenario or exogenous sequences)
    return SimResult(scenario=None, exo=None, vehicles=vehicles, steps=steps, sim_wall_s=0.0, log_stride=stride)


def test_control_rows_at_float_step_numbers_of_a_thinned_streamed_run(tmp_path):
    """Steps computed as floats index as integers (as SimResult.logged): steps the thinned log does not keep
    are read from the streamed full-rate file."""
    full = np.arange(10.0 * NC).reshape(10, NC)
    f = ChunkedNpy(tmp_path / "control.npy", NC)
    f.append(full)
    f.close()
    log = VehicleLog(full[::2].copy(), np.empty((0, NG)), {"control": tmp_path / "control.npy"})
    res = _result({"a": log}, steps=10, stride=2)
    np.testing.assert_array_equal(res.control_at("a", np.array([3.0, 4.0, 7.0])), full[[3, 4, 7]])
    np.testing.assert_array_equal(res.control_at("a", np.array([2.0, 6.0])), full[[2, 6]])


def test_control_rows_at_kept_steps_come_from_memory(tmp_path):
    """Steps the thinned log keeps are its rows (SimResult.control_at: "from the kept log"): the streamed
    file is read only for the others, so with it gone the kept steps are still there, the others not."""
    full = np.arange(10.0 * NC).reshape(10, NC)
    f = ChunkedNpy(tmp_path / "control.npy", NC)
    f.append(full)
    f.close()
    log = VehicleLog(full[::2].copy(), np.empty((0, NG)), {"control": tmp_path / "control.npy"})
    res = _result({"a": log}, steps=10, stride=2)
    (tmp_path / "control.npy").unlink()
    np.testing.assert_array_equal(res.control_at("a", [0, 4, 8]), full[[0, 4, 8]])
    assert res.control_at("a", []).shape == (0, NC)
    with pytest.raises(FileNotFoundError):
        res.control_at("a", [0, 3])


def test_a_guidance_frame_has_every_row_of_a_log_longer_than_its_columns():
    g = np.arange(40.0 * NG).reshape(40, NG)  # 40 rows > 32 columns
    frame = _result({"proposed": VehicleLog(np.empty((0, NC)), g)}).guidance_frame()
    assert frame.shape == (40, NG)
    np.testing.assert_array_equal(frame.to_numpy(), g)


def test_qp_outcomes_count_the_known_codes_only():
    """Codes outside 0 .. len(QPStatus) - 1 (a negative one, one past the last, NaN) are not outcomes."""
    g = np.zeros((8, NG))
    g[:, GUIDANCE_COLUMNS.index("qp_status_x")] = [-1.0, 0.0, 1.0, 1.0, np.nan, len(QPStatus),
                                                   QPStatus.LATE.code, 0.0]
    counts = VehicleLog(np.empty((0, NC)), g).qp_outcomes("x")
    assert counts == {s: {QPStatus.NONE: 2, QPStatus.OPTIMAL: 2, QPStatus.LATE: 1}.get(s, 0) for s in QPStatus}
