"""sim/exogenous.py and sim/jit.py: what round nine's sim-loop mutation run found untested (fast tests: the
run skips those slower than 5 s, so the multi-block paths are reached with a small BLOCK_STEPS)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from gmt_mpc import config
from gmt_mpc.errors import CompileWarning, SimulationError
from gmt_mpc.sim import exogenous, jit
from tests.one_piece import target_in_one_piece
from tests.test_jit_cache import CC, _script, _tiny, cache  # noqa: F401  (cache: a fixture)

needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler")

#: A fake compiler's last arguments are "-o <lib> <source> -lm": this one writes a (not loadable) library.
_WRITES_A_FILE = 'while [ "$1" != "-o" ]; do shift; done\necho lib > "$2"\n'


def _scenario(*overrides: str):
    return config.load("paper-nominal", ["duration_s=1", *overrides])


# --- exogenous.py ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("hz", [100, 40])
def test_the_time_of_a_step_is_the_step_over_the_control_rate(hz):
    exo = exogenous.generate(_scenario(f"rates.control_hz={hz}"))
    steps = np.array([0, 1, 7, exo.n_c])
    np.testing.assert_allclose(exo.t_at(steps), steps / hz, rtol=1e-15, atol=0)
    np.testing.assert_array_equal(exo.t_at(steps), exo.t[steps])


def test_the_target_moves_at_its_initial_velocity_on_each_axis():
    """No segment: x = x0 + v_x t, y = y0 + v_y t, with v_x != v_y (by hand)."""
    exo = exogenous.generate(_scenario("target.position_m=[3.0, 4.0]", "target.velocity_mps=[1.5, -2.0]",
                                       "target.segments=[]"))
    t = exo.t
    np.testing.assert_array_equal(exo.target[:, 3], np.full(t.size, 1.5))
    np.testing.assert_array_equal(exo.target[:, 5], np.full(t.size, -2.0))
    np.testing.assert_allclose(exo.target[:, 2], 3.0 + 1.5 * t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(exo.target[:, 4], 4.0 - 2.0 * t, rtol=0, atol=1e-12)


def test_a_segment_whose_start_is_a_step_is_flown_from_that_step():
    """A segment is flown from the first step t >= start_s - 1e-12. start_s = 0.500000000001 makes
    start_s - 1e-12 exactly 0.5, step 50's time: the segment's acceleration is that step's (a tie of the
    bisection, which must count a start equal to t as started)."""
    start = 0.500000000001
    assert start - 1e-12 == 50 * 0.01
    exo = exogenous.generate(_scenario("target.velocity_mps=[0.0, 0.0]",
                                       f"target.segments=[{{start_s = {start!r}, accel_mps2 = [1.0, -0.5]}}]"))
    assert exo.t[50] == 0.5
    expected = np.where((exo.t >= start - 1e-12)[:, None], [1.0, -0.5], 0.0)
    np.testing.assert_array_equal(exo.target_accel[:, :2], expected)
    assert exo.target_accel[50, 0] == 1.0 and exo.target_accel[49, 0] == 0.0
    assert exo.target[51, 3] == 0.01 and exo.target[50, 3] == 0.0  # v = a h after the first step flown


@pytest.fixture
def small_blocks(monkeypatch: pytest.MonkeyPatch) -> int:
    """Blocks of 16 control steps (a 1 s run has 7), and no source shared with another test."""
    monkeypatch.setattr(exogenous, "BLOCK_STEPS", 16)
    monkeypatch.setattr(exogenous, "_SOURCES", {})
    return 16


@pytest.mark.parametrize("duration", [1.0, 0.96])  # 100 steps; 96: step n_c is the first of a block
def test_sequences_of_many_blocks_are_the_one_piece_double_integrator(small_blocks, duration):
    """The block sums carried from block to block: the run's target equals the double integrator summed in
    one piece from the start (the definition), bit for bit, for every row and through target_at and rows."""
    sc = _scenario(f"duration_s={duration}", "target.position_m=[3.0, 4.0]", "target.velocity_mps=[1.5, -2.0]",
                   "target.segments=[{start_s = 0.0, accel_mps2 = [0.5, -0.25]}, "
                   "{start_s = 0.33, accel_mps2 = [-1.0, 2.0]}]")
    exo = exogenous.generate(sc)
    assert exo._source.blocks == exo.n_c // small_blocks + 1 >= 7
    _, accel, vel, pos = target_in_one_piece(sc, exo.n_c)
    np.testing.assert_array_equal(exo.target[:, [2, 4]], pos)
    np.testing.assert_array_equal(exo.target[:, [3, 5]], vel)
    np.testing.assert_array_equal(exo.target_accel[:, :2], accel)
    steps = np.arange(0, exo.n_c + 1, 3)
    np.testing.assert_array_equal(exo.target_at(steps)[:, [2, 3, 4, 5]], np.c_[pos[steps, 0], vel[steps, 0],
                                                                              pos[steps, 1], vel[steps, 1]])
    rows = exo.rows(5, exo.n_c)
    np.testing.assert_array_equal(rows.target[:, [2, 4]], pos[5:])


class _Counted:
    """A CasADi map whose buffer's evaluations are counted."""

    def __init__(self, fn: ca.Function) -> None:
        self.fn, self.calls = fn, 0

    def __getattr__(self, name: str):
        return getattr(self.fn, name)

    def buffer(self):
        buf, evaluate = self.fn.buffer()

        def counted() -> None:
            self.calls += 1
            evaluate()

        return buf, counted


