"""C code generation and compilation of CasADi Functions, cached on disk by a hash of the generated source.

With a C compiler (``$GMT_MPC_CC``, else ``$CC``, else ``cc``, ``gcc`` or ``clang`` on the path;
``GMT_MPC_CC=none`` turns compilation off) a Function's C code is compiled once into a shared library under
:func:`cache_dir`, named by a hash of the source and the compiler: a changed graph is a new library, an
unchanged one is loaded without compiling.

**The cache is checked, never trusted.** Each library has a record (``.json``) with its size and sha256,
moved into place before the library itself; a library is loaded only when its bytes match its record, and is
compiled again (atomically replaced) when they do not or when there is no record, so a truncated, empty or
foreign file is rebuilt instead of being loaded (a truncated library crashes the process with SIGBUS).
The compiler runs in its own process group, killed whole on any exception (an interrupt included). Not
guarded against: a library changed in place between its check and its load (every writer here replaces files
atomically), a record rewritten to match a bad library.

:func:`compiled` falls back to the Function itself (CasADi's virtual machine: the same results, slower) when
there is no compiler; unless compiling was turned off (``GMT_MPC_CC=none``) it says why, once per process and
reason, with a :class:`~gmt_mpc.errors.CompileWarning`: no such compiler, a failed compile (its exit code and
output), an unusable cache directory (named, with ``$GMT_MPC_CACHE``), or a checked library that does not load.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import casadi as ca

from ..errors import CompileWarning, SimulationError
from ..stops import signal_name

#: Compiler flags. ``-fno-math-errno`` lets sqrt be one instruction (the same correctly rounded result);
#: nothing that reassociates or fuses floating-point operations, so the results stay the Python engine's.
FLAGS = ("-O2", "-fno-math-errno")


def cache_dir() -> Path:
    """Where compiled graphs are kept: ``$GMT_MPC_CACHE``, else ``$XDG_CACHE_HOME/gmt-mpc`` (``~/.cache``)."""
    env = os.environ.get("GMT_MPC_CACHE")
    if env:
        return Path(env)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "gmt-mpc"


def _requested() -> tuple[str, str] | None:
    """The compiler asked for, as ``(variable, value)`` (``GMT_MPC_CC`` first, then ``CC``), or None."""
    for var in ("GMT_MPC_CC", "CC"):
        if os.environ.get(var):
            return var, os.environ[var]
    return None


def compiler() -> str | None:
    """The C compiler used for the graph, or None (``GMT_MPC_CC=none`` turns compilation off)."""
    asked = _requested()
    if asked is not None and asked[1] == "none":
        return None
    for cand in ([asked[1]] if asked else ["cc", "gcc", "clang"]):
        path = shutil.which(cand)
        if path:
            return path
    return None


def c_source(*functions: ca.Function) -> str:
    """The C code CasADi generates for ``functions`` (one file, no header)."""
    gen = ca.CodeGenerator("gmt_period.c", {"with_header": False})
    for fn in functions:
        gen.add(fn)
    return gen.dump()


def _sha256(path: Path) -> str:
    """The sha256 of a file's bytes (hex)."""
    with path.open("rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def compile_record(binary: Path) -> dict[str, Any]:
    """What was recorded when ``binary`` was compiled (``compile_s``, ``compiler``, ``source_lines``, ``size``,
    ``sha256``), or ``{}`` when there is no readable record."""
    try:
        record = json.loads(binary.with_suffix(".json").read_text())
    except (OSError, ValueError):
        return {}
    return record if isinstance(record, dict) else {}


def checked(binary: Path) -> bool:
    """Whether ``binary`` exists and its size and sha256 are those of its record (False without a record)."""
    record = compile_record(binary)
    try:
        return (binary.stat().st_size == record.get("size")
                and _sha256(binary) == record.get("sha256"))
    except OSError:
        return False


def _run(cmd: list[str]) -> subprocess.CompletedProcess[str]:
    """``cmd`` run to its end in a process group of its own, output captured.

    On any exception while it runs (KeyboardInterrupt, the CLI's SIGTERM/SIGHUP included) the whole group is
    killed, the compiler driver and what it started (``cc1``, ``as``, ``ld``), then the exception re-raised:
    ``subprocess.run`` would kill the driver only.
    """
    try:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)
    except OSError as exc:
        raise SimulationError(f"the C compiler {cmd[0]} cannot be started: {exc}") from exc
    with proc:
        try:
            out, err = proc.communicate()
        except BaseException:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            raise
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def _failure(proc: subprocess.CompletedProcess[str]) -> str:
    """How a compile failed: the exit code (or signal), then stderr, else stdout, else ``no output``."""
    code = (f"killed by {signal_name(-proc.returncode)}" if proc.returncode < 0
            else f"exit code {proc.returncode}")
    text = proc.stderr.strip() or proc.stdout.strip()
    return f"{code}: {text[:500]}" if text else f"{code}, no output"


