"""The generic TOML <-> dataclass converter: tables become schema dataclasses and back.

Unknown keys fail with the nearest known one, wrong types with the expected type, each as a
:class:`~gmt_mpc.errors.ConfigError` naming the key. :func:`dumps` writes a fully resolved scenario that
:func:`from_dict` reads back unchanged.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import types
import typing
from typing import Any

import tomli_w

from ..errors import ConfigError, FieldError
from .schema import Scenario


@functools.cache
def fields(cls: type) -> dict[str, tuple[Any, Any]]:
    """``name -> (type, default)`` of the init fields of dataclass ``cls`` (resolved once per class)."""
    hints = typing.get_type_hints(cls)
    return {f.name: (hints[f.name], f.default) for f in dataclasses.fields(cls) if f.init}


def _convert(value: Any, tp: Any, where: str) -> Any:
    """``value`` from TOML as type ``tp`` (floats accept integers), or a ConfigError naming ``where``."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where} ({value!r}) must be a table")
        return _build(tp, value, where)
    if origin in (types.UnionType, typing.Union):
        args = typing.get_args(tp)
        if type(None) in args and value is None:
            return None
        # the value's own type first: an integer option stays an integer (osqp's max_iter = 1, not 1.0)
        for arg in sorted(args, key=lambda a: a is not type(value)):
            if arg is not type(None) and _matches(value, arg):
                return _convert(value, arg, where)
        names = " or ".join(getattr(a, "__name__", str(a)) for a in args if a is not type(None))
        raise ConfigError(f"{where} ({value!r}) must be {names}")
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where} ({value!r}) must be a table")
        _, val_tp = typing.get_args(tp)
        return {str(k): _convert(v, val_tp, f"{where}.{k}") for k, v in value.items()}
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where} ({value!r}) must be an array")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where} has {len(value)} values, must have {len(args)}")
        return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if not _matches(value, tp):
        kind = {float: "a number", bool: "true or false"}.get(tp, getattr(tp, "__name__", str(tp)))
        raise ConfigError(f"{where} ({value!r}) must be {kind}")
    if tp is float:
        try:
            out = float(value)
        except OverflowError:  # an int beyond float's range; its size, not its digits (str() stops at 4300)
            raise ConfigError(f"{where} (an integer of {value.bit_length()} bits) must be finite: it is too large "
                              "for a float") from None
        if not math.isfinite(out):
            raise ConfigError(f"{where} ({value!r}) must be finite")
        return out
    return value


def _matches(value: Any, tp: Any) -> bool:
    """Whether ``value`` can stand for a plain type ``tp`` (bool is not a number)."""
    if tp is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(tp, type):
        return isinstance(value, tp)
    return True


def _build(cls: type, data: dict[str, Any], where: str) -> Any:
    """Dataclass ``cls`` from a TOML table, defaults for missing keys."""
    known = fields(cls)
    prefix = f"{where}." if where else ""
    for key in data:
        if key not in known:
            near = difflib.get_close_matches(key, known, n=1)
            hint = f" (did you mean {prefix}{near[0]}?)" if near else ""
            shown = key if key.isprintable() else repr(key)[1:-1]  # a key with a newline stays on one line
            raise ConfigError(f"unknown key {prefix}{shown}{hint}")
    kwargs = {k: _convert(v, known[k][0], f"{prefix}{k}") for k, v in data.items()}
    try:
        return cls(**kwargs)
    except FieldError as exc:  # a record that checks itself (QuadrotorParams): name the field by its key
        raise ConfigError(f"{prefix}{exc.field} {exc.rule}") from None


def check_types(obj: Any) -> None:
    """Check the field types of a dataclass built in Python (``Scenario(seed=1.5)``) as a file's are.

    Raises ConfigError naming the key, exactly as :func:`from_dict` would for the same values in a file.
    """
    _build(type(obj), to_dict(obj), "")


def from_dict(data: dict[str, Any]) -> Scenario:
    """A validated :class:`Scenario` from a TOML-like dict."""
    return _build(Scenario, data, "").validate()


def to_dict(obj: Any) -> Any:
    """The TOML-ready dict of a dataclass (tuples as lists)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if isinstance(obj, tuple | list):
        return [to_dict(v) for v in obj]
    return obj


def dumps(scenario: Scenario) -> str:
    """The fully resolved scenario as TOML."""
    return tomli_w.dumps(to_dict(scenario))