@pytest.mark.parametrize(("n", "calls"), [(10, 3), (8, 2), (3, 1)])
def test_a_map_over_size_rows_is_called_once_per_size_rows(n, calls):
    """_columns: ``size`` rows per call (the last chunk padded), each row's outputs its function's, by hand."""
    x, a = ca.SX.sym("x", 4), ca.SX.sym("a", 2)
    f = ca.Function("f", [x, a], [ca.vertcat(x[0] + a[0], x[1] * a[1], x[2] - x[3]), a[0] * a[1]])
    mapped = _Counted(f.map(4))
    rng = np.random.default_rng(3)
    p, q = rng.normal(size=(n, 4)), rng.normal(size=(n, 2))
    first, second = exogenous._columns(mapped, p, q)
    assert mapped.calls == calls
    np.testing.assert_array_equal(first, np.c_[p[:, 0] + q[:, 0], p[:, 1] * q[:, 1], p[:, 2] - p[:, 3]])
    np.testing.assert_array_equal(second, (q[:, 0] * q[:, 1])[:, None])


# --- jit.py ------------------------------------------------------------------------------------------------


@pytest.mark.usefixtures("cache")
def test_a_compilers_output_is_quoted_to_its_first_500_characters(tmp_path):
    cc = _script(tmp_path / "loudcc", "printf 'e%.0s' $(seq 600) >&2\nexit 3\n")
    with pytest.raises(SimulationError, match=f"failed \\(exit code 3: {'e' * 500}\\)$"):
        jit.compile_source(jit.c_source(_tiny(2.0)), cc)


@pytest.mark.parametrize(("message", "reason"), [
    ("", "no reason given"),
    ("   \n  ", "no reason given"),
    ("the first line\nthe second line", "the first line"),
    ("\n  only one line  \n", "only one line"),
], ids=["empty", "blank", "two-lines", "padded"])
@pytest.mark.usefixtures("cache")
def test_a_library_that_does_not_load_gives_the_loaders_reason(tmp_path, monkeypatch, message, reason):
    """CasADi's message without the loader's line for the library: its first line, or 'no reason given'."""
    where = jit.cache_dir()
    monkeypatch.setenv("GMT_MPC_CC", _script(tmp_path / "filecc", _WRITES_A_FILE))

    def external(*args):
        raise RuntimeError(message)

    monkeypatch.setattr(ca, "external", external)
    f = _tiny(2.0)
    with pytest.warns(CompileWarning) as got:
        (fn,), path, _ = jit.compiled(f)
    assert fn is f and path is None
    lib = next(where.glob("*.so"))
    assert str(got[0].message).startswith(f"the compiled library {lib} does not load ({reason}); the graph runs "
                                          f"uncompiled")


