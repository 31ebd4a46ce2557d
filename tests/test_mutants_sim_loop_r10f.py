"""sim/jit.py: what the sim-loop mutation run of round ten left alive in ``compiler`` and ``compiled`` (part F
of its new survivors): the default compilers and their order, ``GMT_MPC_CC=none`` with a program of that
name on the path, the warning when there is no compiler at all, and one warning per failing compiler, cache
directory and library (not one for all of them)."""

from __future__ import annotations

import ctypes
import re
import sys
import warnings
from pathlib import Path

import pytest

from gmt_mpc.errors import CompileWarning
from gmt_mpc.sim import jit
from tests.test_jit_cache import _script, _tiny, _value, cache  # noqa: F401  (cache: a fixture)

#: A fake compiler's last arguments are "-o <lib> <source> -lm": this one writes a file that is no library.
_WRITES_GARBAGE = 'while [ "$1" != "-o" ]; do shift; done\necho garbage > "$2"\n'


def _only_path(monkeypatch: pytest.MonkeyPatch, folder: Path) -> None:
    """``folder`` as the whole $PATH, and no compiler asked for ($GMT_MPC_CC, $CC unset)."""
    monkeypatch.setenv("PATH", str(folder))
    monkeypatch.delenv("GMT_MPC_CC", raising=False)
    monkeypatch.delenv("CC", raising=False)


def _compile_warnings(f) -> tuple[list[str], tuple]:
    """jit.compiled(f)'s CompileWarning messages (every warning shown) and its result."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        got = jit.compiled(f)
    return [str(w.message) for w in caught if w.category is CompileWarning], got


def test_the_default_compilers_are_cc_then_gcc_then_clang(tmp_path, monkeypatch):
    """Without $GMT_MPC_CC and $CC: the first of cc, gcc, clang on the path (names by hand, from the
    docstring), else None."""
    bin_ = tmp_path / "bin"
    bin_.mkdir()
    for name in ("cc", "gcc", "clang"):
        _script(bin_ / name, "exit 3\n")
    _only_path(monkeypatch, bin_)
    order = []
    for name in ("cc", "gcc", "clang"):
        order.append(jit.compiler())
        (bin_ / name).unlink()
    assert order == [str(bin_ / "cc"), str(bin_ / "gcc"), str(bin_ / "clang")]
    assert jit.compiler() is None


@pytest.mark.usefixtures("cache")
def test_none_turns_compiling_off_even_with_a_program_named_none_on_the_path(tmp_path, monkeypatch):
    """GMT_MPC_CC=none is the request "no compiling", not the name of a program to look up: with an
    executable ``none`` (and ``cc``) on the path, nothing is run, no warning, the Function itself, 0 s."""
    bin_, ran = tmp_path / "bin", tmp_path / "ran"
    bin_.mkdir()
    for name in ("none", "cc"):
        _script(bin_ / name, f"echo {name} >> {ran}\n" + _WRITES_GARBAGE)
    _only_path(monkeypatch, bin_)
    monkeypatch.setenv("GMT_MPC_CC", "none")
    assert jit.compiler() is None
    f = _tiny(2.0)
    said, ((fn,), path, secs) = _compile_warnings(f)
    assert said == [] and fn is f and path is None and secs == 0.0
    assert not ran.exists() and list(jit.cache_dir().glob("*")) == []
    assert _value(fn) == [2.0, 4.0]


@pytest.mark.usefixtures("cache")
def test_compiling_turned_off_spends_no_time_compiling(monkeypatch):
    """jit.compiled's third value is the seconds spent compiling: none at all when compiling is off."""
    monkeypatch.setenv("GMT_MPC_CC", "none")
    f, g = _tiny(2.0), _tiny(3.0)
    fns, path, secs = jit.compiled(f, g)
    assert fns[0] is f and fns[1] is g and len(fns) == 2 and path is None and secs == 0.0 and type(secs) is float


@pytest.mark.usefixtures("cache")
def test_no_compiler_on_the_path_says_which_were_looked_for(tmp_path, monkeypatch):
    """No $GMT_MPC_CC, no $CC, and none of cc, gcc, clang on the path: the Function itself, with the warning
    naming the three (its text by hand, case included)."""
    empty = tmp_path / "empty"
    empty.mkdir()
    _only_path(monkeypatch, empty)
    f = _tiny(2.0)
    said, ((fn,), path, secs) = _compile_warnings(f)
    assert fn is f and path is None and secs == 0.0
    assert len(said) == 1
    assert said[0].startswith("no C compiler (cc, gcc or clang) on the path; the graph runs uncompiled")


@pytest.mark.usefixtures("cache")
def test_each_failing_compiler_is_warned_about_once(tmp_path, monkeypatch):
    """Two compilers that fail: each gets its warning (naming it), once in the process."""
    a, b = (_script(tmp_path / name, "exit 3\n") for name in ("failcc_a", "failcc_b"))
    said = []
    for cc in (a, a, b, b):
        monkeypatch.setenv("GMT_MPC_CC", cc)
        messages, (_, path, _) = _compile_warnings(_tiny(2.0))
        assert path is None
        said.append([m.split(";")[0] for m in messages])
    assert said == [[f"compiling the generated C code with {a} failed (exit code 3, no output)"], [],
                    [f"compiling the generated C code with {b} failed (exit code 3, no output)"], []]


@pytest.mark.usefixtures("cache")
def test_each_unusable_cache_directory_is_warned_about_once(tmp_path, monkeypatch):
    """Two cache paths through a file (neither can be created): each gets its warning, once."""
    (tmp_path / "afile").write_text("")
    monkeypatch.setenv("GMT_MPC_CC", _script(tmp_path / "filecc", _WRITES_GARBAGE))
    first, second = tmp_path / "afile" / "c1", tmp_path / "afile" / "c2"
    said = []
    for where in (first, first, second, second):
        monkeypatch.setenv("GMT_MPC_CACHE", str(where))
        messages, (_, path, _) = _compile_warnings(_tiny(2.0))
        assert path is None
        said.append([re.sub(r" \(.*", "", m) for m in messages])
    assert said == [[f"the binary cache {first} cannot be used"], [],
                    [f"the binary cache {second} cannot be used"], []]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's dlopen messages (path: reason)")
@pytest.mark.usefixtures("cache")
def test_each_library_that_does_not_load_is_warned_about_once_with_the_loaders_reason(tmp_path, monkeypatch):
    """A compiler that writes a file that is no library: two graphs are two libraries, each warned about
    once, with the dynamic loader's own reason (dlopen's, read here through ctypes), not CasADi's first
    line."""
    monkeypatch.setenv("GMT_MPC_CC", _script(tmp_path / "garbagecc", _WRITES_GARBAGE))
    said = []
    for gain in (2.0, 2.0, 3.0, 3.0):
        f = _tiny(gain)
        messages, ((fn,), path, _) = _compile_warnings(f)
        assert fn is f and path is None
        said.append([m.split("; ")[0] for m in messages])
    libs = {}
    for lib in jit.cache_dir().glob("*.so"):
        with pytest.raises(OSError) as err:
            ctypes.CDLL(str(lib))
        libs[lib] = str(err.value).removeprefix(f"{lib}: ")
    assert len(libs) == 2 and all(reason and "\n" not in reason for reason in libs.values())
    expected = {f"the compiled library {lib} does not load ({reason})" for lib, reason in libs.items()}
    assert [len(s) for s in said] == [1, 0, 1, 0] and {said[0][0], said[2][0]} == expected
