"""sim/loop.py's simulate: what the second part of sim-loop's round-seven sample found untested (a file of its
own: mutmut 3.10 retries every verdict of the functions an edited test file covered, so a test file is not
edited once its tests have run under mutmut)."""

import pytest

from gmt_mpc import config
from gmt_mpc.sim.loop import simulate


def test_simulate_checks_memory_for_the_logs_as_the_run_keeps_them(tmp_path, monkeypatch):
    """A machine with room for a run's logs thinned and streamed, not for all of them in memory: simulate with
    --stream and --log-rate runs (the check counts the logs it keeps); without them it is refused, naming
    duration_s (memory.estimate's two totals, the machine's memory set between them)."""
    from gmt_mpc import memory
    from gmt_mpc.errors import ConfigError

    sc = config.load("paper-nominal", ["duration_s=20"])
    full = sum(b for b, _ in memory.estimate(sc).values())
    kept = sum(b for b, _ in memory.estimate(sc, memory.Logs(stride=100, streamed=True)).values())
    assert kept < full / 2
    monkeypatch.setattr(memory, "available", lambda: (kept + full) / 2)
    res = simulate(sc, progress=False, log_rate_hz=1.0, stream=tmp_path / "logs")
    assert res.log_stride == 100 and res.notes == [
        "the control-rate figures are over 1 in 100 control steps (1 Hz, --log-rate), not every step; the "
        "full-rate series is in control.<vehicle>.npy"]
    with pytest.raises(ConfigError, match=r"^duration_s \(20\.0\): the logs of 2e\+03 control steps"):
        simulate(sc, progress=False)


def test_a_thinned_run_in_memory_says_so_without_pointing_at_files():
    res = simulate(config.load("paper-nominal", ["duration_s=1"]), progress=False, log_rate_hz=10.0)
    assert res.notes == ["the control-rate figures are over 1 in 10 control steps (10 Hz, --log-rate), not every "
                         "step"]


def test_the_progress_bar_leaves_no_line_behind():
    from gmt_mpc.sim.loop import _progress_bar

    bar = _progress_bar(10, True)
    assert bar is not None and bar.leave is False and bar.total == 10
    bar.close()


def test_bad_engines_and_log_rates_are_named_exactly():
    from gmt_mpc.errors import ParameterError
    from gmt_mpc.sim.loop import choose_engine, log_stride

    sc = config.load("paper-nominal", ["duration_s=1"])
    with pytest.raises(ParameterError, match=r"^engine \('nosuch'\) must be one of 'auto', 'compiled', 'python', "
                                             r"'stepwise'$"):
        choose_engine(sc, "nosuch")
    with pytest.raises(ParameterError, match=r"^log_rate_hz \(3\.0\) must be rates\.control_hz \(100\.0\) divided by "
                                             r"a whole number \(e\.g\. 100, 50, 25, 20, 10 Hz\)$"):
        log_stride(sc, 3.0)


def test_the_thread_count_follows_the_cpu_affinity_and_accepts_one(monkeypatch):
    """No $GMT_MPC_THREADS: the cores this process may run on (its affinity, as under taskset), not the machine's;
    GMT_MPC_THREADS=1 is a valid request (one thread, as in sweep workers)."""
    import os

    from gmt_mpc.sim import compiled

    monkeypatch.delenv(compiled.THREADS_VARIABLE, raising=False)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {3})
    monkeypatch.setattr(os, "cpu_count", lambda: 8)
    assert compiled.threads() == 1
    monkeypatch.setenv(compiled.THREADS_VARIABLE, "1")
    assert compiled.threads() == 1
    monkeypatch.setenv(compiled.THREADS_VARIABLE, "2")
    assert compiled.threads() == 2


def test_a_sine_acceleration_error_by_hand():
    """sensors.accel_error_mode = "sine": accel_error_mps2 * sin(2 pi t / accel_error_period_s) at each guidance
    step t = j / guidance_hz (schema.Sensors)."""
    import numpy as np

    from gmt_mpc.sim.exogenous import generate

    exo = generate(config.load("paper-nominal", ["duration_s=3", "sensors.accel_error_mode='sine'",
                                                 "sensors.accel_error_period_s=2.0"]))
    t = np.arange(30) * 0.1
    np.testing.assert_allclose(exo.accel_error, np.sin(np.pi * t)[:, None] * np.array([-0.5, -0.4, 0.1]),
                               rtol=0.0, atol=1e-15)