def compile_source(source: str, cc: str) -> tuple[Path, float]:
    """The shared library of a generated C source, from the cache or compiled now: ``(path, seconds)``.

    The file name is a hash of the source and of the compiler, so any change to the graph is a new binary.
    A cached library is used only when :func:`checked` against its record; otherwise it is compiled again.
    Written atomically, the record (with the library's size and sha256) before the library: a reader sees a
    library with its own record, or one that fails the check (and compiles it again).

    Raises
    ------
    SimulationError
        The compiler cannot be started, fails (the message has its exit code and output) or writes no library.
    OSError
        The cache directory cannot be created or written.
    """
    digest = hashlib.sha256(f"{cc} {' '.join(FLAGS)}\n{source}".encode()).hexdigest()[:24]
    out = cache_dir().absolute() / f"gmt_period_{digest}.so"  # CasADi searches its own folders for a relative path
    if checked(out):
        return out, 0.0
    out.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        c_file = Path(tmp) / "gmt_period.c"
        c_file.write_text(source)
        lib = Path(tmp) / "lib.so"
        proc = _run([cc, *FLAGS, "-shared", "-fPIC", "-o", str(lib), str(c_file), "-lm"])
        if proc.returncode != 0:
            raise SimulationError(f"compiling the generated C code with {cc} failed ({_failure(proc)})")
        if not lib.is_file():
            raise SimulationError(f"compiling the generated C code with {cc} wrote no library "
                                  f"({_failure(proc)})")
        secs = time.perf_counter() - t0
        record = Path(tmp) / "record.json"
        record.write_text(json.dumps({"compile_s": secs, "compiler": " ".join([cc, *FLAGS]),
                                      "source_lines": source.count("\n"), "size": lib.stat().st_size,
                                      "sha256": _sha256(lib)}))
        os.replace(record, out.with_suffix(".json"))
        os.replace(lib, out)
    return out, secs


def _load_error(message: str, path: Path) -> str:
    """The loader's reason in CasADi's message about ``path`` (which lists every directory CasADi tried)."""
    tried = f"Error code: {path}: "
    for line in message.splitlines():
        if line.strip().startswith(tried):
            return line.strip()[len(tried):]
    return message.strip().splitlines()[0] if message.strip() else "no reason given"


#: The reasons already warned about in this process (:func:`_uncompiled`).
_WARNED: set[str] = set()


def _uncompiled(functions: tuple[ca.Function, ...], key: str,
                reason: str) -> tuple[list[ca.Function], None, float]:
    """``functions`` themselves, with a :class:`CompileWarning` giving ``reason`` (once per ``key``)."""
    if key not in _WARNED:
        _WARNED.add(key)
        warnings.warn(f"{reason}; the graph runs uncompiled (CasADi's virtual machine: the same results, "
                      f"slower); GMT_MPC_CC=none turns compiling off without this warning",
                      CompileWarning, stacklevel=3)
    return list(functions), None, 0.0


def compiled(*functions: ca.Function, extra: str = "") -> tuple[list[ca.Function], Path | None, float]:
    """``functions`` from their compiled library (built now or found in the cache), or themselves when there
    is no compiler: ``(functions, library or None, seconds spent compiling)``. ``extra`` is C code compiled
    into the same library, after CasADi's (it may call the functions by name).

    Every fallback but ``GMT_MPC_CC=none`` warns (:class:`~gmt_mpc.errors.CompileWarning`, once per process
    and reason): no such compiler, a failed compile, an unusable cache directory, a library that does not load.
    """
    cc = compiler()
    if cc is None:
        asked = _requested()
        if asked is not None and asked[1] == "none":
            return list(functions), None, 0.0
        what = f"{asked[0]}={asked[1]}: no such C compiler on the path" if asked else \
            "no C compiler (cc, gcc or clang) on the path"
        return _uncompiled(functions, what, what)
    try:
        path, secs = compile_source(c_source(*functions) + extra, cc)
    except SimulationError as exc:
        return _uncompiled(functions, f"compile {cc}", str(exc))
    except OSError as exc:
        return _uncompiled(functions, f"cache {cache_dir()}",
                           f"the binary cache {cache_dir()} cannot be used ({exc}); set $GMT_MPC_CACHE to a "
                           f"writable directory")
    try:
        return [ca.external(f.name(), str(path)) for f in functions], path, secs
    except RuntimeError as exc:
        return _uncompiled(functions, f"load {path}", f"the compiled library {path} does not load "
                                                      f"({_load_error(str(exc), path)})")

