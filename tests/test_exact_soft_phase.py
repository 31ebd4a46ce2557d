"""The soft phase's least-violation LP (gmt_mpc.qp.kernels.least_violation, HiGHS through highspy).

Checked against SciPy's linprog (its own copy of HiGHS, with presolve) on random LPs, by hand values, and
for what a caller sees: no banner on the standard output.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from gmt_mpc.qp.kernels import highs, least_violation


def violation(a_s: np.ndarray, b_s: np.ndarray, u: np.ndarray) -> float:
    return float(np.maximum(a_s @ u - b_s, 0.0).sum())


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 6), st.integers(0, 12), st.integers(0, 3), st.integers(0, 2**32 - 1))
def test_the_least_violation_is_scipys(n, ns, general, seed):
    """The least total violation over a box of input bounds (some inputs bounded on one side only) and a
    few general hard rows, against linprog's: the same value to 1e-9 of the rows' size; the input meets
    the hard rows."""
    rng = np.random.default_rng(seed)
    a_s, b_s = rng.normal(size=(ns, n)), rng.normal(size=ns) - 2.0
    box = [(i, s) for i in range(n) for s in (1.0, -1.0) if rng.uniform() < 0.8]
    a_box = np.array([s * np.eye(n)[i] for i, s in box]).reshape(len(box), n)
    a_gen = rng.normal(size=(general, n))
    a_h = np.vstack([a_box, a_gen])
    b_h = np.r_[rng.uniform(0.5, 2.0, size=len(box)), np.abs(rng.normal(size=general)) + 1.0]  # u = 0 holds
    u = least_violation(a_s, b_s, a_h, b_h, n, highs())
    ref = linprog(np.r_[np.zeros(n), np.ones(ns)], A_ub=np.block([[a_s, -np.eye(ns)], [a_h, np.zeros((len(b_h), ns))]]),
                  b_ub=np.r_[b_s, b_h], bounds=[(None, None)] * n + [(0.0, None)] * ns, method="highs")
    assert u is not None and ref.status == 0
    scale = 1.0 + np.abs(a_s).sum() + np.abs(b_s).sum()
    assert abs(violation(a_s, b_s, u) - violation(a_s, b_s, ref.x[:n])) <= 1e-9 * scale
    assert np.all(a_h @ u - b_h <= 1e-9 * (1.0 + np.abs(b_h)))


def test_an_active_input_bound_is_met_exactly():
    """Hand values: u1 + u2 >= 5 (as -u1 - u2 <= -5) with both inputs in [-0.1, 0.1]: the least violation
    puts both inputs at 0.1, to the bit (a bound passed as an LP row could end within HiGHS's
    tolerance of it)."""
    u = least_violation(np.array([[-1.0, -1.0]]), np.array([-5.0]), np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0],
                                                                               [0.0, -1.0]]),
                        np.full(4, 0.1), 2, highs())
    assert u is not None and u.tolist() == [0.1, 0.1]


def test_two_bounds_on_one_input_the_tighter_holds_and_crossed_ones_have_no_answer():
    solver = highs()
    a_h = np.array([[1.0, 0.0], [2.0, 0.0], [0.0, -1.0]])  # u1 <= 1 and 2 u1 <= 1 (u1 <= 0.5); u2 >= -3
    u = least_violation(np.array([[-1.0, 0.0]]), np.array([-4.0]), a_h, np.array([1.0, 1.0, 3.0]), 2, solver)
    assert u is not None and u[0] == 0.5
    crossed = least_violation(np.zeros((0, 1)), np.zeros(0), np.array([[1.0], [-1.0]]), np.array([1.0, -2.0]), 1,
                              solver)  # u <= 1 and u >= 2
    assert crossed is None


def test_no_soft_row_gives_an_input_inside_the_hard_rows():
    u = least_violation(np.zeros((0, 2)), np.zeros(0), np.array([[1.0, 1.0], [-1.0, 0.0]]), np.array([1.0, 2.0]), 2,
                        highs())
    assert u is not None and u[0] + u[1] <= 1.0 + 1e-12 and u[0] >= -2.0 - 1e-12


def test_the_solver_prints_nothing_on_the_standard_output():
    """HiGHS's constructor prints a banner once per process: it would corrupt a run's output."""
    code = ("from gmt_mpc.qp.kernels import highs, least_violation; import numpy as np; "
            "print(least_violation(np.array([[1.0]]), np.array([-1.0]), np.array([[-1.0]]), np.array([0.0]), 1, "
            "highs()).tolist() == [0.0])")  # u >= 0: the least violation of u <= -1 is at u = 0
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout == "True\n" and "HiGHS" not in out.stderr


def test_a_solver_after_its_soft_phase_pickles_and_answers_alike():
    """A sweep sends built loops to its workers: the HiGHS instance is not pickled, but made again."""
    import pickle

    import gmt_mpc as g

    m = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=3, N=2, Q=[500.0, 500.0, 1000.0], R=1.0)
    first = m.solve_constrained([0.0, 0.0, 0.0], lower=5.0, u_min=-0.1, u_max=0.1)
    assert first.status == "softened"
    copy = pickle.loads(pickle.dumps(m))
    again = copy.solve_constrained([0.0, 0.1, 0.0], lower=5.0, u_min=-0.1, u_max=0.1)
    np.testing.assert_array_equal(again.u, m.solve_constrained([0.0, 0.1, 0.0], lower=5.0, u_min=-0.1, u_max=0.1).u)


def test_the_robust_path_runs_blas_on_one_thread_and_restores_it(monkeypatch):
    """On busy cores OpenBLAS's threads made a 2x2 triangular solve of the robust path take milliseconds:
    the robust path and the soft phase run with BLAS on one thread, and the caller's setting comes back.
    (Only the libraries that take two threads are watched: a BLAS built single-threaded, as another
    test's solver may load, stays at one.)"""
    from threadpoolctl import threadpool_info, threadpool_limits

    import gmt_mpc as g
    from gmt_mpc.qp import exact

    def threads() -> dict[str, int]:
        return {i["filepath"]: i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}

    seen: list[dict[str, int]] = []
    lp = exact.least_violation

    def spy(*args):
        seen.append(threads())
        return lp(*args)

    monkeypatch.setattr(exact, "least_violation", spy)
    m = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=3, N=2, Q=[500.0, 500.0, 1000.0], R=1.0)
    exact.ExactSolver.warm_up()  # every BLAS the robust path uses is loaded before the limit below
    with threadpool_limits(limits=2, user_api="blas"):
        before = threads()
        assert m.solve_constrained([0.0, 0.0, 0.0], lower=5.0, u_min=-0.1, u_max=0.1).status == "softened"
        after = threads()
    two = {path for path, n in before.items() if n == 2}
    assert two and after == before and len(seen) == 1 and all(seen[0][path] == 1 for path in two)


