"""Where scenarios come from: the bundled ones, TOML files, and :func:`load` (a file plus overrides)."""

from __future__ import annotations

import difflib
import os
import stat
import sys
import tomllib
import warnings
from importlib import resources
from pathlib import Path
from typing import Any

from ..errors import ConfigError, ParameterTypeError, caller_level
from .overrides import apply_override, set_key
from .schema import Scenario
from .toml_io import from_dict


def bundled() -> dict[str, str]:
    """Names and one-line descriptions of the scenarios shipped with the package."""
    out = {}
    for entry in sorted(resources.files("gmt_mpc.scenarios").iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text(encoding="utf-8"))
            out[entry.name[:-5]] = str(data.get("description", "")).strip().splitlines()[0:1]
    return {k: (v[0] if v else "") for k, v in out.items()}


def _bundled_names() -> list[str]:
    """The names of the bundled scenarios (their files, not parsed)."""
    return sorted(e.name[:-5] for e in resources.files("gmt_mpc.scenarios").iterdir() if e.name.endswith(".toml"))


#: The largest scenario file read, bytes (a scenario is a few kB; this stops /dev/zero and the like).
MAX_FILE_BYTES = 16 * 2**20


def read(source: str | Path) -> dict[str, Any]:
    """The raw TOML dict of a bundled scenario name or a file path.

    A name of a bundled scenario is the bundled one, even if a file or folder of that name exists here (a
    warning says so for a file; write ``./name`` for it). A file must be a regular file
    of at most :data:`MAX_FILE_BYTES` (not a FIFO, a device or a folder).
    """
    if not isinstance(source, str | os.PathLike):
        raise ParameterTypeError(f"source ({source!r}) must be a bundled scenario name or a path to a TOML file")
    path = Path(source)
    names = _bundled_names()  # names only: parsing every bundled file costs ~15 ms per load
    if isinstance(source, str) and source in names:
        if path.is_file():
            warnings.warn(f"{source!r} is the bundled scenario, not the file {source!r} here (write ./{source} "
                          "for that one)", UserWarning, stacklevel=caller_level())
        text = resources.files("gmt_mpc.scenarios").joinpath(f"{source}.toml").read_text(encoding="utf-8")
        where = f"scenario {source!r}"
    elif isinstance(source, str) and not source.endswith(".toml") and not path.exists():
        near = difflib.get_close_matches(source, names, n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise ConfigError(f"unknown scenario {source!r}{hint}; bundled: {', '.join(names)}")
    else:
        text = _read_file(path)
        where = str(path)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"invalid TOML in {where}: {exc}") from None
    except ValueError:  # tomllib reads an integer with int(), which refuses more digits than Python's limit
        raise ConfigError(f"invalid TOML in {where}: an integer of more than {sys.get_int_max_str_digits()} "
                          "digits") from None
    except RecursionError:
        raise ConfigError(f"invalid TOML in {where}: nested too deeply") from None


def _read_file(path: Path) -> str:
    """A scenario file's text; ConfigError for anything but a readable regular UTF-8 file of sane size."""
    def fail(why: str) -> ConfigError:
        return ConfigError(f"cannot read scenario file {str(path)!r}: {why}")

    try:  # O_NONBLOCK: opening a FIFO does not wait for a writer
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise fail(exc.strerror or str(exc)) from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode) or st.st_size > MAX_FILE_BYTES:
        os.close(fd)
        if not stat.S_ISREG(st.st_mode):
            raise fail("not a regular file")
        raise fail(f"{st.st_size} bytes, more than the {MAX_FILE_BYTES} a scenario file may have")
    with os.fdopen(fd, "rb") as fh:
        data = fh.read(MAX_FILE_BYTES + 1)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise fail("not UTF-8 text") from None


def load(source: str | Path = "paper-nominal", overrides: tuple[str, ...] | list[str] = (),
         **changes: Any) -> Scenario:
    """Load a scenario and check the rules of its data (no physics: see :func:`gmt_mpc.build.load`).

    Parameters
    ----------
    source : str or path
        A bundled scenario name (``gmt_mpc.config.bundled()``) or a TOML file.
    overrides : sequence of str
        ``"section.key=value"`` assignments (the CLI's ``--set``); one string is one assignment.
    **changes
        Top-level fields to replace (``seed=3``, ``duration_s=20.0``).
    """
    if isinstance(overrides, str):  # one override
        overrides = [overrides]
    if not isinstance(overrides, list | tuple) or not all(isinstance(o, str) for o in overrides):
        raise ParameterTypeError(f"overrides ({overrides!r}) must be a list of 'KEY=VALUE' strings")
    data = read(source)
    for assignment in overrides:
        apply_override(data, assignment)
    for key, value in changes.items():
        set_key(data, key, value)
    return from_dict(data)