def test_the_loaders_own_line_is_its_reason():
    path = Path("/c/gmt_period_x.so")
    message = f"Error in external:\n  other: no\n  Error code: {path}: cannot open shared object file\nmore"
    assert jit._load_error(message, path) == "cannot open shared object file"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="Linux /proc")
@pytest.mark.usefixtures("cache")
def test_the_compiler_runs_in_a_session_and_process_group_of_its_own(tmp_path):
    """So that the whole group (cc1, as, ld) can be killed on an interrupt: the compiler is the leader of its
    own session and process group (/proc/<pid>/stat: pid (comm) state ppid pgrp session), not this one's."""
    cc = _script(tmp_path / "statcc", "cat /proc/$$/stat >&2\nexit 3\n")
    with pytest.raises(SimulationError) as err:
        jit.compile_source(jit.c_source(_tiny(2.0)), cc)
    stat = re.search(r"exit code 3: (\d+) \(.*\) \S+ \d+ (\d+) (\d+)", str(err.value))
    assert stat is not None, str(err.value)
    pid, pgrp, session = map(int, stat.groups())
    assert pgrp == pid and session == pid
    assert session != os.getsid(0) and pgrp != os.getpgrp()


@pytest.mark.usefixtures("cache")
def test_a_compiler_that_cannot_be_started_is_named(tmp_path):
    """A compiler whose interpreter is missing: exec fails (ENOENT) when the process is started."""
    cc = _script(tmp_path / "orphancc", "")
    Path(cc).write_text("#!/nonexistent/interpreter\n")
    with pytest.raises(SimulationError, match=f"^the C compiler {re.escape(cc)} cannot be started: \\[Errno 2\\]"):
        jit.compile_source(jit.c_source(_tiny(2.0)), cc)


@pytest.mark.usefixtures("cache")
def test_an_interrupt_after_the_compiler_ended_is_raised_as_it_came(tmp_path, monkeypatch):
    """The compiler has exited and been reaped when the interrupt arrives: its process group is gone (no
    process to kill), and the KeyboardInterrupt itself reaches the caller."""
    cc = _script(tmp_path / "quickcc", "exit 0\n")
    communicate = subprocess.Popen.communicate

    def ended_then_interrupted(self, *args, **kwargs):
        communicate(self, *args, **kwargs)
        assert self.returncode == 0  # reaped
        raise KeyboardInterrupt

    monkeypatch.setattr(subprocess.Popen, "communicate", ended_then_interrupted)
    with pytest.raises(KeyboardInterrupt):
        jit.compile_source(jit.c_source(_tiny(2.0)), cc)


@pytest.mark.usefixtures("cache")
def test_the_fallback_warning_points_at_the_caller_of_compiled(monkeypatch):
    """Its stacklevel names the frame that called jit.compiled (here), counting the package's frames only:
    mutmut's trampolines (tools/mutation.py) add a frame of their own to every call, which a user's run
    does not have."""
    monkeypatch.setenv("GMT_MPC_CC", "nosuchcc")
    here, seen = sys._getframe(), []

    def spy(message, category=None, stacklevel=1, **kwargs):
        frames, frame = [], sys._getframe(1)  # from the frame that warned outwards
        while frame is not None:
            if f"{os.sep}mutmut{os.sep}" not in frame.f_code.co_filename:
                frames.append(frame)
            frame = frame.f_back
        seen.append((category, frames[stacklevel - 1] is here))

    monkeypatch.setattr(warnings, "warn", spy)
    jit.compiled(_tiny(2.0))
    assert seen == [(CompileWarning, True)]


