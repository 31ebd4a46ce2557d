"""The guidance step of one vehicle, written once for both engines.

:func:`guidance_law` is one guidance period of §3-4 for one vehicle: the position fix (eq. 10, held when
missing), the errors (eq. 9), z_0, the altitude law (eq. 20, or eq. 29 for the baseline) through the
reference filter, the x-y and altitude MPCs (eq. 51, or eq. 50 by §4.2's rule) with the input bounds of
docs/paper-notes.md ("Input bounds"), the desired accelerations (eq. 52), anti-windup, and the criteria
gamma (Lemma 3) and lambda (Lemma 4). It is built from :mod:`gmt_mpc.guidance`'s definitions and the
operations of :mod:`gmt_mpc._scalar`, so it runs on floats (:class:`VehicleGuidance`, the Python engine)
and on CasADi symbols (:mod:`gmt_mpc.sim.compiled`, which puts it in the compiled graph). The QP is the one
thing it does not compute: it calls ``solve(loop, parameter)``, which each engine provides.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .. import _scalar as sc
from .. import guidance
from ..build import z0_above_target_m
from ..config import Scenario
from ..guidance import ReferenceFilter
from ..models.quadrotor import DX, DY, DZ, PHI, THETA, X, Y, Z
from ..mpc import ConstrainedMPC, Layout, LinearMPC
from ..qp.problem import QPStatus
from .record import guidance_row, status_code

#: Attitude beyond which the plant counts as diverged (the vehicle has flipped), rad.
DIVERGED_TILT = math.pi / 2
#: Distance from the target beyond which the plant counts as diverged, m.
DIVERGED_RANGE = 1e4
#: Relative margin within which a tilt command at the limit counts as not saturated (anti-windup).
SATURATION_TOL = 1e-9
#: The log code of "no QP" (the closed form met every bound).
NONE_CODE = status_code(QPStatus.NONE)
#: Names of the guidance state: integrals, the altitude reference filter's stages, the last position fix
#: ``(z, x, y, z_mt, x_mt, y_mt)``, and two flags (a fix has been taken; the filter has started).
FIX = ("fix_z", "fix_x", "fix_y", "fix_zm", "fix_xm", "fix_ym")

#: ``solve(loop, parameter) -> (e_a(k), QPStatus code, slack, QP time in us)`` for loop "x", "y" or "z".
Solver = Callable[[str, Sequence[Any]], tuple[Any, Any, Any, Any]]


def state_names(order: int) -> tuple[str, ...]:
    """Names of the guidance state for a reference filter of ``order`` stages."""
    return ("ix", "iy", "iz", *(f"filter{i}" for i in range(order)), *FIX, "has_fix", "started")


class VehicleGuidance:
    """Guidance and translational control of one vehicle (its integral states and reference filter).

    Parameters
    ----------
    scenario : Scenario
    adjust : bool
        True for the proposed law (eq. 20), False for the fixed-altitude baseline (eq. 29).
    mpc : LinearMPC
        The translational MPC (the same for the three axes).

    Notes
    -----
    The loops' bounds (docs/paper-notes.md, "Input bounds"): the altitude loop's output bound is
    eq. (19), ``e_z >= -epsilon`` for eq. (20)'s z_r; with ``translational.input_bounds`` its relative
    acceleration ``e_a`` is kept where the collective thrust stays in ``collective_range`` (given the x-y
    commands of the same step, since eq. 54 uses the thrust magnitude), and the x-y loops' where the tilt
    stays within ``tilt_fraction * g tan(limit)``; the feed-forward terms of eq. (52) are subtracted.
    The state is :attr:`state` (named by :func:`state_names`); :meth:`step` is :func:`guidance_law` on
    floats, with the QP answered by the loops' :class:`~gmt_mpc.mpc.ConstrainedMPC`.
    """

    def __init__(self, scenario: Scenario, adjust: bool, mpc: LinearMPC) -> None:
        tr = scenario.translational
        self.adjust = adjust
        self.Ts = 1.0 / scenario.rates.guidance_hz
        self.eps = scenario.guidance.epsilon_m
        self.z0_above = z0_above_target_m(scenario)  # z_0 = z_mt_hat + this (Lemma 1 or Table 3)
        self.filter = ReferenceFilter(tr.alpha, self.Ts)
        q = scenario.quadrotor
        self.g = q.g
        lim = q.attitude_limits
        self.tan_phi, self.tan_theta = math.tan(min(lim[0], 1.5)), math.tan(min(lim[1], 1.5))
        self.bounded = tr.input_bounds
        full = 4.0 * q.k1 / q.m  # the largest thrust acceleration, m/s^2
        self.thrust_min, self.thrust_max = (c * full for c in tr.collective_range)
        self.a_x_max = tr.tilt_fraction * q.g * self.tan_theta
        self.a_y_max = tr.tilt_fraction * q.g * self.tan_phi
        # An answer later than the guidance period is replaced by the exact solver's; the exact solver's own
        # cannot be replaced, so it has no deadline (its outcomes do not depend on the machine's load).
        exact = tr.qp_solver == "exact" and not tr.qp_settings
        deadline = math.inf if exact else 1.0 / scenario.rates.guidance_hz
        inputs = 1 if self.bounded else 0
        self.z_loop: ConstrainedMPC = mpc.constrained(Layout(lower=1, u_min=inputs, u_max=inputs), tr.qp_solver,
                                                      tr.qp_settings, tr.fallback_rule, deadline)
        self.xy_loop: ConstrainedMPC = mpc.constrained(Layout(u_min=inputs, u_max=inputs), tr.qp_solver,
                                                       tr.qp_settings, tr.fallback_rule, deadline)
        self.qp_calls: list[np.ndarray] = []  #: the parameter x of every altitude QP call
        self.state: list[float] = initial_state(self.filter.order)

    @property
    def ix(self) -> float:
        """The x loop's integral of the error."""
        return self.state[0]

    @property
    def iy(self) -> float:
        """The y loop's integral of the error."""
        return self.state[1]

    @property
    def iz(self) -> float:
        """The altitude loop's integral of the error."""
        return self.state[2]

    def loop(self, name: str) -> ConstrainedMPC:
        """The constrained MPC of loop ``"x"``, ``"y"`` or ``"z"``."""
        return self.z_loop if name == "z" else self.xy_loop

    def solve(self, name: str, parameter: Sequence[float]) -> tuple[float, float, float, float]:
        """Loop ``name``'s first move for ``parameter`` (the Python engine's :data:`Solver`)."""
        x = np.array(parameter, dtype=float)
        u, status, slack, us = self.loop(name).first_move(x)
        if name == "z" and status != QPStatus.NONE:
            self.qp_calls.append(x)
        return u, status_code(status), slack, us

    def step(self, t: float, x: np.ndarray, target: np.ndarray, a_mt: np.ndarray, nu: np.ndarray,
             nm: np.ndarray, da: np.ndarray, row: np.ndarray) -> tuple[float, float, float]:
        """Desired accelerations ``(a_x, a_y, a_z)`` (eq. 52); fills the guidance-log ``row``.

        The target state has the translational layout of the quadrotor's (``Z, DZ, X, DX, Y, DY``).
        """
        self.state, values, cmd = guidance_law(self, self.state, (t, x, target, a_mt, nu, nm, da), self.solve)
        guidance_row(row, **values)
        return cmd


