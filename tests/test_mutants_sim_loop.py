"""sim/loop.py, sim/compiled.py, sim/exogenous.py and sim/jit.py: what their mutation run (tools/mutation.py
sim-loop, round seven's sample) found untested."""

import numpy as np
import pytest

from gmt_mpc import config
from gmt_mpc.sim.loop import simulate
from gmt_mpc.sim.record import GUIDANCE_COLUMNS
from tests.conftest import LOW_START

WALL_TIMES = [GUIDANCE_COLUMNS.index("qp_us")]  # the only column that is not a function of the scenario


def _run(duration_s: float, engine: str, *overrides: str):
    scenario = config.load("paper-nominal", [f"duration_s={duration_s}", *LOW_START, *overrides])
    return simulate(scenario, progress=False, engine=engine)


@pytest.mark.parametrize("engine", ["python", "stepwise", "compiled"])
@pytest.mark.parametrize(("rates", "short", "whole"), [
    ((), 1.05, 1.1),  # 10 steps a guidance period: the last period of 1.05 s has 5
    (("rates.control_hz=60",), 1.05, 1.1),  # 6 steps a period (as many as the wind's columns): the last has 3
])
def test_a_short_last_guidance_period_is_the_start_of_a_whole_one(engine, rates, short, whole):
    """A run whose duration ends inside a guidance period flies that period's first steps only: its logs are
    the first rows of a run one period longer (the plant is causal, and the scenario's sequences of the two
    runs agree where both have them), every engine."""
    a, b = _run(short, engine, *rates), _run(whole, engine, *rates)
    steps = round(short * (60.0 if rates else 100.0))
    for v in a.vehicles:
        assert a.vehicles[v].control.shape[0] == steps
        np.testing.assert_array_equal(a.vehicles[v].control, b.vehicles[v].control[:steps])
        ga, gb = (np.delete(r.vehicles[v].guidance, WALL_TIMES, axis=1) for r in (a, b))
        assert ga.shape[0] == gb.shape[0] == 11
        np.testing.assert_array_equal(ga, gb)