def test_without_a_standard_output_the_soft_phase_still_answers():
    """A process whose file descriptor 1 is closed (a daemon, `cmd >&-`): nothing to keep the banner from."""
    code = ("import os, sys; os.close(1); import gmt_mpc as g; "
            "m = g.LinearMPC(g.ErrorModel(0.1, 'exact'), P=3, N=2, Q=[500.0, 500.0, 1000.0], R=1.0); "
            "sys.stderr.write(m.solve_constrained([0.0, 0.0, 0.0], lower=5.0, u_min=-0.1, u_max=0.1).status)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert (out.returncode, out.stderr) == (0, "softened")


def test_threads_making_their_first_solvers_at_once_leave_the_standard_output_as_it_was():
    """The banner is kept from file descriptor 1 once per process, under a lock: threads making HiGHS
    instances at once never leave fd 1 on /dev/null."""
    code = ("import threading; from gmt_mpc.qp.kernels import highs; "
            "ts = [threading.Thread(target=lambda: [highs() for _ in range(20)]) for _ in range(4)]; "
            "[t.start() for t in ts]; [t.join() for t in ts]; print('visible')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout == "visible\n"


@pytest.mark.parametrize(("e", "lower", "u_max"), [
    ([-0.48314951464260525, 2.015832891923969, -1.0545548440464312], 2.300704067661183, 0.09932756822070517),
    ([-0.02153785031632843, 1.5912831371471237, 0.6166483777194441], 2.6555461594479706, 0.04284428613391304),
])
def test_softened_instances_at_a_long_horizon_settle_at_the_least_violation(e, lower, u_max):
    """A reviewer's draws at P = 30, N = 20 that came back "failed": the cutting-plane QP's primal active set
    crept along steps of 1e-8 (rounding of an ill-conditioned KKT system with 20 rows working) to its
    iteration limit. Now softened, the hard rows hold, and the violation is SciPy's least one."""
    import gmt_mpc as g
    from gmt_mpc.qp import ExactSolver

    m = g.LinearMPC(g.ErrorModel(0.1, "exact"), P=30, N=20, Q=[500.0, 500.0, 1000.0], R=1.0)
    layout, values = m.bounds(lower=lower, u_min=-u_max, u_max=u_max)
    qp = m.qp(layout)
    x = np.r_[e, values]
    r = ExactSolver(qp).solve(x)
    d = qp.instance(x)
    hard = np.array(d.hard)
    soft = np.array([i for i in range(d.A.shape[0]) if i not in set(d.hard) | set(r.dropped)])
    n, ns = d.H.shape[0], soft.size
    ref = linprog(np.r_[np.zeros(n), np.ones(ns)], A_ub=np.block([[d.A[soft], -np.eye(ns)],
                                                                 [d.A[hard], np.zeros((hard.size, ns))]]),
                  b_ub=np.r_[d.b[soft], d.b[hard]], bounds=[(None, None)] * n + [(0.0, None)] * ns, method="highs")
    assert r.status == "softened" and ref.status == 0
    assert np.all(d.A[hard] @ r.u <= d.b[hard] + 1e-12)
    assert violation(d.A[soft], d.b[soft], r.u) == pytest.approx(ref.fun, rel=1e-9)


def test_warming_up_leaves_the_callers_blas_threads_as_they_were():
    """warm_up looks the BLAS libraries up for the robust path's cap; it must not set the cap itself (a
    threadpoolctl limit is applied when it is made, not when it is entered)."""
    from threadpoolctl import threadpool_info, threadpool_limits

    from gmt_mpc.qp import ExactSolver

    def threads() -> dict[str, int]:
        return {i["filepath"]: i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}

    ExactSolver.warm_up()  # the libraries loaded first
    with threadpool_limits(limits=2, user_api="blas"):
        before = threads()
        ExactSolver.warm_up()
        assert threads() == before and 2 in before.values()


def test_ctrl_c_during_numbas_first_import_leaves_the_kernel_usable(tmp_path):
    """SIGINT lands while the region kernel's first import (Numba) runs: it is delivered after the import,
    and the kernel loads on the next call (cut short, the import left Numba half-imported: AttributeError)."""
    import subprocess
    import sys

    script = tmp_path / "cut.py"
    script.write_text(
        "import os, signal, threading\n"
        "from gmt_mpc.qp import exact\n"
        "threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGINT)).start()\n"
        "try:\n"
        "    exact.region_kernel()\n"
        "    print('finished before the signal')\n"
        "except KeyboardInterrupt:\n"
        "    print('interrupted')\n"
        "exact.region_kernel()\n"
        "print('usable')\n")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.splitlines()[-1] == "usable"
