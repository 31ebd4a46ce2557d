"""No SIGINT is given back where no library took one (a reviewer's findings on round nine's fix).

tests/test_library_sigint.py interrupts every solve, so it could not see a SIGINT sent where nobody pressed
Ctrl-C: here every backend that gives one back solves normally and nothing is raised or recorded; a
``casadi:osqp`` error of another cause after an interrupted solve (whose stats still say "interrupted")
gives nothing back; ECOS's own handler, which ECOS leaves installed after an OUTCONE exit, is replaced by
Python's again; and a SIGINT given back from another thread reaches the main thread at once.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
import warnings

import numpy as np
import pytest

from gmt_mpc import stops
from gmt_mpc.qp.registry import available, make_backend
from tests.test_library_sigint import _c_handler
from tests.test_library_sigint import _dense_qp as _qp

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="reads the C handler with Linux's sigaction")

GIVING_BACK = ("osqp", "qpsolvers:osqp", "qpsolvers:scs", "qpsolvers:ecos", "casadi:osqp")


@pytest.fixture
def python_handler():
    """Python's default SIGINT handler, whatever the process inherited (a background run ignores SIGINT)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


@pytest.mark.parametrize("name", GIVING_BACK)
def test_a_normal_solve_gives_nothing_back(name, python_handler):
    if name not in available():
        pytest.skip(f"{name} is not installed here")
    backend = make_backend(name, _qp(6))
    try:
        with stops.stopping_on_signals(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for seed in range(3):
                backend.solve(np.ones(1) * (1 + seed))
            time.sleep(0.05)  # a signal sent would have been handled by now
            assert stops.stops_received() == 0
        for _ in range(3):
            backend.solve(np.ones(1))  # Python's default handler: no KeyboardInterrupt either
    except KeyboardInterrupt:  # a test failure, not the end of the session
        pytest.fail("a SIGINT was given back after a solve no Ctrl-C interrupted")


def test_a_casadi_osqp_error_of_another_cause_gives_nothing_back():
    if "casadi:osqp" not in available():
        pytest.skip("casadi:osqp is not installed here")
    backend = make_backend("casadi:osqp", _qp(100), {"osqp": {"eps_abs": 1e-14, "eps_rel": 1e-14,
                                                              "max_iter": 10**6, "check_termination": 0}})
    calls: list[int] = []
    old = signal.signal(signal.SIGINT, lambda signum, _frame: calls.append(signum))  # a handler that goes on
    try:
        sender = subprocess.Popen(["sh", "-c", f"sleep 0.4; kill -INT {os.getpid()}"])
        with pytest.raises(RuntimeError):  # the interrupted solve (its SIGINT given back to the handler)
            backend.solve(np.ones(1))
        sender.wait()
        assert calls == [signal.SIGINT]
        assert backend._buf.stats()["return_status"] == "interrupted"
        with pytest.raises(RuntimeError, match=r"(?i)ill-posed|nan"):  # a NaN parameter: not a stop
            backend.solve(np.array([np.nan]))
        time.sleep(0.05)
        assert calls == [signal.SIGINT]
    finally:
        signal.signal(signal.SIGINT, old)


def test_ecos_leaves_pythons_handler_in_place_after_an_outcone_exit(python_handler):
    """The QP of tests/test_library_sigint.py with ECOS's tolerances out of reach ends OUTCONE (exit -3), an
    exit that returns without removing ECOS's handler; the adapter installs Python's again."""
    if "qpsolvers:ecos" not in available():
        pytest.skip("qpsolvers:ecos is not installed here")
    settings = {"abstol": 1e-14, "reltol": 1e-14, "feastol": 1e-14, "abstol_inacc": 1e-14, "reltol_inacc": 1e-14,
                "feastol_inacc": 1e-14, "max_iters": 10**6}
    python = _c_handler()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        backend = make_backend("qpsolvers:ecos", _qp(300), settings)
        res = backend.solve(np.ones(1))
    assert res.message == "not found"
    assert _c_handler() == python
    with pytest.raises(KeyboardInterrupt):  # a later Ctrl-C is Python's
        signal.raise_signal(signal.SIGINT)


def test_a_sigint_given_back_on_another_thread_reaches_the_main_thread_at_once(python_handler):
    """A task on a worker thread gives a SIGINT back and goes on for 3 s; the main thread waits for it. The
    signal must cut the wait short (sent to the worker's own thread, it was seen only when the task ended)."""
    done = threading.Event()

    def task() -> None:
        stops.retake_sigint()
        time.sleep(3.0)
        done.set()

    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        threading.Thread(target=task, daemon=True).start()
        done.wait(10.0)
    assert time.perf_counter() - t0 < 2.0