def test_rows_across_a_block_boundary_are_the_runs_rows():
    """Exogenous.rows(k0, k1) has the k1 - k0 + 1 target rows of steps k0..k1, wherever the blocks of
    BLOCK_STEPS steps begin and end, each the row target_at gives for its step (read from its block alone)."""
    import numpy as np

    from gmt_mpc.sim.exogenous import BLOCK_STEPS, generate

    exo = generate(config.load("paper-nominal", ["duration_s=700", "target.velocity_mps=[1.0, 0.5]"]))
    assert exo.n_c > 2 * BLOCK_STEPS
    for k0, k1 in ((BLOCK_STEPS - 5, BLOCK_STEPS), (BLOCK_STEPS - 5, 2 * BLOCK_STEPS), (0, 2 * BLOCK_STEPS + 3),
                   (BLOCK_STEPS, BLOCK_STEPS + 1), (2 * BLOCK_STEPS, exo.n_c)):
        rows = exo.rows(k0, k1)
        assert rows.target.shape[0] == rows.t.shape[0] == k1 - k0 + 1 and rows.w.shape[0] == k1 - k0
        np.testing.assert_array_equal(rows.target, exo.target_at(np.arange(k0, k1 + 1)))
        np.testing.assert_array_equal(rows.t, np.arange(k0, k1 + 1) * 0.01)


def test_ctrl_c_while_the_logs_are_closed_keeps_the_whole_run_and_says_when(monkeypatch):
    """A SIGINT as RunLogs.close starts is held until the logs are whole (deferred_signals), then the result is
    marked interrupted at the run's end, with every row. Under stopping_on_signals, as the CLI runs: a process
    started in the background inherits SIGINT ignored (mutmut's runs here), and then a held signal is
    delivered to that disposition, as it should be."""
    from gmt_mpc import stops
    from gmt_mpc.sim import record
    from tests.test_interrupted_streams import _signal_on

    _signal_on(monkeypatch, record.RunLogs, "close", 1)
    with stops.stopping_on_signals():
        res = simulate(config.load("paper-nominal", ["duration_s=1"]), progress=False, engine="python")
    assert res.interrupted and res.steps == 100
    assert res.notes == ["interrupted at t = 1.00 s, as the logs were closed; logs kept up to there"]
    assert all(v.control.shape[0] == 100 for v in res.vehicles.values())


def test_a_loop_with_too_many_regions_is_left_to_python_and_flies_the_same(monkeypatch):
    """A QP with more than MAX_REGIONS candidate sets gets no explicit law in the graph: its loop Function
    answers (NaN, not ok) for every parameter, so Python settles each call, and the compiled engine's run is
    still the python engine's (MAX_REGIONS set to 1 so that the constrained scenario's QPs all exceed it)."""
    import numpy as np

    from gmt_mpc.sim import compiled
    from tests.conftest import LOW_START

    sc = config.load("constrained", ["duration_s=1", *LOW_START])  # 1 m up: the altitude QP from the first steps
    monkeypatch.setattr(compiled, "MAX_REGIONS", 1)
    monkeypatch.setattr(compiled, "_ENGINES", {})  # a graph built under the smaller limit
    loop = compiled.engine(sc).guid[0].loop("z")
    fn = compiled._enumeration(loop)
    e_a, ok = (float(o) for o in fn(np.array([0.3, -0.1, 0.05, -2.0, 0.5, 0.5])))
    assert np.isnan(e_a) and ok == 0.0
    a = simulate(sc, progress=False, engine="compiled")
    b = simulate(sc, progress=False, engine="python")
    assert a.python_qp_steps > 0
    for v in a.vehicles:
        np.testing.assert_allclose(a.vehicles[v].control, b.vehicles[v].control, rtol=0.0, atol=1e-9)


def test_each_missing_compiler_warns_once_for_its_own_reason(monkeypatch, tmp_path):
    """No such compiler: a CompileWarning naming the variable and its value, once per reason, so a second,
    different request warns again (without the record of warnings being reset)."""
    import warnings

    from gmt_mpc.errors import CompileWarning
    from gmt_mpc.sim import jit
    from tests.test_jit_cache import _tiny

    monkeypatch.setenv("GMT_MPC_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(jit, "_WARNED", set())
    monkeypatch.delenv("CC", raising=False)
    said = []
    for var, value in (("GMT_MPC_CC", "nosuchcc"), ("GMT_MPC_CC", "nosuchcc"), ("GMT_MPC_CC", "othercc")):
        monkeypatch.setenv(var, value)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            assert jit.compiled(_tiny(2.0))[1] is None
        said.append([str(w.message).split(";")[0] for w in caught if w.category is CompileWarning])
    assert said == [["GMT_MPC_CC=nosuchcc: no such C compiler on the path"], [],
                    ["GMT_MPC_CC=othercc: no such C compiler on the path"]]