def initial_state(order: int) -> list[float]:
    """The guidance state before the first step (no fix yet, the filter not started)."""
    return [0.0] * len(state_names(order))


def _axis(k: VehicleGuidance, solve: Solver, loop: str, e: Any, de: Any, integral: Any, feed: Any, a_max: float
          ) -> tuple[Any, Any, Any, Any]:
    """One x-y loop: ``(e_a, status code, u_min, u_max)`` with ``|feed + e_a| <= a_max`` when bounded."""
    if not k.bounded:
        u, status, _, _ = solve(loop, [e, de, integral])
        return u, status, math.nan, math.nan
    lo, hi = -a_max - feed, a_max - feed
    u, status, _, _ = solve(loop, [e, de, integral, lo, hi])
    return u, status, lo, hi


def guidance_law(k: VehicleGuidance, state: Sequence[Any], meas: Sequence[Any], solve: Solver
                 ) -> tuple[list[Any], dict[str, Any], tuple[Any, Any, Any]]:
    """One guidance step of one vehicle, on floats or CasADi symbols.

    Parameters
    ----------
    k : VehicleGuidance
        The vehicle's constants (read, never written).
    state : sequence
        The guidance state (:func:`state_names`).
    meas : sequence
        ``(t, x[12], target[6], a_mt[3], nu[3], nm[3], da[3])``: time, the quadrotor state, the true target
        state (``Z, DZ, X, DX, Y, DY``), its acceleration, the position errors of both (eq. 10; NaN when
        the fix is missing) and the acceleration-estimate error (eq. 53).
    solve : Solver
        Each loop's first move.

    Returns
    -------
    state : list
        The state after the step.
    values : dict
        The guidance-log row by column name (:data:`~gmt_mpc.sim.record.GUIDANCE_COLUMNS`).
    cmd : tuple
        The desired accelerations ``(a_x, a_y, a_z)``, eq. (52).
    """
    t, x, target, a_mt, nu, nm, da = meas
    order = k.filter.order
    ix, iy, iz = state[0], state[1], state[2]
    filt = state[3:3 + order]
    last, has_fix, started = state[3 + order:9 + order], state[9 + order], state[10 + order]
    # Eq. (10): the position fix, or the last valid one when it is missing (before the first: the truth).
    fix = (x[Z] + nu[2], x[X] + nu[0], x[Y] + nu[1], target[Z] + nm[2], target[X] + nm[0], target[Y] + nm[1])
    truth = (x[Z], x[X], x[Y], target[Z], target[X], target[Y])
    valid = sc.all_of(*(sc.isfinite(f) for f in fix))
    fix = tuple(sc.where(valid, f, sc.where(has_fix, h, e)) for f, h, e in zip(fix, last, truth, strict=True))
    z_hat, x_hat, y_hat, zm_hat, xm_hat, ym_hat = fix
    e_x, e_y = x_hat - xm_hat, y_hat - ym_hat  # eq. (9)
    de_x, de_y = x[DX] - target[DX], x[DY] - target[DY]
    z_0 = zm_hat + k.z0_above
    z_r_law = guidance.z_reference(e_x, e_y, z_0)  # eq. (20)
    law = guidance.z_reference(e_x, e_y, z_0, adjust=k.adjust)  # eq. (29) for the baseline
    filt = [sc.where(started, f, law) for f in filt]  # the filter starts at rest at the first law
    z_r, dz_r, ddz_r = k.filter.derivatives(filt, law)
    e_z, de_z = z_hat - z_r, x[DZ] - dz_r
    feed_x, feed_y = a_mt[0] + da[0], a_mt[1] + da[1]  # eq. (52), (53)
    u_x, st_x, lo_x, hi_x = _axis(k, solve, "x", e_x, de_x, ix, feed_x, k.a_x_max)
    u_y, st_y, lo_y, hi_y = _axis(k, solve, "y", e_y, de_y, iy, feed_y, k.a_y_max)
    a_x, a_y = feed_x + u_x, feed_y + u_y
    # Eq. (19) is about the law's z_r (eq. 20), the MPC tracks the filtered one: in the MPC's error
    # coordinates, z_hat - z_r_law >= -epsilon reads e_z >= -epsilon + (z_r_law - z_r).
    lower = -k.eps + (law - z_r)
    if k.bounded:
        # The thrust magnitude |a + g e_z| of eq. (54) within the collective range, and enough lift
        # for this step's x-y commands within the tilt limits (tan(theta) = a_x / (g + a_z)): the x-y
        # loops come first, since losing them loses the target.
        lateral = a_x * a_x + a_y * a_y
        hi = sc.sqrt(sc.fmax(k.thrust_max**2 - lateral, 0.0)) - k.g
        lo = sc.fmax(sc.fmax(sc.sqrt(sc.fmax(k.thrust_min**2 - lateral, 0.0)), abs(a_x) / k.tan_theta),
                     abs(a_y) / k.tan_phi) - k.g
        lo_z, hi_z = sc.fmin(lo, hi) - ddz_r, hi - ddz_r
        xz = [e_z, de_z, iz, lower, lo_z, hi_z]
    else:
        lo_z = hi_z = math.nan
        xz = [e_z, de_z, iz, lower]
    u_z, st_z, slack, qp_us = solve("z", xz)
    a_z = ddz_r + u_z
    # Anti-windup (the paper is silent): an axis whose command asks for more tilt than the attitude
    # limit allows does not integrate, so a saturated burst does not wind the integral up. A command at
    # the limit itself is not saturated (the altitude bound's lift floor puts it exactly there; without
    # the tolerance, rounding would decide).
    lift = sc.fmax(k.g + a_z, 1e-6) * (1.0 + SATURATION_TOL)
    ix = sc.where(abs(a_x) <= k.tan_theta * lift, ix + k.Ts * e_x, ix)
    iy = sc.where(abs(a_y) <= k.tan_phi * lift, iy + k.Ts * e_y, iy)
    iz = iz + k.Ts * e_z
    new_state = [ix, iy, iz, *k.filter.advance(filt, law), *fix, 1.0, 1.0]
    values = {"t": t, "gamma": guidance.gamma(z_hat - z_r_law, k.eps),  # Lemma 3 with eq. (20)'s z_r
              "lambda": guidance.lam(z_hat - z_0, e_x, e_y, k.eps),  # Lemma 4 with z_r = z_0
              "e_x": e_x, "e_y": e_y, "e_z": e_z, "de_x": de_x, "de_y": de_y, "de_z": de_z, "z_hat": z_hat,
              "z_r_law": z_r_law, "z_r": z_r, "z_0": z_0, "fallback": sc.flag(st_z != NONE_CODE),
              "qp_status": st_z, "slack": slack, "qp_us": qp_us, "a_x": a_x, "a_y": a_y, "a_z": a_z,
              "held": sc.where(valid, 0.0, 1.0), "qp_status_x": st_x, "qp_status_y": st_y, "u_min_z": lo_z,
              "u_max_z": hi_z, "u_min_x": lo_x, "u_max_x": hi_x, "u_min_y": lo_y, "u_max_y": hi_y}
    return new_state, values, (a_x, a_y, a_z)


def diverged(x: Sequence[Any], x_mt: Any, y_mt: Any, z_mt: Any) -> Any:
    """Whether the plant state ``x`` has diverged: not finite, flipped (a tilt beyond
    :data:`DIVERGED_TILT`), or farther than :data:`DIVERGED_RANGE` from the target on an axis."""
    finite = sc.all_of(*(sc.isfinite(xi) for xi in x))
    far = sc.fmax(sc.fmax(abs(x[X] - x_mt), abs(x[Y] - y_mt)), abs(x[Z] - z_mt))
    calm = sc.all_of(abs(x[PHI]) <= DIVERGED_TILT, abs(x[THETA]) <= DIVERGED_TILT, far <= DIVERGED_RANGE)
    return sc.where(finite, sc.where(calm, 0.0, 1.0), 1.0)
