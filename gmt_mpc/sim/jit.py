"""C code generation and compilation of CasADi Functions, cached on disk by a hash of the generated source.

With a C compiler (``$GMT_MPC_CC``, else ``$CC``, else ``cc``, ``gcc`` or ``clang`` on the path;
``GMT_MPC_CC=none`` turns compilation off) a Function's C code is compiled once into a shared library under
:func:`cache_dir`, named by a hash of the source and the compiler: a changed graph is a new library, an
unchanged one is loaded without compiling. :func:`compiled` falls back to the Function itself (CasADi's
virtual machine) when there is no compiler.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import casadi as ca

from ..errors import SimulationError

#: Compiler flags. ``-fno-math-errno`` lets sqrt be one instruction (the same correctly rounded result);
#: nothing that reassociates or fuses floating-point operations, so the results stay the Python engine's.
FLAGS = ("-O2", "-fno-math-errno")


def cache_dir() -> Path:
    """Where compiled graphs are kept: ``$GMT_MPC_CACHE``, else ``$XDG_CACHE_HOME/gmt-mpc`` (``~/.cache``)."""
    env = os.environ.get("GMT_MPC_CACHE")
    if env:
        return Path(env)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "gmt-mpc"


def compiler() -> str | None:
    """The C compiler used for the graph, or None (``GMT_MPC_CC=none`` turns compilation off)."""
    name = os.environ.get("GMT_MPC_CC") or os.environ.get("CC")
    if name == "none":
        return None
    for cand in ([name] if name else ["cc", "gcc", "clang"]):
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


def compile_source(source: str, cc: str) -> tuple[Path, float]:
    """The shared library of a generated C source, from the cache or compiled now: ``(path, seconds)``.

    The file name is a hash of the source and of the compiler, so any change to the graph is a new binary.
    Written atomically: a library is complete or absent.
    """
    digest = hashlib.sha256(f"{cc} {' '.join(FLAGS)}\n{source}".encode()).hexdigest()[:24]
    out = cache_dir() / f"gmt_period_{digest}.so"
    if out.exists():
        return out, 0.0
    out.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        c_file = Path(tmp) / "gmt_period.c"
        c_file.write_text(source)
        lib = Path(tmp) / "lib.so"
        cmd = [cc, *FLAGS, "-shared", "-fPIC", "-o", str(lib), str(c_file), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise SimulationError(f"compiling the period graph with {cc} failed: {proc.stderr.strip()[:500]}")
        secs = time.perf_counter() - t0
        record = Path(tmp) / "record.json"
        record.write_text(json.dumps({"compile_s": secs, "compiler": " ".join([cc, *FLAGS]),
                                      "source_lines": source.count("\n")}))
        os.replace(record, out.with_suffix(".json"))
        os.replace(lib, out)
    return out, secs


def compile_record(binary: Path) -> dict[str, Any]:
    """What was recorded when ``binary`` was compiled (``compile_s``, ``compiler``, ``source_lines``)."""
    try:
        return json.loads(binary.with_suffix(".json").read_text())
    except (OSError, ValueError):
        return {}


def compiled(*functions: ca.Function) -> tuple[list[ca.Function], Path | None, float]:
    """``functions`` from their compiled library (built now or found in the cache), or themselves when there
    is no compiler: ``(functions, library or None, seconds spent compiling)``."""
    cc = compiler()
    if cc is None:
        return list(functions), None, 0.0
    path, secs = compile_source(c_source(*functions), cc)
    return [ca.external(f.name(), str(path)) for f in functions], path, secs
