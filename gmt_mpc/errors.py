"""The package's exception tree.

Every error gmt-mpc raises on purpose derives from :class:`GmtMpcError`, so a caller (and the CLI) can
catch one type. Bad values are also :class:`ValueError`, bad types also :class:`TypeError`, so code that
expects the built-in types keeps working.
"""

from __future__ import annotations


class GmtMpcError(Exception):
    """Base class of every error raised by gmt-mpc."""


class ParameterError(GmtMpcError, ValueError):
    """A parameter has a value that breaks a rule (the message names the parameter and the rule)."""


class ParameterTypeError(GmtMpcError, TypeError):
    """A parameter has the wrong type."""


class UnknownNameError(ParameterError):
    """A name (discretisation, solver, terrain, ...) that is not one of the known choices."""


class SolverError(GmtMpcError):
    """A QP backend failed in a way that cannot be reported as a status."""


class ConfigError(ParameterError):
    """A scenario file or override breaks a rule; the message names the key (``section.key``)."""


class SimulationError(GmtMpcError):
    """The closed loop could not run (not a divergence, which is reported in the summary)."""
