"""A streamed log is read as a C-ordered 2-D float64 ``.npy`` file; a Fortran-ordered one (the same shape and
dtype, its data column by column) is refused with a one-line ParameterError, never read as rows (a
reviewer's finding, round seven: ``or fortran`` could be dropped unseen)."""

import re

import numpy as np
import pytest

from gmt_mpc.errors import ParameterError
from gmt_mpc.sim.record import read_blocks

LOG = np.arange(12.0).reshape(4, 3)  # rows of a control log: 4 steps, 3 columns


def test_a_c_ordered_log_reads_back_row_by_row(tmp_path):
    path = tmp_path / "control.proposed.npy"
    np.save(path, LOG)
    blocks = list(read_blocks(path, 1, 4, rows=2))
    assert [offset for offset, _ in blocks] == [0, 2]
    np.testing.assert_array_equal(np.vstack([b for _, b in blocks]), LOG[1:])


def test_a_fortran_ordered_log_is_refused(tmp_path):
    path = tmp_path / "control.proposed.npy"
    np.save(path, np.asfortranarray(LOG))
    assert np.load(path).flags.f_contiguous  # the file really is Fortran-ordered
    with pytest.raises(ParameterError, match=re.escape(f"{str(path)!r}: a streamed log must be a C-ordered 2-D "
                                                       "float64 array (got shape (4, 3), dtype float64)")):
        list(read_blocks(path, 0, 4))
