"""A Ctrl-C that a C library takes with its own handler is a stop (round eight's open finding).

OSQP, SCS and ECOS install a SIGINT handler for the length of a solve (``sigaction``), end the solve early
when the signal arrives, and report it only in their status; Python's handler never runs, and the fallback
policy answered the failed solve with the exact solver: the run went on. Each test sends SIGINT only once
the library's handler is in place (read back with ``sigaction``), so the signal is the library's, never
Python's; unfixed, no KeyboardInterrupt comes out. The solves are made long (tolerances no solver reaches).
"""

from __future__ import annotations

import ctypes
import math
import os
import signal
import subprocess
import sys
import time
import traceback
from collections.abc import Callable

import numpy as np
import pytest

from gmt_mpc import stops
from gmt_mpc.qp import ParametricQP, QPStatus
from gmt_mpc.qp.registry import available, make_backend

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="reads the C handler with Linux's sigaction")

_LIBC = ctypes.CDLL(None, use_errno=True)


def _c_handler() -> int:
    """The address of SIGINT's C-level handler now (the first field of ``struct sigaction``)."""
    buf = ctypes.create_string_buffer(512)
    assert _LIBC.sigaction(signal.SIGINT, None, buf) == 0
    return ctypes.c_void_p.from_buffer(buf).value or 0


def _interrupted(call: Callable[[], object], delay_s: float = 0.4, attempts: int = 3) -> tuple[BaseException, float]:
    """``call()`` with a SIGINT sent to this process ``delay_s`` after it starts, by another process (SCS and
    ECOS keep the GIL while they solve, so no thread of this one could send it): ``(the KeyboardInterrupt,
    seconds from the signal to its raise)``. A signal that lands outside the library (Python's own
    KeyboardInterrupt, not given back; the machine was slow) is tried again with twice the delay. Fails if
    ``call()`` returns: the stop was lost."""
    python = _c_handler()
    for _ in range(attempts):
        sender = subprocess.Popen(["sh", "-c", f"sleep {delay_s}; kill -INT {os.getpid()}"])
        t_sent = time.perf_counter() + delay_s
        try:
            call()
        except KeyboardInterrupt as exc:
            sender.wait()
            if _given_back(exc):
                assert _c_handler() == python  # the library gave the handler back
                return exc, time.perf_counter() - t_sent
            delay_s *= 2
            continue
        sender.wait()
        time.sleep(0.05)  # a signal Python itself took would have been raised by now
        pytest.fail("the solve returned: the library took the Ctrl-C and the stop was lost")
    pytest.fail(f"the SIGINT never landed inside the library in {attempts} tries")


def _dense_qp(n: int, seed: int = 0) -> ParametricQP:
    """A random strictly convex QP of ``n`` inputs and ``2 n`` general rows, one parameter (x = [1])."""
    rng = np.random.default_rng(seed)
    m = rng.standard_normal((n, n))
    return ParametricQP(m @ m.T + 1e-3 * np.eye(n), rng.standard_normal((2 * n, n)),
                        rng.standard_normal((n, 1)), rng.random((2 * n, 1)))


OSQP_LONG = {"eps_abs": 1e-14, "eps_rel": 1e-14, "max_iter": 10**9, "check_termination": 0}
#: (backend, QP size, settings that make its solve last far longer than the signal's delay)
LONG_SOLVES = [
    ("osqp", 100, OSQP_LONG),
    ("qpsolvers:osqp", 100, OSQP_LONG),
    ("qpsolvers:scs", 100, {"eps_abs": 0.0, "eps_rel": 0.0, "eps_infeas": 0.0, "max_iters": 10**7}),
    ("qpsolvers:ecos", 300, {"abstol": 1e-14, "reltol": 1e-14, "feastol": 1e-14, "abstol_inacc": 1e-14,
                             "reltol_inacc": 1e-14, "feastol_inacc": 1e-14, "max_iters": 10**6}),
    ("casadi:osqp", 100, {"osqp": OSQP_LONG}),
]


def _given_back(exc: BaseException) -> bool:
    """Whether the KeyboardInterrupt came from :func:`gmt_mpc.stops.retake_sigint` (the library's signal)."""
    return any(frame.name == "retake_sigint" for frame in traceback.extract_tb(exc.__traceback__))


@pytest.mark.parametrize(("name", "n", "settings"), LONG_SOLVES, ids=[s[0] for s in LONG_SOLVES])
def test_a_ctrl_c_a_library_took_is_a_recorded_stop(name, n, settings):
    if name not in available():
        pytest.skip(f"{name} is not installed here")
    backend = make_backend(name, _dense_qp(n), settings)
    with stops.stopping_on_signals():
        _, late_s = _interrupted(lambda: backend.solve(np.ones(1)))
        assert stops.stop_requested() == signal.SIGINT and stops.stops_received() >= 1  # recorded
    assert late_s < 10.0  # the library ended its solve at the signal (it would run for minutes)


def test_under_pythons_default_handler_it_is_a_keyboard_interrupt():
    """Outside the command (a library user's script): what Python's default handler gives, no record."""
    backend = make_backend("osqp", _dense_qp(100), OSQP_LONG)
    old = signal.signal(signal.SIGINT, signal.default_int_handler)  # a background process inherits SIG_IGN
    try:
        _interrupted(lambda: backend.solve(np.ones(1)))
    finally:
        signal.signal(signal.SIGINT, old)
    assert stops.stops_received() == 0


def test_an_ignored_sigint_stays_ignored():
    """A process that ignores SIGINT (a sweep's worker; a job a script starts with ``&``): the interrupted solve
    is a failed answer (a cap of 10^6 iterations, about 40 s here, should the signal miss the solve)."""
    backend = make_backend("osqp", _dense_qp(100), dict(OSQP_LONG, max_iter=10**6))
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        sender = subprocess.Popen(["sh", "-c", f"sleep 0.4; kill -INT {os.getpid()}"])
        res = backend.solve(np.ones(1))
        sender.wait()
    finally:
        signal.signal(signal.SIGINT, old)
    assert res.status == QPStatus.FAILED and res.message == "interrupted"


def test_a_ctrl_c_osqp_took_in_the_real_time_iteration_stops_the_nmpc_step():
    """``sqp-rti:osqp``: CasADi's OSQP plugin raises on the interrupted QP; the step stops, no fallback."""
    from gmt_mpc.nmpc import solver as nsolver
    from gmt_mpc.nmpc.ocp import FovOCP, InputLimits

    if "osqp" not in nsolver.casadi_backend.installed():
        pytest.skip("CasADi's osqp plugin does not load here")
    tan = math.tan(math.radians(30))
    ocp = FovOCP(0.1, 20, (30.0, 10.0, 30.0), (30.0, 10.0, 0.0), 1.0, (tan, tan), (0.415, 0.415),
                 InputLimits(3.9, 15.7, 0.4, 0.4), 9.81, 1e4)
    s = nsolver.NMPCSolver(ocp, "sqp-rti:osqp", {"osqp": OSQP_LONG}, math.inf, 200, 1e-10, fallback=["ipopt"])
    far = np.array([0.9, -0.5, 1.0, 0.0, 0.5, -0.3, 0.0, 0.0, 0.0, -1.0, 0.5, 0.0, -0.3, 0.5])
    with stops.stopping_on_signals():
        _interrupted(lambda: s.step(far))
        assert stops.stops_received() >= 1
    assert s.age == 0  # the step did not count itself failed
