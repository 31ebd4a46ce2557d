"""The compiled library's chunk driver (``<period>_drive``, run with ctypes) and the vehicles' threads.

The driver replaces CasADi's mapaccum in the compiled library: it must give the run the mapaccum gives in
CasADi's virtual machine, also when it stops at a period that raises the alert (a QP Python solves), and
the vehicles' chunks on threads must give the run made on one thread, bit for bit.
"""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from gmt_mpc import cli, config
from gmt_mpc.sim import compiled, jit
from gmt_mpc.sim.loop import simulate
from gmt_mpc.sim.record import GUIDANCE_COLUMNS

QP_US = GUIDANCE_COLUMNS.index("qp_us")


def _run(sc: config.Scenario, monkeypatch: pytest.MonkeyPatch, cc: bool, threads: int):
    """``sc`` on the compiled engine, with the library (``cc``) or in CasADi's virtual machine."""
    if cc:
        monkeypatch.delenv("GMT_MPC_CC", raising=False)
    else:
        monkeypatch.setenv("GMT_MPC_CC", "none")
    monkeypatch.setenv("GMT_MPC_THREADS", str(threads))
    monkeypatch.setattr(compiled, "_ENGINES", {})  # built again, compiled or not
    res = simulate(sc, progress=False, engine="compiled")
    assert res.compiled_c is cc
    return res


def _same(a, b) -> None:
    assert (a.steps, a.python_qp_steps, a.diverged_at_s) == (b.steps, b.python_qp_steps, b.diverged_at_s)
    for v in a.vehicles:
        assert np.array_equal(a.vehicles[v].control, b.vehicles[v].control, equal_nan=True), v
        assert np.array_equal(np.delete(a.vehicles[v].guidance, QP_US, 1), np.delete(b.vehicles[v].guidance, QP_US, 1),
                              equal_nan=True), v
        assert np.array_equal(a.qp_calls[v], b.qp_calls[v]), v


@pytest.mark.parametrize("name, duration", [("paper-nominal", 20.0), ("constrained", 120.0)])
def test_the_driver_on_threads_gives_the_virtual_machines_run(name, duration, monkeypatch):
    """``constrained`` has QPs only Python settles: the driver stops at them mid-chunk, and the run goes on
    from there, as after the virtual machine's whole chunk."""
    monkeypatch.delenv("GMT_MPC_CC", raising=False)
    if jit.compiler() is None:
        pytest.skip("no C compiler")
    sc = config.load(name, [f"duration_s={duration}"])
    vm = _run(sc, monkeypatch, cc=False, threads=1)
    one = _run(sc, monkeypatch, cc=True, threads=1)
    two = _run(sc, monkeypatch, cc=True, threads=2)
    _same(one, two)
    if name == "constrained":
        assert vm.python_qp_steps > 0  # the driver did stop at an alert
    assert (vm.steps, vm.python_qp_steps) == (one.steps, one.python_qp_steps)
    for v in vm.vehicles:  # the C compiler's arithmetic against CasADi's: the same operations
        np.testing.assert_allclose(one.vehicles[v].control, vm.vehicles[v].control, rtol=1e-12, atol=1e-12)


def test_an_interruption_waits_for_the_other_vehicles_chunk():
    """Ctrl-C in the first vehicle's chunk: the second vehicle's, on another thread, is finished before the
    interruption goes on (nothing still writes into the logs that are then saved)."""
    done = threading.Event()

    def first() -> None:
        raise KeyboardInterrupt

    def second() -> None:
        time.sleep(0.2)
        done.set()

    with ThreadPoolExecutor(1) as pool:
        with pytest.raises(KeyboardInterrupt):
            compiled._together([first, second], pool)  # type: ignore[list-item]
        assert done.is_set()  # inside the pool's block: its exit would wait for the thread itself


def test_an_error_on_a_vehicles_thread_is_raised():
    def fine() -> None:
        pass

    def broken() -> None:
        raise RuntimeError("vehicle 1")

    with ThreadPoolExecutor(1) as pool, pytest.raises(RuntimeError, match="vehicle 1"):
        compiled._together([fine, broken], pool)  # type: ignore[list-item]


@pytest.mark.parametrize("command", [["run", "--engine", "python"], ["run"], ["sweep", "--workers", "2"]])
@pytest.mark.parametrize("value", ["0", "two", "-1", "1.5", "\u00b2"])
def test_a_bad_thread_count_is_a_one_line_error(command, value, monkeypatch, capsys, tmp_path):
    """For every engine, and for a sweep before its first run (whose workers would use one thread anyway)."""
    monkeypatch.setenv("GMT_MPC_THREADS", value)
    args = [*command, "--set", "duration_s=1", "--quiet", "--out", str(tmp_path / "out")]
    if command[0] == "run":
        args.append("--no-plots")
    else:
        args += ["--grid", "seed=0,1"]
    assert cli.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"GMT_MPC_THREADS ({value!r}) must be a whole number >= 1" in err
    assert not (tmp_path / "out").exists()


