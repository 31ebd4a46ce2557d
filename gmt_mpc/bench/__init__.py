"""Benchmarks of the QP backends on the fallback QPs of eq. (50), and of backends driving the closed loop.

Times are measured here and printed; tests never assert on them. Instances come from two sources
(:mod:`.instances`):

* every QP call of real closed-loop runs of the bundled scenarios (started low, ``z = 1 m``, so that the
  altitude constraint is needed), with the shipped tuning and with Table 2's (``paper-literal``);
* seeded random error states, half of them with the closed form breaking the bound, for both
  discretisations and two (P, N).

Every answer is validated and compared with the exact solver's (:mod:`.timing`); :mod:`.report` writes
the tables and the ECDF plot, :mod:`.closed_loop` runs a scenario with each backend.
"""

from .closed_loop import closed_loop_benchmark, closed_loop_markdown, same_outcome
from .instances import LOW_START, InstanceSet, random_sets, random_states, recorded
from .report import claims, ecdf_figure, ecdf_png, machine, markdown, save_raw, sizes_markdown
from .timing import (
                     SHIFT_US,
                     SIZES,
                     SUCCESS_TOL,
                     TIGHT,
                     call_times_us,
                     can_warm_start,
                     exact_against_daqp,
                     qp_benchmark,
                     variants,
)

__all__ = ["LOW_START", "SHIFT_US", "SIZES", "SUCCESS_TOL", "TIGHT", "InstanceSet", "call_times_us", "can_warm_start",
           "claims", "closed_loop_benchmark", "closed_loop_markdown", "ecdf_figure", "ecdf_png", "exact_against_daqp",
           "machine", "markdown", "qp_benchmark", "random_sets", "random_states", "recorded", "same_outcome",
           "save_raw", "sizes_markdown", "variants"]
