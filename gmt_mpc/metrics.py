"""The run summary (``summary.json``) computed from a :class:`~gmt_mpc.sim.loop.SimResult`."""

from __future__ import annotations

import functools
import math
import platform
from importlib import metadata
from typing import Any

import numpy as np

from ._version import __version__
from .models.quadrotor import X, Y
from .nmpc import Outcome
from .qp.problem import QPStatus
from .sim.record import LOOPS, SimResult, VehicleLog

_MOTORS = ("v1", "v2", "v3", "v4")
#: Outcomes where the backend's answer was replaced by the exact solver's.
REPLACED = (QPStatus.FAILED, QPStatus.RAISED, QPStatus.INVALID, QPStatus.LATE)


#: The floor of ``footprint_margin_min`` (fractions of the footprint's half-side).
MARGIN_FLOOR = -10.0


def _num(x: float) -> float | None:
    """A JSON-safe float (None for NaN, e.g. a metric over no samples)."""
    return None if x is None or not math.isfinite(x) else float(x)


def vehicle_summary(log: VehicleLog, t: np.ndarray) -> dict[str, Any]:
    """The per-vehicle figures of ``summary.json``.

    ``fov_retention`` is the fraction of control steps with the true target inside the true footprint;
    ``first_loss_s`` the first such step's time (None if never lost). ``gamma_min`` and ``lambda_min``
    are over guidance steps; ``max_abs_ex``, ``max_abs_ey`` and ``rms_exy`` over the measured errors
    (eq. 9, sensor errors included); :func:`true_errors` adds the same over the true errors.
    ``motor_min``/``motor_max`` are the commanded voltages before clipping to [0, 1], and
    ``saturated_steps`` counts the control steps where a command was outside it. ``fallback_count``
    counts the altitude loop's QP calls (eq. 50); ``qp_softened`` those where no input within the input
    bounds met the output bounds (the answer is then the least-violation one). ``qp_failures`` counts the
    QP calls of every loop (z, x, y) whose backend answer was replaced by the exact solver's: the backend
    failed or raised (``qp_backend_errors``), its answer failed validation (``qp_invalid``) or it took
    longer than the guidance period (``qp_deadline_misses``). ``qp_calls`` counts the QP calls of each
    loop and ``qp_outcomes`` their outcomes by status, per loop. ``qp_solve_us`` are the altitude
    backend's solve times.
    ``sensor_holds`` counts the guidance steps that had no valid position fix and held the last one.
    ``footprint_margin_min`` is the least ``1 - max(|c_x|, |c_y|)`` over control steps: the target's
    distance from the nearest footprint edge as a fraction of the half-side (< 0: outside; clipped at
    ``MARGIN_FLOOR``, since the image coordinates grow without bound as the height above the target goes to 0).
    ``z_above_z0_mean`` and ``z_above_z0_max`` are the measured altitude minus z_0 (the altitude every
    vehicle prefers), m, over guidance steps: how much higher than z_0 the vehicle flew.
    The ``nlp_*`` fields are the ``nmpc-fov`` vehicle's (0 or None for the others): ``nlp_solves`` NLP
    solves, ``nlp_solve_us`` their wall times (us), ``nlp_iterations`` their iterations (median, max),
    ``nlp_failures`` the steps where every solver of the fallback chain failed and ``nlp_deadline_misses``
    those longer than the deadline (both applied the shifted previous plan, or the safe input once the plan
    was too old: ``nlp_safe_inputs``); ``nlp_recovered`` the steps where the solver failed and a retry or a
    fallback solver solved in time (:class:`~gmt_mpc.nmpc.Outcome`).
    """
    col = log.guidance_column
    in_view = log.control_column("in_view") > 0.5
    lost = np.flatnonzero(~in_view)
    qp_rows = col("fallback") > 0.5
    qp_us = col("qp_us")[qp_rows]
    z = log.qp_outcomes("z")
    per_loop = [log.qp_outcomes(loop) for loop in LOOPS]

    def every(*statuses: QPStatus) -> int:
        """QP calls of any loop (z, x, y) with one of these outcomes."""
        return sum(o[s] for o in per_loop for s in statuses)

    exy = np.column_stack([col("e_x"), col("e_y")])
    nlp_status = col("nlp_status")
    solved = nlp_status >= Outcome.OK
    nlp_us, nlp_it = col("nlp_us")[solved], col("nlp_iter")[solved]
    view = np.maximum(np.abs(log.control_column("c_x")), np.abs(log.control_column("c_y")))
    above = col("z_hat") - col("z_0")
    motors = np.column_stack([log.control_column(m) for m in _MOTORS])
    return {
        "gamma_min": _num(np.min(col("gamma"), initial=np.inf)),
        "lambda_min": _num(np.min(col("lambda"), initial=np.inf)),
        "fov_retention": _num(float(np.mean(in_view)) if in_view.size else math.nan),
        "first_loss_s": _num(float(t[lost[0]])) if lost.size else None,
        "lost_steps": int(lost.size),
        "max_abs_ex": _num(np.max(np.abs(exy[:, 0]), initial=-np.inf)),
        "max_abs_ey": _num(np.max(np.abs(exy[:, 1]), initial=-np.inf)),
        "rms_exy": _num(float(np.sqrt(np.mean(np.sum(exy**2, axis=1)))) if exy.size else math.nan),
        "motor_min": _num(np.min(motors, initial=np.inf)),
        "motor_max": _num(np.max(motors, initial=-np.inf)),
        "saturated_steps": int(np.sum(log.control_column("saturated") > 0.5)),
        "fallback_count": int(np.sum(qp_rows)),
        "qp_failures": every(*REPLACED),
        "qp_softened": z[QPStatus.SOFTENED],
        "qp_backend_errors": every(QPStatus.FAILED, QPStatus.RAISED),
        "qp_invalid": every(QPStatus.INVALID),
        "qp_deadline_misses": every(QPStatus.LATE),
        "qp_calls": {loop: len(col("t")) - log.qp_outcomes(loop)[QPStatus.NONE] for loop in LOOPS},
        "qp_outcomes": {loop: {s.value: n for s, n in log.qp_outcomes(loop).items() if s != QPStatus.NONE}
                        for loop in LOOPS},
        "qp_solve_us": {
            "median": _num(float(np.median(qp_us))) if qp_us.size else None,
            "p99": _num(float(np.percentile(qp_us, 99))) if qp_us.size else None,
            "max": _num(float(np.max(qp_us))) if qp_us.size else None,
        },
        "sensor_holds": int(np.sum(col("held") > 0.5)),
        "footprint_margin_min": _num(max(float(np.min(1.0 - view)), MARGIN_FLOOR)) if view.size else None,
        "z_above_z0_mean": _num(float(np.mean(above))) if above.size else None,
        "z_above_z0_max": _num(float(np.max(above))) if above.size else None,
        "nlp_solves": int(np.sum(solved)),
        "nlp_solve_us": {q: _num(float(np.percentile(nlp_us, pct))) if nlp_us.size else None
                         for q, pct in (("median", 50), ("p95", 95), ("p99", 99), ("max", 100))},
        "nlp_iterations": {"median": _num(float(np.median(nlp_it))) if nlp_it.size else None,
                           "max": int(np.max(nlp_it)) if nlp_it.size else None},
        "nlp_failures": int(np.sum(np.isin(nlp_status, (Outcome.FAILED, Outcome.FAILED_SAFE)))),
        "nlp_deadline_misses": int(np.sum(np.isin(nlp_status, (Outcome.LATE, Outcome.LATE_SAFE)))),
        "nlp_recovered": int(np.sum(nlp_status == Outcome.RECOVERED)),
        "nlp_safe_inputs": int(np.sum(np.isin(nlp_status, (Outcome.LATE_SAFE, Outcome.FAILED_SAFE)))),
        "z_min": _num(np.min(col("z_hat"), initial=np.inf)),
        "z_max": _num(np.max(col("z_hat"), initial=-np.inf)),
    }


