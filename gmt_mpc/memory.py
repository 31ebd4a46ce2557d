"""What a run needs, estimated from the scenario before anything is allocated: memory and disk.

:func:`check` refuses a scenario whose run cannot fit in this machine's memory, with one line naming the
key that dominates and the estimate (``rotational.P (100000): the prediction weights need about 720 GB
...``); :func:`gmt_mpc.build.check` calls it, so :func:`~gmt_mpc.sim.loop.simulate` refuses before it
allocates. The estimates are upper bounds of what was measured (CasADi 3.6, numpy 2, tests in
``tests/test_reliability.py``):

- each MPC's stacked weight ``kron(I_P, Q)`` (eq. 49) is ``(3 P)^2`` floats, the largest array it builds;
- the logs hold, per control step, :data:`CONTROL_FLOATS` floats per vehicle and :data:`EXOGENOUS_FLOATS`
  shared ones (the target, disturbance and time sequences with their temporaries), twice over while the
  results are written;
- the inner loop is one CasADi SX graph of the whole guidance period (:mod:`gmt_mpc.sim.inner`): about
  :data:`GRAPH_BYTES_PER_CONTROL_STEP` per control step plus :data:`GRAPH_BYTES_PER_PLANT_STEP` per RK4
  step of the plant.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

from ._validate import horizon_steps
from .config import Scenario
from .errors import ConfigError

#: Floats per control step and vehicle in the control log (sim.record.CONTROL_COLUMNS) and its copies.
CONTROL_FLOATS = 23
#: Floats per guidance step and vehicle in the guidance log (sim.record.GUIDANCE_COLUMNS).
GUIDANCE_FLOATS = 32
#: Shared floats per control step: time, target state and acceleration, disturbances, and temporaries.
EXOGENOUS_FLOATS = 40
#: Bytes of the inner loop's SX graph per control step (measured: 25 kB) and per RK4 plant step (31 kB).
GRAPH_BYTES_PER_CONTROL_STEP = 30e3
GRAPH_BYTES_PER_PLANT_STEP = 35e3
#: Bytes of one MPC's arrays per float of its stacked weight (measured 1.12: the weight and its products).
MPC_OVERHEAD = 1.25
#: Bytes of the PNG figures of a run (12 figures, about 150 kB each), and of a CSV number.
FIGURE_BYTES, CSV_NUMBER_BYTES = 4e6, 18


def _steps(scenario: Scenario) -> tuple[float, float]:
    """Control and guidance steps of the run, as floats (they may be astronomically many)."""
    n_c = scenario.duration_s * scenario.rates.control_hz
    return n_c, n_c / scenario.rates.steps_per_guidance


@dataclass(frozen=True)
class Logs:
    """How a run keeps its logs (:func:`~gmt_mpc.sim.loop.simulate`'s ``log_rate_hz`` and ``stream``)."""

    stride: int = 1  #: control steps per kept row of the control-rate log
    streamed: bool = False  #: the full-rate logs go to files; no guidance row stays in memory


#: Every row of the logs in memory (a run's default).
FULL = Logs()


def estimate(scenario: Scenario, logs: Logs | None = FULL) -> dict[str, tuple[float, str]]:
    """Bytes each part of a run needs: ``{key: (bytes, what)}``, ``key`` the scenario key that sets it.

    ``logs`` says how the run keeps its logs (default: every row in memory); None leaves the logs out (what
    every run needs, whatever its log options). The scenario must be valid (``scenario.validate()``).
    """
    nv = len(scenario.vehicles)
    n_c, n_g = _steps(scenario)
    rates = scenario.rates
    out: dict[str, tuple[float, str]] = {}
    for name, loop, Ts in (("translational", scenario.translational, 1.0 / rates.guidance_hz),
                           ("rotational", scenario.rotational, 1.0 / rates.control_hz)):
        rows = 3.0 * float(horizon_steps(f"{name}.P", loop.P, Ts))  # rows * rows: inf, not OverflowError
        out[f"{name}.P"] = (MPC_OVERHEAD * 8.0 * rows * rows, "the MPC's prediction weights (eq. 49)")
    if logs is not None:
        kept_c, kept_g = n_c / logs.stride, 0.0 if logs.streamed else n_g
        size = 2.0 * 8.0 * (kept_c * (nv * CONTROL_FLOATS + EXOGENOUS_FLOATS) + kept_g * nv * GUIDANCE_FLOATS)
        how = "" if logs.stride == 1 else f", 1 in {logs.stride} kept,"
        out["duration_s"] = (size, f"the logs of {n_c:.3g} control steps at rates.control_hz ({rates.control_hz:g})"
                                   f"{how}")
    n = rates.steps_per_guidance
    graph = n * (GRAPH_BYTES_PER_CONTROL_STEP + rates.plant_substeps * GRAPH_BYTES_PER_PLANT_STEP)
    key = "rates.plant_substeps" if rates.plant_substeps > 1 else "rates.control_hz"
    out[key] = (graph, f"the inner loop's graph of {n} control steps x {rates.plant_substeps} RK4 steps per "
                       "guidance period")
    return out


def output_bytes(scenario: Scenario, plots: bool = True) -> float:
    """Disk bytes of a run's results: the NPZ logs, the CSV table, and the figures."""
    nv = len(scenario.vehicles)
    n_c, n_g = _steps(scenario)
    npz = 8.0 * (n_c * (7 + nv * CONTROL_FLOATS) + n_g * nv * GUIDANCE_FLOATS)
    csv = CSV_NUMBER_BYTES * n_g * (4 + nv * (12 + GUIDANCE_FLOATS))
    return npz + csv + (FIGURE_BYTES if plots else 0.0)


def available() -> float:
    """Bytes of memory this process may use: the physical memory, or a smaller cgroup limit."""
    limit = float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(path).read_text().strip()
        except OSError:
            continue
        if text.isdigit():
            limit = min(limit, float(text))
    return limit


def about(nbytes: float) -> str:
    """``nbytes`` for a reader: ``'about 720 GB'``, ``'about 3.1 MB'``, or ``'more than 1e+300 B'``."""
    if not math.isfinite(nbytes) or nbytes > 1e300:
        return "more than 1e+300 B"
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if nbytes >= scale:
            return f"about {nbytes / scale:.3g} {unit}"
    return f"about {nbytes:.0f} B"


def check(scenario: Scenario, logs: Logs | None = FULL) -> None:
    """Refuse (ConfigError) a scenario whose run needs more memory than this machine has.

    The message names the key of the largest part, its value, the part's estimate and the total. ``logs``
    as :func:`estimate`.
    """
    parts = estimate(scenario, logs)
    total = sum(b for b, _ in parts.values())
    have = available()
    if not total <= have:
        key, (nbytes, what) = max(parts.items(), key=lambda kv: kv[1][0])
        value = scenario
        for attr in key.split("."):
            value = getattr(value, attr)
        thinned = logs is not None and logs.streamed and logs.stride > 1
        hint = "; --stream with --log-rate keeps the logs' rows on disk" if key == "duration_s" and not thinned else ""
        raise ConfigError(f"{key} ({value!r}): {what} need {about(nbytes)} of memory (the whole run "
                          f"{about(total)}), more than the {about(have)[6:]} this machine has{hint}")
