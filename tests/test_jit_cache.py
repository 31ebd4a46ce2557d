"""The compiled engine's binary cache (gmt_mpc/sim/jit.py): corrupt binaries, an unusable cache directory,
missing and failing compilers, and an interrupted compile.

Each test compiles a tiny CasADi Function (well under a second), not the period graph. A corrupt library is
loaded in a child process: a truncated one would crash the process that loads it (SIGBUS).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import stat
import subprocess
import sys
import time
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from gmt_mpc.errors import CompileWarning, SimulationError
from gmt_mpc.sim import jit

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler")


def _tiny(gain: float) -> ca.Function:
    """y = gain * x on two numbers."""
    x = ca.SX.sym("x", 2)
    return ca.Function("gmt_period", [x], [gain * x])


def _value(fn: ca.Function) -> list[float]:
    return np.asarray(fn([1.0, 2.0])).ravel().tolist()


def _as_recorded(binary: Path) -> bool:
    """Whether ``binary``'s size and sha256 (computed here) are those written in its ``.json`` record."""
    record = json.loads(binary.with_suffix(".json").read_text())
    data = binary.read_bytes()
    return record.get("size") == len(data) and record.get("sha256") == hashlib.sha256(data).hexdigest()


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty cache directory as ``$GMT_MPC_CACHE``, the real compiler, and no warning given yet."""
    monkeypatch.setenv("GMT_MPC_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("CC", raising=False)
    if CC is not None:
        monkeypatch.setenv("GMT_MPC_CC", CC)
    monkeypatch.setattr(jit, "_WARNED", set(), raising=False)  # raising: to check the tests on older code
    return tmp_path / "cache"


def _script(path: Path, body: str) -> str:
    """An executable shell script (a fake compiler), its path."""
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return str(path)


#: Loads the tiny graph (gain 2) through jit.compiled in a fresh process, warnings as errors.
_CHILD = """
import json, warnings
import casadi as ca
from gmt_mpc.errors import CompileWarning
from gmt_mpc.sim import jit
warnings.simplefilter("error", CompileWarning)
x = ca.SX.sym("x", 2)
(fn,), path, secs = jit.compiled(ca.Function("gmt_period", [x], [2.0 * x]))
print(json.dumps({"y": [float(v) for v in fn([1.0, 2.0]).full().ravel()], "path": str(path), "secs": secs}))
"""


@needs_cc
@pytest.mark.parametrize("damage", ["truncated", "empty", "garbage"])
def test_a_corrupt_binary_is_detected_and_rebuilt(cache, damage):
    path, secs = jit.compile_source(jit.c_source(_tiny(2.0)), CC)
    size = path.stat().st_size
    assert secs > 0 and path.is_file()
    if damage == "truncated":
        os.truncate(path, size // 2)
    elif damage == "empty":
        os.truncate(path, 0)
    else:
        path.write_bytes(np.random.default_rng(0).integers(0, 256, size, dtype=np.uint8).tobytes())
    proc = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True, env=os.environ.copy(),
                          check=False)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["y"] == [2.0, 4.0]
    assert got["path"] == str(path) and got["secs"] > 0  # compiled again, in the same place
    assert _as_recorded(path) and path.stat().st_size == size


@needs_cc
@pytest.mark.parametrize("record", ["foreign-binary", "no-record", "older-record"])
def test_a_binary_that_does_not_match_its_record_is_rebuilt(cache, record):
    path_a, _ = jit.compile_source(jit.c_source(_tiny(2.0)), CC)
    path_b, _ = jit.compile_source(jit.c_source(_tiny(3.0)), CC)
    rec = path_a.with_suffix(".json")
    if record == "foreign-binary":  # a valid library, but not the one its record describes
        shutil.copyfile(path_b, path_a)
    elif record == "no-record":
        rec.unlink()
    else:  # a record without size and sha256: they are not known, so the binary is not loaded unchecked
        old = json.loads(rec.read_text())
        rec.write_text(json.dumps({k: old[k] for k in ("compile_s", "compiler", "source_lines")}))
    (fn,), path, secs = jit.compiled(_tiny(2.0))
    assert path == path_a and secs > 0
    assert _value(fn) == [2.0, 4.0]
    assert _as_recorded(path_a) and jit.compile_record(path_a)["sha256"] != jit.compile_record(path_b)["sha256"]


def _falls_back(match: str) -> None:
    """jit.compiled on the tiny graph falls back to the Function itself, with a CompileWarning matching."""
    f = _tiny(2.0)
    with pytest.warns(CompileWarning, match=match):
        (fn,), path, secs = jit.compiled(f)
    assert fn is f and path is None and secs == 0.0
    assert _value(fn) == [2.0, 4.0]


@needs_cc
def test_a_cache_path_through_a_file_falls_back_with_a_warning(cache, tmp_path, monkeypatch):
    (tmp_path / "afile").write_text("")
    bad = tmp_path / "afile" / "cache"
    monkeypatch.setenv("GMT_MPC_CACHE", str(bad))
    _falls_back(rf"binary cache {bad} cannot be used .*Not a directory.*\$GMT_MPC_CACHE")


@needs_cc
@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root writes to a read-only directory")
def test_a_read_only_cache_falls_back_with_a_warning(cache):
    cache.mkdir()
    cache.chmod(0o555)
    try:
        _falls_back(rf"binary cache {cache} cannot be used .*Permission denied.*\$GMT_MPC_CACHE")
    finally:
        cache.chmod(0o755)


def test_a_missing_compiler_warns_once_and_none_is_silent(cache, monkeypatch):
    monkeypatch.setenv("GMT_MPC_CC", "nosuchcc")
    _falls_back("GMT_MPC_CC=nosuchcc: no such C compiler")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert jit.compiled(_tiny(2.0))[1] is None  # once per process
        monkeypatch.setenv("GMT_MPC_CC", "none")
        monkeypatch.setattr(jit, "_WARNED", set())
        assert jit.compiled(_tiny(2.0))[1] is None  # a request: silent
    monkeypatch.delenv("GMT_MPC_CC")
    monkeypatch.setenv("CC", "nosuchcc")
    _falls_back("CC=nosuchcc: no such C compiler")


@pytest.mark.parametrize(("body", "said"), [("exit 3\n", "exit code 3, no output"),
                                            ("echo only on stdout\nexit 3\n", "exit code 3: only on stdout")],
                         ids=["silent", "stdout"])
def test_a_failing_compiler_gives_its_exit_code_and_output(cache, tmp_path, monkeypatch, body, said):
    cc = _script(tmp_path / "failcc", body)
    with pytest.raises(SimulationError, match=f"with {re.escape(cc)} failed \\({said}\\)$"):
        jit.compile_source(jit.c_source(_tiny(2.0)), cc)
    monkeypatch.setenv("GMT_MPC_CC", cc)
    _falls_back(f"with {re.escape(cc)} failed \\({said}\\)")


#: A fake compiler's last arguments are "-o <lib> <source> -lm"; these write the library their own way.
_OUTPUT = 'while [ "$1" != "-o" ]; do shift; done\n'


@pytest.mark.parametrize(("body", "said"), [("exit 0\n", "wrote no library"),
                                            (_OUTPUT + 'echo garbage > "$2"\n', "does not load")],
                         ids=["no-library", "garbage-library"])
def test_a_compiler_that_builds_no_shared_library_falls_back_with_a_warning(cache, tmp_path, monkeypatch,
                                                                            body, said):
    monkeypatch.setenv("GMT_MPC_CC", _script(tmp_path / "badcc", body))
    _falls_back(said)


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, dead but not yet reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return True


@pytest.mark.skipif(os.name != "posix", reason="process groups")
def test_an_interrupted_compile_kills_the_compilers_process_group(cache, tmp_path, monkeypatch):
    """The fake compiler starts a child (as cc starts cc1) and waits; KeyboardInterrupt arrives while the
    caller waits for it. Both must be gone afterwards, not only the driver, and at once: the caller gets the
    KeyboardInterrupt within 5 s, not when the child's 20 s sleep ends (which alone would free the wait were
    the group not the compiler's own)."""
    pids = tmp_path / "pids"
    cc = _script(tmp_path / "slowcc", f"sleep 20 &\necho $$ $! > {pids}.tmp\nmv {pids}.tmp {pids}\nwait\n")
    communicate, raised = subprocess.Popen.communicate, []

    def interrupted(self, *args, **kwargs):
        if self.args[0] != cc:
            return communicate(self, *args, **kwargs)
        deadline = time.monotonic() + 10
        while not pids.exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        raised.append(time.monotonic())
        raise KeyboardInterrupt

    monkeypatch.setattr(subprocess.Popen, "communicate", interrupted)
    try:
        with pytest.raises(KeyboardInterrupt):
            jit.compile_source(jit.c_source(_tiny(2.0)), cc)
        assert time.monotonic() - raised[0] < 5
        driver, child = map(int, pids.read_text().split())
        deadline = time.monotonic() + 5
        while (_alive(driver) or _alive(child)) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not _alive(driver) and not _alive(child)
    finally:
        if pids.exists():
            for pid in map(int, pids.read_text().split()):
                if _alive(pid):
                    os.kill(pid, 9)


@needs_cc
def test_an_interrupted_cache_write_never_leaves_a_library_without_its_record(cache, monkeypatch):
    """Stopped between the two moves into the cache: the record is there without its library (compiled again
    next time), never a library without its record (the order a concurrent reader relies on)."""
    real, moves = os.replace, []

    def stop_at_the_second(src, dst):
        moves.append(Path(dst).suffix)
        if len(moves) == 2:
            raise KeyboardInterrupt
        real(src, dst)

    monkeypatch.setattr(jit.os, "replace", stop_at_the_second)
    with pytest.raises(KeyboardInterrupt):
        jit.compiled(_tiny(2.0))
    monkeypatch.setattr(jit.os, "replace", real)
    libraries = list(cache.glob("*.so"))
    assert moves == [".json", ".so"] and libraries == []
    (fn,), path, secs = jit.compiled(_tiny(2.0))
    assert secs > 0 and _as_recorded(path) and _value(fn) == [2.0, 4.0]