def true_errors(log: VehicleLog, target_xy: np.ndarray) -> dict[str, float | None]:
    """``max_abs_ex_true``, ``max_abs_ey_true``, ``rms_exy_true``: eq. (9) on the true positions, every control step.

    ``target_xy`` holds the target's true x and y at the logged control steps.
    """
    exy = np.column_stack([log.control_column("x"), log.control_column("y")]) - target_xy
    if not exy.size:
        return {"max_abs_ex_true": None, "max_abs_ey_true": None, "rms_exy_true": None}
    return {"max_abs_ex_true": _num(float(np.max(np.abs(exy[:, 0])))),
            "max_abs_ey_true": _num(float(np.max(np.abs(exy[:, 1])))),
            "rms_exy_true": _num(float(np.sqrt(np.mean(np.sum(exy**2, axis=1)))))}


def summarise(result: SimResult) -> dict[str, Any]:
    """The whole ``summary.json`` dict of a run (wall-time fields: ``sim_wall_s``, ``realtime_factor``).

    ``engine`` is the engine that ran it (:data:`gmt_mpc.choices.ENGINES`); ``python_qp_steps`` counts the
    loop-steps whose QP the compiled graph could not settle (infeasible QPs: the exact solver's soft phase),
    solved in Python (0 for the Python engines).
    """
    sc = result.scenario
    simulated = float(result.steps / sc.rates.control_hz)
    target_xy = result.target[:, [X, Y]]  # at the logged control steps, as the control logs
    return {
        "scenario": sc.name,
        "seed": sc.seed,
        "duration_s": sc.duration_s,
        "simulated_s": simulated,
        "complete": result.steps == result.exo.n_c,
        "interrupted": result.interrupted,
        "diverged_at_s": result.diverged_at_s,
        "diverged_vehicle": result.diverged_vehicle,
        "notes": list(result.notes),
        "sim_wall_s": result.sim_wall_s,
        "realtime_factor": simulated / result.sim_wall_s if result.sim_wall_s > 0 else None,
        "engine": result.engine,
        "python_qp_steps": result.python_qp_steps,
        "compiled_c": result.compiled_c,
        "control_log_hz": sc.rates.control_hz / result.log_stride,
        "qp_solver": sc.translational.qp_solver,
        "qp_solver_version": backend_version(sc.translational.qp_solver),
        "vehicles": {name: {**vehicle_summary(log, result.t), **true_errors(log, target_xy)}
                     for name, log in result.vehicles.items()},
        "versions": versions(),
    }


def versions() -> dict[str, str]:
    """Versions of gmt-mpc, Python and the numerical packages a result depends on."""
    return dict(_versions())


@functools.cache
def _versions() -> dict[str, str]:
    """:func:`versions`, looked up once per process (reading package metadata costs ~15 ms)."""
    out = {"gmt_mpc": __version__, "python": platform.python_version()}
    for pkg in ("casadi", "numpy", "scipy", "qpsolvers", "osqp"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


@functools.cache
def backend_version(name: str) -> str:
    """Version of the package behind a QP backend name."""
    family, _, solver = name.partition(":")
    pkg = {"exact": "gmt-mpc", "osqp": "osqp", "daqp": "daqp", "casadi": "casadi"}.get(family)
    if family == "qpsolvers":  # imported here only: it loads every qpsolvers backend (about 16 MiB)
        from .qp.qpsolvers_backend import PACKAGES

        pkg = PACKAGES.get(solver, solver)
    try:
        return metadata.version(pkg) if pkg else "unknown"
    except metadata.PackageNotFoundError:
        return "unknown"


#: Fields that differ between two runs of the same scenario and seed.
WALL_TIME_FIELDS = ("sim_wall_s", "realtime_factor")
