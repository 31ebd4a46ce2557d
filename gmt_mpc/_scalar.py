"""Scalar operations that work on Python floats and on CasADi symbols alike.

The guidance step (:mod:`gmt_mpc.guidance`, :mod:`gmt_mpc.sim.step`) is written once with these, so the
same definitions run numerically in the Python engine and build the symbolic graph of the compiled engine
(:mod:`gmt_mpc.sim.compiled`). On floats each function is the plain Python operation (the fast path, no
CasADi import); on anything else (``casadi.SX``, ``casadi.MX``) it is the CasADi operation. ``abs`` and
arithmetic need nothing: CasADi symbols implement them.
"""

from __future__ import annotations

import math
from functools import reduce
from typing import Any

import numpy as np

_NUM = (float, int, np.bool_)  # bool is an int; numpy's floats are floats


def _ca() -> Any:
    import casadi

    return casadi


def is_number(*xs: object) -> bool:
    """Whether every argument is a Python (or numpy) real number."""
    return all(isinstance(x, _NUM) for x in xs)


def fmax(a: Any, b: Any) -> Any:
    """``max(a, b)`` (Python's: ``a`` unless ``b > a``)."""
    if is_number(a, b):
        return b if b > a else a
    return _ca().fmax(a, b)


def fmin(a: Any, b: Any) -> Any:
    """``min(a, b)`` (Python's: ``a`` unless ``b < a``)."""
    if is_number(a, b):
        return b if b < a else a
    return _ca().fmin(a, b)


def sqrt(x: Any) -> Any:
    """The square root."""
    return math.sqrt(x) if is_number(x) else _ca().sqrt(x)


def where(cond: Any, a: Any, b: Any) -> Any:
    """``a if cond else b``; on symbols both are evaluated and one selected (``casadi.if_else``)."""
    if isinstance(cond, _NUM):
        return a if cond else b
    return _ca().if_else(cond, a, b)


def isfinite(x: Any) -> Any:
    """Whether ``x`` is neither NaN nor infinite (a 0/1 symbol on symbols)."""
    if is_number(x):
        return math.isfinite(x)
    ca = _ca()
    return ca.logic_and(x == x, ca.fabs(x) < math.inf)


def all_of(*conds: Any) -> Any:
    """Logical and of the arguments."""
    if all(isinstance(c, _NUM) for c in conds):
        return all(conds)
    ca = _ca()
    return reduce(ca.logic_and, conds)


def flag(cond: Any) -> Any:
    """A condition as the number 1.0 or 0.0 (the logs store flags as floats)."""
    if isinstance(cond, _NUM):
        return float(bool(cond))
    return _ca().if_else(cond, 1.0, 0.0)
