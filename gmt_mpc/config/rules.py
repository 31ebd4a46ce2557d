"""The small checks the schema's ``validate`` methods are written with; each raises a one-line ConfigError."""

from __future__ import annotations

import difflib

from ..errors import ConfigError


def rule(ok: bool, message: str) -> None:
    """Raise ``ConfigError(message)`` unless ``ok``."""
    if not ok:
        raise ConfigError(message)


def positive(where: str, value: float) -> None:
    """``where`` must be > 0."""
    rule(value > 0, f"{where} ({value}) must be > 0")


def nonnegative(where: str, values: tuple[float, ...] | float) -> None:
    """``where`` (a number or each of a tuple) must be >= 0; the message names the first that is not."""
    vals = values if isinstance(values, tuple) else (values,)
    bad = next((i for i, val in enumerate(vals) if not val >= 0), None)  # the message only when it breaks
    if bad is not None:
        name = f"{where}[{bad}]" if isinstance(values, tuple) else where
        raise ConfigError(f"{name} ({vals[bad]}) must be >= 0")


def one_of(where: str, value: str, options: tuple[str, ...]) -> None:
    """``where`` must be one of ``options``; the error suggests the nearest."""
    if value not in options:
        near = difflib.get_close_matches(value, options, n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise ConfigError(f"{where} ({value!r}) must be one of {', '.join(map(repr, options))}{hint}")
