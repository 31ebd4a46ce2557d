"""The ``nmpc-fov`` vehicle (issue 15): a FOV-constrained nonlinear MPC on eq. (6), the baseline a control
researcher reaches for, flown beside the paper's two vehicles.

Modules: :mod:`.ocp` (the optimal-control problem), :mod:`.solver` (solvers by name, warm start, deadline,
cached JIT), :mod:`.vehicle` (the guidance step the simulator calls). This module holds only
:class:`Outcome`, so that the summary can read the log without importing a solver.
"""

from __future__ import annotations

import enum


class Outcome(enum.IntEnum):
    """What happened to one guidance step's solve (the code stored in the ``nlp_status`` log column).

    The fallback chain (:class:`gmt_mpc.nmpc.solver.NMPCSolver`): the solver, then on a failure the same QP
    on a fresh solver (``sqp-rti``) and the ``nmpc.fallback`` solvers, while the deadline has not passed;
    if none solved in time, the shifted previous plan while it is at most ``nmpc.plan_max_age`` steps old,
    else the safe input (``nmpc.safe_input``).
    """

    NONE = -1  #: no NLP (the paper's vehicles)
    OK = 0
    LATE = 1  #: took longer than the deadline: the shifted previous plan was applied
    FAILED = 2  #: every solver of the chain failed or raised: the shifted previous plan was applied
    RECOVERED = 3  #: the solver failed, a retry or a fallback solver solved in time: its answer was applied
    LATE_SAFE = 4  #: late, and the plan older than ``nmpc.plan_max_age``: the safe input was applied
    FAILED_SAFE = 5  #: failed, and the plan older than ``nmpc.plan_max_age``: the safe input was applied

    @property
    def solved(self) -> bool:
        """A fresh answer was applied."""
        return self in (Outcome.OK, Outcome.RECOVERED)
