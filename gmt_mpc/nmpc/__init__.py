"""The ``nmpc-fov`` vehicle (issue 15): a FOV-constrained nonlinear MPC on eq. (6), the baseline a control
researcher reaches for, flown beside the paper's two vehicles.

Modules: :mod:`.ocp` (the optimal-control problem), :mod:`.solver` (solvers by name, warm start, deadline,
cached JIT), :mod:`.vehicle` (the guidance step the simulator calls). This module holds only
:class:`Outcome`, so that the summary can read the log without importing a solver.
"""

from __future__ import annotations

import enum


class Outcome(enum.IntEnum):
    """What happened to one guidance step's solve (the code stored in the ``nlp_status`` log column)."""

    NONE = -1  #: no NLP (the paper's vehicles)
    OK = 0
    LATE = 1  #: took longer than the deadline: the shifted previous plan was applied
    FAILED = 2  #: the solver failed or raised: the shifted previous plan was applied
