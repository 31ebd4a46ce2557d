"""The target and wind sequences are shared by the runs of a process that need the same ones (they do not
depend on the seed), read-only, and rebuilt when anything they depend on changes."""

from dataclasses import replace

import numpy as np
import pytest

from gmt_mpc import config
from gmt_mpc.sim import exogenous

SC = config.load("paper-accel-error", ["duration_s=30"])


def fresh(sc):
    """The sequences built from scratch (no shared source)."""
    src = exogenous._ControlSource(sc, round(sc.duration_s * sc.rates.control_hz))
    return src.block(0)


def test_seeds_share_the_sequences_and_draw_their_own_sensors():
    a, b = exogenous.generate(SC), exogenous.generate(replace(SC, seed=SC.seed + 1))
    assert a._source is b._source
    np.testing.assert_array_equal(a.target, fresh(SC).target[: a.n_c + 1])
    assert not np.array_equal(a.uav_error, b.uav_error)


@pytest.mark.parametrize("change", ["target.accel_scale=0.5", "disturbance.translational_scale=2",
                                    "rates.control_hz=200", "duration_s=20", "terrain.kind=\"hills\""])
def test_a_change_they_depend_on_builds_them_again(change):
    base = exogenous.generate(SC)
    other_sc = config.load("paper-accel-error", ["duration_s=30", change])
    other = exogenous.generate(other_sc)
    assert other._source is not base._source
    ref = fresh(other_sc)
    np.testing.assert_array_equal(other.target, ref.target[: other.n_c + 1])
    np.testing.assert_array_equal(other.w, ref.w[: other.n_c])


def test_shared_blocks_are_read_only():
    exo = exogenous.generate(SC)
    rows = exo.rows(0, 100)
    for a in (rows.t, rows.target, rows.target_accel, rows.w):
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 1.0
