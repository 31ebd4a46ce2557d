"""From a scenario (data) to the objects it describes, and the scenario rules that need the physics.

The layer between :mod:`gmt_mpc.config` (pure data) and the simulator: the MPCs of both loops, the
terrain, the critical region and z_0 of §3, and :func:`check`, which adds eq. (19) at the start, Lemma 1's
bound (a warning) and the availability of the QP solver to the schema's own rules.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import Any

from . import config, memory
from .config import Scenario
from .errors import ConfigError, GmtMpcError, ParameterTypeError
from .guidance import ErrorBounds, critical_region, gamma, z0_lemma1, z0_offset, z_reference
from .models.error_dynamics import ErrorModel
from .models.target import Terrain
from .mpc import LinearMPC
from .qp.registry import check as check_solver


def translational_mpc(scenario: Scenario) -> LinearMPC:
    """The guidance loop's MPC from the scenario (shared by the x, y and z axes, Table 2)."""
    tr = scenario.translational
    return LinearMPC(ErrorModel(1.0 / scenario.rates.guidance_hz, tr.discretization), tr.P, tr.N, tr.Q, tr.R)


def rotational_mpc(scenario: Scenario) -> LinearMPC:
    """The attitude loop's MPC from the scenario."""
    rot = scenario.rotational
    model = ErrorModel(1.0 / scenario.rates.control_hz, rot.discretization)
    return LinearMPC(model, rot.P, rot.N, rot.Q, rot.R)


def terrain(scenario: Scenario) -> Terrain:
    """The :class:`~gmt_mpc.models.target.Terrain` of the scenario's ``terrain`` section."""
    t = scenario.terrain
    if t.kind == "hills":
        hills = Terrain.hills(t.amplitude_m, t.wavelength_m)
        if t.height_m == 0.0:
            return hills
        base = t.height_m
        return Terrain(lambda x, y: base + hills.height(x, y), name="hills")
    return Terrain.flat(t.height_m)


def critical_region_m(scenario: Scenario) -> float:
    """L_C of eq. (14)-(15) for the scenario's guidance bounds."""
    g = scenario.guidance
    return critical_region(g.epsilon_m, ErrorBounds(g.bound_uav_m, g.bound_mt_m))


def z0_above_target_m(scenario: Scenario, warn: bool = False) -> float:
    """``z_0 - z_mt_hat`` of the scenario: Lemma 1's bound or Table 3's offset.

    ``guidance.z0_mode = "lemma1"`` gives :func:`~gmt_mpc.guidance.z0_lemma1` (``L_C + lemma1_margin_m``),
    ``"offset"`` gives :func:`~gmt_mpc.guidance.z0_offset` (``dz0_m``), both at ``z_mt_hat = 0``.

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    warn : bool
        Warn with :class:`~gmt_mpc.errors.LemmaWarning`, naming ``guidance.dz0_m``, when the offset breaks
        Lemma 1.

    Returns
    -------
    float
        The height of ``z_0`` above the measured target, m.
    """
    g = scenario.guidance
    L_C = critical_region_m(scenario)
    if g.z0_mode == "lemma1":
        return z0_lemma1(0.0, L_C, g.lemma1_margin_m)
    return z0_offset(0.0, g.dz0_m, L_C, warn=warn, name="guidance.dz0_m")


#: The scenarios :func:`check` has passed in this process with ``reuse``, each keyed with its seed set to 0.
_PASSED: set[str] = set()


