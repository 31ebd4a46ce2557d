"""The stress grid's findings, on its short version (benchmarks/stress_grid.py runs the full one, 275 runs).

What the full grid found, and these tests check on one seed (docs/paper-notes.md, "Stress grid"): Quad1
never diverges and its motors saturate on at most 1 % of control steps; within the tilt authority both
vehicles keep the target; at 1.3 times the authority Quad1 keeps it better than Quad2. "Quad1 at least as
well as Quad2" does not hold everywhere: just past the authority, or over short steep hills, it may not.
"""

import itertools

import pytest

from gmt_mpc.bench import stress

SHORT = stress.cases(short=True)


@pytest.fixture(scope="module")
def rows():
    return list(stress.run(SHORT, seeds=[0], workers=1))


def test_short_grid_covers_every_kind_of_stress():
    assert {c.factor for c in SHORT} == {"base", "wind", "hills"}
    assert max(c.ratio for c in SHORT) > 1.0 > min(c.ratio for c in SHORT)


def test_quad1_never_diverges_nor_saturates(rows):
    assert [r for r in rows if r["error"] or r["diverged_at_s"] is not None] == []
    assert max(r["q1_saturated_fraction"] for r in rows) <= stress.MAX_SATURATED_FRACTION


def test_within_the_authority_both_keep_the_target(rows):
    base = [r for r in rows if r["factor"] == "base" and r["ratio"] <= 0.9]
    assert base and all(r["q1_retention"] == 1.0 and r["q2_retention"] == 1.0 for r in base)


def test_beyond_the_authority_the_law_helps(rows):
    far = [r for r in rows if r["ratio"] == 1.3]
    assert len(far) == 3 and all(r["q1_retention"] > r["q2_retention"] for r in far)
    assert {r["factor"]: r["q2_retention"] < 1.0 for r in far} == {"base": True, "wind": True, "hills": True}


def test_violations_name_each_broken_claim():
    row = {"error": None, "diverged_at_s": 12.0, "q1_retention": 0.5, "q2_retention": 0.9,
           "q1_saturated_fraction": 0.02}
    assert [v.split()[0] for v in stress.violations(row)] == ["diverged", "Quad1", "Quad1"]
    assert stress.violations({"error": "boom"}) == ["run failed: boom"]


def test_burst_shape():
    segs = stress.burst(30.0, 2.0)
    accel = {s["start_s"]: s["accel_mps2"][0] for s in segs}
    assert accel[30.0] == 1.0 and accel[31.0] == 2.0 and accel[36.0] == 1.0 and accel[37.0] == 0.0
    assert accel[51.0] == -2.0 and accel[57.0] == 0.0
    # the burst and its braking cancel: the speed at the end is the start's 0.4 m/s^2 x 5 s = 2 m/s
    times = sorted(accel)
    assert sum(accel[t] * (b - t) for t, b in itertools.pairwise(times)) == pytest.approx(2.0)
