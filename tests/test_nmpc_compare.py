"""The comparison's table over seeds (gmt_mpc.nmpc.compare.seeds_table): k/n, Wilson intervals, same runs."""

from scipy.stats import binomtest

from gmt_mpc.nmpc import compare


def row(case, seed, kept, diverged=None, factor="hills", level="2 m / 20 m"):
    r = {"set": "stress", "case": case, "seed": seed, "factor": factor, "level": level, "error": None,
         "diverged_vehicle": diverged}
    for name, k in zip(compare.THREE, kept, strict=True):
        r[f"{name}.fov_retention"] = 1.0 if k else 0.9
    return r


def test_counts_kept_runs_on_the_runs_both_sets_hold_with_wilson_intervals():
    rt = [row("a", 0, (1, 0, 1)), row("a", 1, (1, 1, 1), diverged="nmpc-fov"), row("b", 0, (0, 0, 0)),
          row("c", 0, (1, 1, 1))]  # "c" has no converged run: left out of every column
    conv = [row("a", 0, (1, 0, 0)), row("a", 1, (1, 1, 1)), row("b", 0, (1, 1, 1))]
    text = compare.seeds_table(rt, conv)
    ci = binomtest(2, 3).proportion_ci(method="wilson")
    assert f"2/3 [{ci.low:.2f}, {ci.high:.2f}]" in text
    all_row = next(line for line in text.splitlines() if line.startswith("| **all**"))
    # proposed 2/3; fixed-altitude 1/3; converged NMPC 2/3 (a/0 lost, b/0 kept); real-time 1/3 (a/1 diverged)
    assert [c.strip("* ").split(" ")[0] for c in all_row.split("|")[2:-1]] == ["2/3", "1/3", "2/3", "1/3"]
    assert all_row.split("|")[2].strip("* ").endswith("; 0.967")  # proposed: (1 + 1 + 0.9) / 3
    assert "3 runs (seeds 0, 1)" in text
    assert "| diverged | 0 | 0 | 0 | 1 |" in text