@pytest.mark.parametrize("text", ["[1, 2]", '"a string"', "3", "null"])
@pytest.mark.usefixtures("cache")
def test_a_record_that_is_not_a_table_counts_as_none(tmp_path, text):
    """A record file that holds JSON but not an object: no record (the library is compiled again)."""
    cc = _script(tmp_path / "filecc", _WRITES_A_FILE)
    source = jit.c_source(_tiny(2.0))
    path, _ = jit.compile_source(source, cc)
    path.with_suffix(".json").write_text(text)
    assert jit.compile_record(path) == {}
    assert not jit.checked(path)
    again, secs = jit.compile_source(source, cc)
    assert again == path and secs > 0 and jit.checked(path)


@pytest.mark.usefixtures("cache")
def test_a_cache_directory_is_created_with_its_parents(tmp_path, monkeypatch):
    deep = tmp_path / "not" / "yet" / "there"
    monkeypatch.setenv("GMT_MPC_CACHE", str(deep))
    path, secs = jit.compile_source(jit.c_source(_tiny(2.0)), _script(tmp_path / "filecc", _WRITES_A_FILE))
    assert path.parent == deep and path.is_file() and jit.checked(path) and secs > 0


@pytest.mark.usefixtures("cache")
def test_the_library_is_built_inside_the_cache_directory(tmp_path, monkeypatch):
    """In a temporary folder of the cache directory (so that moving it into place is a rename on one file
    system), removed afterwards; not in the system's temporary directory."""
    where = jit.cache_dir()
    other = tmp_path / "systemtmp"
    other.mkdir()
    monkeypatch.setattr("tempfile.tempdir", str(other))
    said = tmp_path / "args"
    cc = _script(tmp_path / "filecc", f'echo "$@" > {said}\n' + _WRITES_A_FILE)
    path, _ = jit.compile_source(jit.c_source(_tiny(2.0)), cc)
    words = said.read_text().split()
    lib, c_file = Path(words[words.index("-o") + 1]), Path(words[words.index("-o") + 2])
    assert lib.parent.parent == where and c_file.parent == lib.parent
    assert sorted(p.name for p in where.iterdir()) == sorted([path.name, path.with_suffix(".json").name])
    assert list(other.iterdir()) == []


@needs_cc
@pytest.mark.parametrize("strict", ["-fno-pie", "-Wl,--no-undefined"], ids=["no-default-pie", "no-undefined"])
@pytest.mark.usefixtures("cache")
def test_a_stricter_toolchain_still_builds_a_library_that_loads(tmp_path, monkeypatch, strict):
    """A compiler that does not make position-independent code unless told (-fno-pie: many do not default
    to PIE), or a linker that refuses undefined symbols (sin is libm's): the library still builds and loads,
    without a warning."""
    monkeypatch.setenv("GMT_MPC_CC", _script(tmp_path / "strictcc", f'exec {CC} {strict} "$@"\n'))
    x = ca.SX.sym("x", 2)
    f = ca.Function("gmt_period", [x], [ca.sin(x)])
    with warnings.catch_warnings():
        warnings.simplefilter("error", CompileWarning)
        (fn,), path, secs = jit.compiled(f)
    assert path is not None and secs > 0
    np.testing.assert_allclose(np.asarray(fn([1.0, 2.0])).ravel(), np.sin([1.0, 2.0]), rtol=1e-15, atol=0)


@pytest.mark.usefixtures("cache")
def test_the_record_says_what_was_compiled_and_how_long_it_took(tmp_path):
    """compile_s within the call's wall time, the compiler command as words, the source's line count."""
    cc = _script(tmp_path / "filecc", _WRITES_A_FILE)
    source = jit.c_source(_tiny(2.0))
    before = time.perf_counter()
    path, secs = jit.compile_source(source, cc)
    wall = time.perf_counter() - before
    record = jit.compile_record(path)
    assert 0 < secs <= wall and record["compile_s"] == secs
    assert record["compiler"].split() == [cc, *jit.FLAGS]
    assert source.endswith("\n") and record["source_lines"] == len(source.splitlines()) > 10
    assert json.loads(path.with_suffix(".json").read_text()) == record
