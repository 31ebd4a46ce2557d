"""A compiler that exits 0 but writes no library is named by its exit code (round nine: the mutants
``returncode <= 0`` and ``< 1`` of ``jit._failure`` called it "killed by signal 0")."""

import stat

import pytest

from gmt_mpc.errors import SimulationError
from gmt_mpc.sim import jit


def test_a_compiler_that_writes_no_library_is_an_error_with_its_exit_code(tmp_path, monkeypatch):
    monkeypatch.setenv("GMT_MPC_CACHE", str(tmp_path / "cache"))
    cc = tmp_path / "lazycc"
    cc.write_text("#!/bin/sh\necho did nothing\nexit 0\n")
    cc.chmod(cc.stat().st_mode | stat.S_IXUSR)
    with pytest.raises(SimulationError, match=r"wrote no library \(exit code 0: did nothing\)$"):
        jit.compile_source("int main(void) { return 0; }\n", str(cc))
