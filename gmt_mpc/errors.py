"""The package's exception tree.

Every error gmt-mpc raises on purpose derives from :class:`GmtMpcError`, so a caller (and the CLI) can
catch one type. Bad values are also :class:`ValueError`, bad types also :class:`TypeError`, so code that
expects the built-in types keeps working. The warning classes (:class:`LemmaWarning`, :class:`CompileWarning`)
are here too, with :func:`caller_level` (so that a warning points at the user's line). Messages name the
library's parameters (``overrides``, ``resume=True``); the CLI names its flags.
"""

from __future__ import annotations

import os
import sys


class GmtMpcError(Exception):
    """Base class of every error raised by gmt-mpc."""


class ParameterError(GmtMpcError, ValueError):
    """A parameter has a value that breaks a rule (the message names the parameter and the rule)."""


class ParameterTypeError(GmtMpcError, TypeError):
    """A parameter has the wrong type."""


class FieldError(ParameterError):
    """A field of a parameter record breaks a rule: the message is ``"<record>.<field> <rule>"``.

    ``field`` and ``rule`` are kept apart so that a loader that knows the record by another name (the
    scenario section ``quadrotor`` for ``QuadrotorParams``) can name the field its own way.
    """

    def __init__(self, record: str, field: str, rule: str) -> None:
        super().__init__(f"{record}.{field} {rule}")
        self.record, self.field, self.rule = record, field, rule


class UnknownNameError(ParameterError):
    """A name (discretisation, solver, terrain, ...) that is not one of the known choices."""


class BackendUnavailableError(UnknownNameError):
    """A known QP backend whose solver is not installed here (the message says how to install it)."""


class SolverError(GmtMpcError):
    """A QP backend failed in a way that cannot be reported as a status."""


class ConfigError(ParameterError):
    """A scenario file or override breaks a rule; the message names the key (``section.key``)."""


class SimulationError(GmtMpcError):
    """The closed loop could not run (not a divergence, which is reported in the summary)."""


class OutputError(GmtMpcError):
    """Results cannot be written where asked (the message names the path, the reason and what was kept)."""


class LemmaWarning(UserWarning):
    """A choice breaks a sufficient condition of the paper (Lemma 1's bound on z_0)."""


class CompileWarning(UserWarning):
    """A graph runs uncompiled (CasADi's virtual machine: the same results, slower) although compiling was not
    turned off: no such compiler, a failed compile, an unusable binary cache or a binary that does not load."""


def caller_level() -> int:
    """The ``stacklevel`` of the first frame outside this package, for the function that calls this one to
    warn with: the warning points at the user's line, however deep in the package it was raised."""
    root = os.path.dirname(os.path.abspath(__file__))
    frame, level = sys._getframe(2), 2  # 1 is the function that warns
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(root + os.sep):
        frame, level = frame.f_back, level + 1
    return level
