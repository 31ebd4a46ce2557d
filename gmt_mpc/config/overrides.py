"""The one parser of ``KEY=VALUE`` overrides and ``KEY=V1,V2,...`` grid specs.

A value is a TOML value (``2``, ``1.5``, ``[1, 2, 3]``, ``"exact"``); a bare word that is not TOML is a
string (``terrain.kind=hills``). Errors name the library parameter they came in through (``overrides``
or ``grid``), which the CLI shows as its flag.
"""

from __future__ import annotations

import dataclasses
import difflib
import sys
import tomllib
import typing
from collections.abc import Sequence
from typing import Any

import tomli_w

from ..errors import ConfigError
from .schema import Scenario
from .toml_io import fields


def parse_value(param: str, key: str, text: str) -> Any:
    """``text`` as a TOML value, or as a bare-word string; a ConfigError naming ``param`` and ``key``."""
    text = text.strip()
    if not text:
        raise ConfigError(f"{param} {key}: empty value")
    if any(ord(c) < 32 and c != "\t" for c in text):  # a newline would end the value and start another key
        raise ConfigError(f"{param} {key}: the value {text!r} holds a newline or control character; a value "
                          "is one line")
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except RecursionError:
        raise ConfigError(f"{param} {key}: the value is nested too deeply") from None
    except tomllib.TOMLDecodeError:
        if any(c in text for c in "[]{}\"'=,"):
            raise ConfigError(f"{param} {key}: cannot parse value {text!r} as TOML") from None
        return text
    except ValueError:  # tomllib reads an integer with int(), which refuses more digits than Python's limit
        raise ConfigError(f"{param} {key}: an integer of more than {sys.get_int_max_str_digits()} digits") from None


def assignment(key: str, value: Any) -> str:
    """The ``KEY=VALUE`` override that :func:`parse_value` reads back as ``value`` (tables inline)."""
    return f"{key}={inline(value)}"


def inline(value: Any) -> str:
    """``value`` as one line of TOML: tables and arrays of tables inline (tomli_w writes them as sections)."""
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {inline(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(inline(v) for v in value) + "]"
    return tomli_w.dumps({"v": value})[4:].strip()


def apply_override(data: dict[str, Any], override: str) -> None:
    """Apply ``KEY=VALUE`` (dotted key, TOML value; bare words are strings) to a raw scenario dict."""
    key, sep, text = override.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"overrides {override!r} must look like KEY=VALUE, e.g. translational.N=2")
    set_key(data, key, parse_value("overrides", key, text), "overrides: ")


def set_key(data: dict[str, Any], key: str, value: Any, context: str = "") -> None:
    """Put ``value`` at dotted ``key`` of a raw scenario dict, if the key names a scenario field.

    Inside a table field (``translational.qp_settings``) any key is accepted: the table's own options.
    """
    parts = key.split(".")
    node: Any = data
    cls: Any = Scenario
    for i, part in enumerate(parts):
        if typing.get_origin(cls) is dict:  # a free-form table: its keys are the solver's options
            known = {part: (typing.get_args(cls)[1], None)}
        else:
            known = fields(cls) if dataclasses.is_dataclass(cls) else {}
        if part not in known:
            near = difflib.get_close_matches(part, known, n=1)
            hint = f" (did you mean {'.'.join([*parts[:i], near[0]])}?)" if near else ""
            raise ConfigError(f"{context}unknown key {key}{hint}")
        cls = known[part][0]
        if i == len(parts) - 1:
            node[part] = value
        else:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"{context}{'.'.join(parts[: i + 1])} is not a table")


def parse_grid(specs: Sequence[str]) -> dict[str, list[Any]]:
    """``["translational.N=2,3", ...]`` -> ``{"translational.N": [2, 3]}``; values as :func:`parse_value`.

    Raises ConfigError naming the spec for a missing ``=``, an empty value list, or a repeated key.
    """
    grid: dict[str, list[Any]] = {}
    for spec in specs:
        key, sep, text = spec.partition("=")
        key = key.strip()
        if not sep or not key or not text.strip():
            raise ConfigError(f"grid {spec!r} must look like KEY=V1,V2,... e.g. translational.N=2,3")
        if key in grid:
            raise ConfigError(f"grid {key} is given twice")
        grid[key] = [parse_value("grid", key, v) for v in _split(text)]
    return grid


def _split(text: str) -> list[str]:
    """Comma-separated values; brackets keep their commas (``Q=[1,2,3],[4,5,6]``)."""
    out, depth, cur = [], 0, ""
    for ch in text:
        depth += ch in "[{"
        depth -= ch in "]}"
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    return [*out, cur]
