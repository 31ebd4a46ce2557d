"""The control-rate sequences block by block: the same numbers, bit for bit, as computed in one piece."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gmt_mpc import build, config
from gmt_mpc.models.target import TargetModel
from gmt_mpc.sim import exogenous
from tests.one_piece import target_in_one_piece

SC = config.load("constrained", ["duration_s=700"])  # 70,000 steps: three blocks
EXO = exogenous.generate(SC)


def test_whole_sequences_equal_the_one_piece_computation():
    """The double integrator summed over the whole run at once (the definition), then the terrain."""
    t, accel, vel, pos = target_in_one_piece(SC, EXO.n_c)
    assert EXO.n_c > 2 * exogenous.BLOCK_STEPS
    np.testing.assert_array_equal(EXO.t, t)
    np.testing.assert_array_equal(EXO.target[:, [2, 4]], pos)
    np.testing.assert_array_equal(EXO.target[:, [3, 5]], vel)
    np.testing.assert_array_equal(EXO.target_accel[:, :2], accel)
    model = TargetModel(build.terrain(SC))
    for k in (0, exogenous.BLOCK_STEPS - 1, exogenous.BLOCK_STEPS, 2 * exogenous.BLOCK_STEPS + 5, EXO.n_c):
        xi, az = model.full_state([pos[k, 0], vel[k, 0], pos[k, 1], vel[k, 1]], accel[k])
        np.testing.assert_allclose(EXO.target[k], np.array(xi).ravel(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(EXO.target_accel[k, 2], float(az), rtol=0, atol=1e-12)
    assert EXO.w.shape == (EXO.n_c, 6) and np.any(EXO.w != 0)


@settings(max_examples=25)
@given(k0=st.integers(0, 70_000), span=st.integers(0, 40_000))
def test_any_range_of_rows_is_the_same_slice_of_the_whole(k0, span):
    k1 = min(k0 + span, EXO.n_c)
    rows = EXO.rows(k0, k1)
    assert rows.k0 == k0
    np.testing.assert_array_equal(rows.t, EXO.t[k0:k1 + 1])
    np.testing.assert_array_equal(rows.target, EXO.target[k0:k1 + 1])
    np.testing.assert_array_equal(rows.target_accel, EXO.target_accel[k0:k1 + 1])
    np.testing.assert_array_equal(rows.w, EXO.w[k0:k1])
