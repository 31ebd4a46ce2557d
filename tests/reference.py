"""The stored reference run: a short, fixed closed loop whose logs are kept in tests/data.

Regenerate only on purpose, when a change to the dynamics is intended:
``python -m tests.reference`` (and say why in the commit).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gmt_mpc import config
from gmt_mpc.sim.loop import SimResult, simulate
from tests.conftest import LOW_START

PATH = Path(__file__).parent / "data" / "reference_paper_nominal_8s.npz"
#: Eight seconds of paper-nominal, with a QP fallback forced by a low start (z = 1 m: e_z(0) < -epsilon),
#: without eq. (50)'s input bounds (the file predates them; its columns are the first ones of today's logs).
OVERRIDES = ("duration_s=8.0", "seed=3", *LOW_START, "translational.input_bounds=false")


def run() -> SimResult:
    return simulate(config.load("paper-nominal", list(OVERRIDES)), progress=False)


def arrays(result: SimResult) -> dict[str, np.ndarray]:
    out = {}
    for name, log in result.vehicles.items():
        out[f"{name}.guidance"] = log.guidance
        out[f"{name}.control"] = log.control[::10]
    return out


if __name__ == "__main__":
    np.savez_compressed(PATH, **arrays(run()))
    print(f"wrote {PATH}")