def test_thread_count_default_is_the_cores_available(monkeypatch):
    import os

    monkeypatch.delenv("GMT_MPC_THREADS", raising=False)
    assert compiled.threads() == len(os.sched_getaffinity(0))
    monkeypatch.setenv("GMT_MPC_THREADS", "3")
    assert compiled.threads() == 3


def test_a_forked_child_gets_threads_of_its_own(monkeypatch):
    """A process forked after a run (a worker of the user's own pool) must not wait on its parent's threads,
    which it does not have."""
    import multiprocessing

    monkeypatch.setenv("GMT_MPC_THREADS", "2")
    # two vehicles' periods (never called here) and a library: a pool is made only for a library
    eng = compiled.Engine([None, None], [], compiled.PeriodLayout(1, 1, 1), [], Path("library"), 0.0, 0.0)
    parent = eng.pool()
    assert parent is not None and eng.pool() is parent

    def child(q):
        pool = eng.pool()
        q.put((pool is not parent, pool.submit(lambda: 41 + 1).result(timeout=10)))

    ctx = multiprocessing.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=child, args=(q,))
    p.start()
    p.join(30)
    assert q.get(timeout=5) == (True, 42)


def test_the_driver_stops_after_the_first_alert_and_writes_in_place(tmp_path, monkeypatch):
    """A toy period (``x -> x + u``, the alert when ``x`` reaches 3) through the compiled driver: the periods up
    to the alert as CasADi's mapaccum gives them, and nothing written after it (the rows keep what was there)."""
    import casadi as ca

    monkeypatch.delenv("GMT_MPC_CC", raising=False)
    if jit.compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("GMT_MPC_CACHE", str(tmp_path))
    x, u = ca.MX.sym("x", 2), ca.MX.sym("u", 1)
    new = x + ca.vertcat(u, 2 * u)
    toy = ca.Function("toy_period", [x, u], [new, 10 * new, ca.vertcat(new[0] >= 3, new[1])])
    (_,), binary, _ = jit.compiled(toy, extra=compiled._driver_source(toy))
    assert binary is not None
    chunk = toy.mapaccum("toy_period_chunk", compiled.CHUNK)
    call = compiled._Call(chunk, binary)
    call.args[0][:] = [0.0, 0.0]
    call.args[1][:] = 1.0
    for r in call.res:
        r[:] = -7.0
    call()
    want = [np.asarray(o).ravel(order="F") for o in chunk(call.args[0], call.args[1].reshape(1, -1))]
    for got, full, size in zip(call.res, want, (2, 2, 2), strict=True):
        np.testing.assert_array_equal(got[:3 * size], full[:3 * size])  # periods 0, 1, 2 (the alert: x = 3)
        assert (got[3 * size:] == -7.0).all()  # not one period after the alert
    call.args[1][:] = 0.01  # no alert within the chunk (x reaches 1.28): every period
    call()
    want = [np.asarray(o).ravel(order="F") for o in chunk(call.args[0], call.args[1].reshape(1, -1))]
    for got, full in zip(call.res, want, strict=True):
        np.testing.assert_array_equal(got, full)


def test_a_buffer_too_short_for_the_driver_is_refused():
    """The driver writes where it is pointed, without CasADi's size check: a short array is an error."""
    import casadi as ca

    x = ca.MX.sym("x", 3)
    call = compiled._Call(ca.Function("f", [x], [2 * x]))
    with pytest.raises(compiled.SimulationError, match="at least 3 numbers"):
        call.point_res(0, np.zeros(2))
    with pytest.raises(compiled.SimulationError, match="float64"):
        call.point(0, np.zeros(3, dtype=np.float32))


def test_the_engine_keeps_no_run_logs_alive(monkeypatch):
    """The engine lives for the process; the logs its calls pointed at must go with the run's result."""
    import gc
    import weakref

    monkeypatch.delenv("GMT_MPC_CC", raising=False)
    if jit.compiler() is None:
        pytest.skip("no C compiler")
    sc = config.load("paper-nominal", ["duration_s=20"])
    res = _run(sc, monkeypatch, cc=True, threads=2)
    logs = [weakref.ref(res.vehicles[v].control.base) for v in res.vehicles]
    assert all(ref() is not None for ref in logs)
    del res
    gc.collect()
    assert all(ref() is None for ref in logs)
