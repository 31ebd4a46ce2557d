"""Confidence intervals of a sweep's retention probabilities: one vehicle's, and two vehicles' difference.

A sweep runs every vehicle on the same seeds (the same sensor errors, target and wind), so two vehicles'
outcomes at a grid point are *paired*: each seed gives a 2 x 2 table cell (both kept the target, only the
first, only the second, neither). The difference of the two retention probabilities gets Newcombe's
hybrid score interval for paired data (Newcombe 1998, "Improved confidence intervals for the difference
between binomial proportions based on paired data", Statistics in Medicine 17, 2635-2650, method 10),
built from the two Wilson score intervals and the phi correlation of the table. An interval for independent
samples would ignore that the vehicles share their seeds and, for outcomes that go together, be too wide.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: The confidence level of every interval a sweep writes.
CONFIDENCE = 0.95
#: How the intervals are computed, as written into aggregate.json.
METHODS = {
    "vehicle": "Wilson score interval, 95 % (scipy.stats.binomtest(k, n).proportion_ci(method='wilson'))",
    "difference": ("Newcombe's hybrid score interval for paired proportions, 95 % (Newcombe 1998, Stat. Med. 17, "
                   "2635-2650, method 10): the two vehicles run on the same seeds"),
}


def wilson(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion ``k / n`` (Wilson 1927), by scipy.

    Parameters
    ----------
    k, n : int
        Successes and trials, ``0 <= k <= n``, ``n >= 1``.
    confidence : float
        Two-sided confidence level.

    Returns
    -------
    tuple of float
        ``(low, high)``.
    """
    from scipy.stats import binomtest

    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


@dataclass(frozen=True)
class PairedDifference:
    """``p1 - p2`` of two paired proportions, with its interval and the table it came from."""

    both: int  #: seeds on which both kept the target
    first_only: int
    second_only: int
    neither: int
    diff: float  #: (first_only - second_only) / n
    low: float
    high: float

    @property
    def n(self) -> int:
        return self.both + self.first_only + self.second_only + self.neither


def _phi(both: int, first_only: int, second_only: int, neither: int) -> float:
    """Newcombe's (1998) phi of the paired table, 0 when a margin is empty, with his correction of a
    positive ``AD - BC`` by ``n / 2`` (a negative one is kept)."""
    n = both + first_only + second_only + neither
    margins = ((both + first_only), (second_only + neither), (both + second_only), (first_only + neither))
    if min(margins) == 0:
        return 0.0
    cross = both * neither - first_only * second_only
    if cross > n / 2:
        cross -= n / 2
    elif cross > 0:
        cross = 0
    return cross / math.sqrt(math.prod(margins))


def paired_difference(both: int, first_only: int, second_only: int, neither: int,
                      confidence: float = CONFIDENCE) -> PairedDifference:
    """Newcombe's hybrid score interval for ``p1 - p2`` on paired data (Newcombe 1998, method 10).

    ``p1 = (both + first_only) / n`` and ``p2 = (both + second_only) / n``; with the Wilson intervals
    ``(l1, u1)``, ``(l2, u2)`` and the table's phi,
    ``low = D - sqrt((p1 - l1)^2 - 2 phi (p1 - l1)(u2 - p2) + (u2 - p2)^2)`` and
    ``high = D + sqrt((p2 - l2)^2 - 2 phi (p2 - l2)(u1 - p1) + (u1 - p1)^2)``.
    """
    counts = (both, first_only, second_only, neither)
    n = sum(counts)
    if n < 1 or min(counts) < 0:
        raise ValueError(f"paired table {counts} must have counts >= 0 and at least one pair")
    k1, k2 = both + first_only, both + second_only
    p1, p2 = k1 / n, k2 / n
    (l1, u1), (l2, u2) = wilson(k1, n, confidence), wilson(k2, n, confidence)
    phi = _phi(*counts)
    d = p1 - p2
    below = math.sqrt(max(0.0, (p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2))
    above = math.sqrt(max(0.0, (p2 - l2) ** 2 - 2 * phi * (p2 - l2) * (u1 - p1) + (u1 - p1) ** 2))
    return PairedDifference(*counts, diff=d, low=d - below, high=d + above)
