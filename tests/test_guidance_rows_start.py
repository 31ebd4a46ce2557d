"""A negative first step is refused by a run's guidance rows, kept or streamed (a helper's finding, round
nine: a streamed read seeked back into the ``.npy`` header and returned its bytes as a row, where the kept
log gave Python's slice)."""

import numpy as np
import pytest

from gmt_mpc.errors import ParameterError
from gmt_mpc.sim.record import GUIDANCE_COLUMNS, ChunkedNpy, VehicleLog, _mapped

NG = len(GUIDANCE_COLUMNS)


def _logs(tmp_path):
    g = np.arange(3.0 * NG).reshape(3, NG)
    f = ChunkedNpy(tmp_path / "guidance.npy", NG)
    f.append(g)
    f.close()
    kept = VehicleLog(np.empty((0, 1)), g, {})
    streamed = VehicleLog(np.empty((0, 1)), _mapped(tmp_path / "guidance.npy"), {"guidance": tmp_path / "guidance.npy"})
    return g, kept, streamed


@pytest.mark.parametrize("which", ["kept", "streamed"])
def test_a_negative_start_is_refused_in_one_line(tmp_path, which):
    _, kept, streamed = _logs(tmp_path)
    log = kept if which == "kept" else streamed
    with pytest.raises(ParameterError, match=r"^guidance_rows: start \(-1\) must be >= 0 \(a guidance step\)$"):
        log.guidance_rows(-1, 2)


def test_kept_and_streamed_rows_agree_from_step_zero(tmp_path):
    g, kept, streamed = _logs(tmp_path)
    for start, stop in ((0, 0), (0, 2), (1, 3), (2, 9), (3, 3)):
        np.testing.assert_array_equal(streamed.guidance_rows(start, stop), g[start:stop])
        np.testing.assert_array_equal(kept.guidance_rows(start, stop), g[start:stop])
