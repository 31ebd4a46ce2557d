"""sim-loop round ten, part D: the seeded sensor errors (eq. 10) and acceleration-estimate errors (eq. 53).

``Sensors``' docstring: ``mode`` "uniform" draws each error uniformly within its bound at every guidance
step, "bias" draws one constant per run, "none" measures exactly; ``accel_error_mode`` "uniform" draws
uniformly within ``+-|accel_error_mps2|`` every step. The checks are properties of those distributions
(bounds, both signs, coverage of the interval) and a Kolmogorov-Smirnov test against scipy's uniform law.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

from gmt_mpc import config
from gmt_mpc.sim import exogenous

#: paper-nominal's bounds (its sensors table) and the §5 acceleration error
UAV_BOUND = np.array([0.10, 0.15, 0.10])
ACCEL = np.array([-0.5, -0.4, 0.1])


def _uniform_within(values: np.ndarray, bound: np.ndarray) -> None:
    """Each column of ``values`` looks like U(-bound, bound): inside the interval, reaching near both ends,
    and not rejected by a KS test against scipy's uniform law (a false alarm at p < 1e-6 only)."""
    assert np.all(np.abs(values) <= bound)
    for col, b in zip(values.T, bound, strict=True):
        assert col.min() < -0.9 * b and col.max() > 0.9 * b
        assert stats.kstest(col, stats.uniform(loc=-b, scale=2 * b).cdf).pvalue > 1e-6


def test_uniform_acceleration_errors_are_drawn_every_guidance_step_within_the_bound():
    # 200 s at 10 Hz guidance: 2000 draws per axis; the bound is |accel_error_mps2| (its signs do not matter)
    sc = config.load("paper-nominal", ["duration_s=200", "sensors.accel_error_mode='uniform'"])
    a = exogenous.generate(sc).accel_error
    assert a.shape == (2000, 3) and a.dtype == np.float64
    _uniform_within(a, np.abs(ACCEL))
    assert np.unique(a[:, 0]).size == 2000  # a fresh draw at every step, not a constant


def test_a_sensor_bias_is_one_draw_per_run_within_the_bound_of_either_sign():
    # "bias" draws one constant per run: equal rows in a run, and over 300 seeds the constants fill
    # [-bound, bound] (uav and mt independently)
    uav, mt = [], []
    for seed in range(300):
        exo = exogenous.generate(config.load("paper-nominal", ["duration_s=1", "sensors.mode='bias'", f"seed={seed}"]))
        assert exo.uav_error.shape == (10, 3) and exo.mt_error.shape == (10, 3)
        assert np.all(exo.uav_error == exo.uav_error[0]) and np.all(exo.mt_error == exo.mt_error[0])
        uav.append(exo.uav_error[0])
        mt.append(exo.mt_error[0])
    uav, mt = np.array(uav), np.array(mt)
    _uniform_within(uav, UAV_BOUND)
    _uniform_within(mt, UAV_BOUND)  # paper-nominal's mt_error_m equals its uav_error_m
    assert not np.array_equal(uav, mt)


def test_sensors_none_measure_exactly():
    exo = exogenous.generate(config.load("paper-nominal", ["duration_s=2", "sensors.mode='none'"]))
    assert exo.uav_error.shape == (20, 3) and exo.mt_error.shape == (20, 3)
    assert not exo.uav_error.any() and not exo.mt_error.any()


def _with_sensors(scenario, **kw):
    return replace(scenario, sensors=replace(scenario.sensors, **kw)).validate()


#: ints as a Sensors built in Python may hold them (a TOML file or an override makes them floats: toml_io);
#: validate accepts an int of any size, this one is above int64's range
INTS = ((-1, 0, 2), (2**64 + 1, 0, -3))


@pytest.mark.parametrize("mode", ["bias", "sine", "uniform"])
def test_integer_acceleration_errors_give_the_sequence_of_their_floats(mode):
    base = config.load("paper-nominal", ["duration_s=3", f"sensors.accel_error_mode='{mode}'",
                                         "sensors.accel_error_period_s=2.0"])
    for ints in INTS:
        floats = tuple(float(i) for i in ints)
        a, b = (exogenous.generate(_with_sensors(base, accel_error_mps2=d)).accel_error for d in (ints, floats))
        assert a.dtype == b.dtype == np.float64 and a.shape == b.shape == (30, 3)
        assert np.array_equal(a, b)
        if mode == "bias":  # eq. (53) as printed: the constant itself at every step
            assert np.array_equal(a, np.tile(floats, (30, 1)))


@pytest.mark.parametrize("mode", ["uniform", "bias"])
def test_integer_sensor_bounds_draw_as_their_floats(mode):
    base = config.load("paper-nominal", ["duration_s=3", f"sensors.mode='{mode}'"])
    for ints in ((0, 1, 0), (2**64 + 1, 0, 2)):
        floats = tuple(float(i) for i in ints)
        a, b = (exogenous.generate(_with_sensors(base, uav_error_m=d, mt_error_m=d[::-1])) for d in (ints, floats))
        for name, bound in (("uav_error", np.array(floats)), ("mt_error", np.array(floats[::-1]))):
            x, y = getattr(a, name), getattr(b, name)
            assert x.dtype == y.dtype == np.float64 and x.shape == y.shape == (30, 3)
            assert np.array_equal(x, y)
            assert np.all(np.abs(x) <= bound) and not x[:, bound == 0].any()  # a zero bound: no error
