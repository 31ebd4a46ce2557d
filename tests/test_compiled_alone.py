"""After a QP solved in Python the compiled engine runs periods one by one (compiled.ALONE) instead of
throwing a chunk away at each: the same run, bit for bit, as chunks every time (ALONE = 0), but for the
Python QPs' wall times."""

import numpy as np

from gmt_mpc import config
from gmt_mpc.sim import compiled
from gmt_mpc.sim.loop import simulate
from gmt_mpc.sim.record import GUIDANCE_COLUMNS


def test_periods_alone_give_the_same_run_as_chunks(monkeypatch):
    sc = config.load("constrained", ["duration_s=120"])
    alone = simulate(sc, progress=False, engine="compiled")
    monkeypatch.setattr(compiled, "ALONE", 0)
    chunks = simulate(sc, progress=False, engine="compiled")
    assert alone.python_qp_steps == chunks.python_qp_steps > 0
    timed = GUIDANCE_COLUMNS.index("qp_us")
    for name, log in alone.vehicles.items():
        other = chunks.vehicles[name]
        assert np.array_equal(log.control, other.control, equal_nan=True)
        assert np.array_equal(np.delete(log.guidance, timed, axis=1), np.delete(other.guidance, timed, axis=1),
                              equal_nan=True)
