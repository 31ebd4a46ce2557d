"""Small argument checks shared by the public constructors.

Each check raises :class:`~gmt_mpc.errors.ParameterError` or :class:`~gmt_mpc.errors.ParameterTypeError`
with a one-line message that names the parameter, its value and the rule it breaks.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable
from numbers import Real

import numpy as np

from .errors import ParameterError, ParameterTypeError, UnknownNameError


def real(name: str, value: object) -> float:
    """Return ``value`` as a finite float, or raise naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, Real | np.floating | np.integer):
        raise ParameterTypeError(f"{name} ({value!r}) must be a real number")
    try:
        out = float(value)
    except OverflowError:
        out = math.inf
    if not math.isfinite(out):
        raise ParameterError(f"{name} ({value!r}) must be finite")
    return out


def positive(name: str, value: object) -> float:
    """Return ``value`` as a float > 0."""
    out = real(name, value)
    if out <= 0.0:
        raise ParameterError(f"{name} ({value!r}) must be > 0")
    return out


def nonnegative(name: str, value: object) -> float:
    """Return ``value`` as a float >= 0."""
    out = real(name, value)
    if out < 0.0:
        raise ParameterError(f"{name} ({value!r}) must be >= 0")
    return out


def integer(name: str, value: object, minimum: int | None = None) -> int:
    """Return ``value`` as an int (``minimum`` inclusive)."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ParameterTypeError(f"{name} ({value!r}) must be an integer")
    out = int(value)
    if minimum is not None and out < minimum:
        raise ParameterError(f"{name} ({out}) must be >= {minimum}")
    return out


def finite_vector(name: str, value: object, size: int) -> np.ndarray:
    """Return ``value`` as a finite float vector of length ``size``."""
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except OverflowError:  # an int beyond the float range
        raise ParameterError(f"{name} must be finite (an entry is too large for a float)") from None
    except (TypeError, ValueError) as exc:
        raise ParameterTypeError(f"{name} ({value!r}) must be a vector of {size} real numbers") from exc
    if arr.size != size:
        raise ParameterError(f"{name} has length {arr.size}, must have length {size}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} ({arr.tolist()}) must be finite")
    return arr


def choice(name: str, value: object, options: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``options``, else raise with the options and a suggestion."""
    opts = sorted(options)
    if not isinstance(value, str) or value not in opts:
        near = difflib.get_close_matches(str(value), opts, n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise UnknownNameError(f"{name} ({value!r}) must be one of {', '.join(map(repr, opts))}{hint}")
    return value


def horizon_steps(name: str, value: object, Ts: float) -> int:
    """A horizon in steps from ``int`` steps or ``"<seconds>s"``.

    Examples
    --------
    >>> horizon_steps("P", "0.3s", 0.1)
    3
    """
    if isinstance(value, str):
        text = value.strip()
        if not text.endswith("s"):
            raise ParameterError(f"{name} ({value!r}) must be an integer number of steps or seconds like '3s'")
        try:
            seconds = float(text[:-1])
        except ValueError as exc:
            raise ParameterError(f"{name} ({value!r}) must be an integer number of steps or seconds like '3s'"
                                 ) from exc
        steps = seconds / Ts
        if not math.isfinite(steps) or abs(steps - round(steps)) > 1e-9 * max(1.0, abs(steps)):
            raise ParameterError(f"{name} ({value!r}) must be a whole number of sampling periods Ts ({Ts} s)")
        if round(steps) < 1:  # the value as written and in steps (integer() would show only the steps)
            raise ParameterError(f"{name} ({value!r}, {round(steps)} steps) must be at least 1 step ({Ts} s)")
        return round(steps)
    return integer(name, value, minimum=1)