def check(scenario: Scenario, reuse: bool = False, logs: memory.Logs | None = memory.FULL) -> Scenario:
    """Every rule: the schema's, the solver being usable here, Lemma 1 (a warning, unless the scenario's
    description mentions "Lemma 1": it says why it breaks it) and eq. (19) at k = 0.

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    reuse : bool
        Pass at once a scenario that differs from one already passed (with ``reuse``) in this process only by
        its seed, a non-negative int: a sweep worker's runs, which would otherwise check the same rules on
        every seed (1.7 ms a run, 8 % of a compiled paper run). The free-memory check is made every time;
        the Lemma 1 warning is not repeated. Only a :class:`Scenario` itself (not a subclass) is reused, and
        what the rules read outside it (the QP backends registered, the NMPC plugins) is taken as fixed for
        the life of the process.
    logs : memory.Logs, optional
        How the run keeps its logs, for the memory check (default: every row in memory); None checks what
        every run needs, whatever its log options (:func:`load`: the run's own check comes later).

    Returns
    -------
    Scenario
        ``scenario``, so that calls chain; raises :class:`~gmt_mpc.errors.ConfigError` naming the key.
    """
    plain = reuse and type(scenario) is Scenario and type(scenario.seed) is int and scenario.seed >= 0
    key = repr(replace(scenario, seed=0)) if plain else None
    if key is not None and key in _PASSED:
        memory.check(scenario, logs)
        return scenario
    _check(scenario, logs)
    if key is not None:
        if len(_PASSED) >= 1024:  # a long-lived process with many scenarios: forget, do not grow
            _PASSED.clear()
        _PASSED.add(key)
    return scenario


def _check(scenario: Scenario, logs: memory.Logs | None) -> None:
    scenario.validate()
    memory.check(scenario, logs)
    try:
        check_solver(scenario.translational.qp_solver)
    except GmtMpcError as exc:
        raise ConfigError(f"translational.qp_solver: {exc}") from None
    from .nmpc.solver import check as check_nmpc
    from .nmpc.solver import parse as parse_nmpc

    for key, name in (("nmpc.solver", scenario.nmpc.solver), *(("nmpc.fallback", f) for f in scenario.nmpc.fallback)):
        try:  # the name always; whether its plugins load here only when the vehicle flies
            (check_nmpc if "nmpc-fov" in scenario.vehicles else parse_nmpc)(name, key)
        except GmtMpcError as exc:
            raise ConfigError(str(exc)) from None
    tr, q = scenario.translational, scenario.quadrotor
    hover = q.m * q.g / (4.0 * q.k1)
    lo, hi = tr.collective_range
    if tr.input_bounds and not lo < hover < hi:
        raise ConfigError(f"translational.collective_range ({list(tr.collective_range)}) must contain the hover "
                          f"fraction m g / (4 k1) = {hover:.3g} (quadrotor.m, quadrotor.k1): outside it the "
                          "altitude bounds (eq. 50) cannot hold the vehicle up or let it down")
    g = scenario.guidance
    # Lemma 1: a scenario whose description says why it breaks it (the bundled ones, Table 3) is not warned about
    z0_above = z0_above_target_m(scenario, warn="Lemma 1" not in scenario.description)
    z, _, x, _, y, _ = scenario.initial.xi
    xm, ym = scenario.target.position_m
    z_mt = terrain(scenario)(xm, ym)
    gamma0 = gamma(z - z_reference(x - xm, y - ym, z_mt + z0_above), g.epsilon_m)  # eq. (19)
    if not (gamma0 > 0 or scenario.initial.allow_below_eq19):
        raise ConfigError(f"initial.xi: z ({z}) breaks eq. (19) at k = 0: gamma(0) = e_z(0) + epsilon = "
                          f"{gamma0:.3g} m <= 0 with exact measurements; start higher or set "
                          "initial.allow_below_eq19 = true")


def as_scenario(value: Scenario | str | Path) -> Scenario:
    """``value`` if it is a :class:`Scenario`, else the scenario it names (a bundled name or a TOML path).

    Raises ParameterTypeError for anything else.
    """
    if isinstance(value, Scenario):
        return value
    if isinstance(value, str | os.PathLike):
        return load(value)
    raise ParameterTypeError(f"scenario ({value!r}) must be a Scenario, a bundled scenario name or a TOML path")


def load(source: str | Path = "paper-nominal", overrides: tuple[str, ...] | list[str] = (),
         **changes: Any) -> Scenario:
    """:func:`gmt_mpc.config.load`, then :func:`check` (the logs' memory left to the run, which knows how it
    keeps them): a scenario ready to simulate.

    Parameters
    ----------
    source, overrides, **changes
        As :func:`gmt_mpc.config.load`.
    """
    return check(config.load(source, overrides, **changes), logs=None)
