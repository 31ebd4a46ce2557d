"""Where scenarios come from: the bundled ones, TOML files, and :func:`load` (a file plus overrides)."""

from __future__ import annotations

import difflib
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from ..errors import ConfigError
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


def read(source: str | Path) -> dict[str, Any]:
    """The raw TOML dict of a bundled scenario name or a file path."""
    path = Path(source)
    if isinstance(source, str) and not source.endswith(".toml") and not path.exists():
        entry = resources.files("gmt_mpc.scenarios").joinpath(f"{source}.toml")
        if "/" in source or not entry.is_file():  # the names are read only for the message
            names = bundled()
            near = difflib.get_close_matches(source, names, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise ConfigError(f"unknown scenario {source!r}{hint}; bundled: {', '.join(names)}")
        text = entry.read_text(encoding="utf-8")
        where = f"scenario {source!r}"
    else:
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"cannot read scenario file {str(path)!r}: {exc.strerror or exc}") from None
        except UnicodeDecodeError:
            raise ConfigError(f"cannot read scenario file {str(path)!r}: not UTF-8 text") from None
        where = str(path)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"invalid TOML in {where}: {exc}") from None


def load(source: str | Path = "paper-nominal", overrides: tuple[str, ...] | list[str] = (),
         **changes: Any) -> Scenario:
    """Load a scenario and check the rules of its data (no physics: see :func:`gmt_mpc.build.load`).

    Parameters
    ----------
    source : str or path
        A bundled scenario name (``gmt_mpc.config.bundled()``) or a TOML file.
    overrides : sequence of str
        ``"section.key=value"`` assignments (the CLI's ``--set``).
    **changes
        Top-level fields to replace (``seed=3``, ``duration_s=20.0``).
    """
    data = read(source)
    for assignment in overrides:
        apply_override(data, assignment)
    for key, value in changes.items():
        set_key(data, key, value)
    return from_dict(data)

