"""Robustness maps: the intervals against hand values and a second computation, the paired table of a
difference, the heatmap's cells from a hand-made aggregate, one-, two- and three-key sweeps, the sweep file,
the two scale keys and bad input."""

import json
import math

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.stats import norm

from gmt_mpc import cli, plots
from gmt_mpc.build import load
from gmt_mpc.errors import ConfigError
from gmt_mpc.intervals import paired_difference, wilson
from gmt_mpc.sim.exogenous import generate
from gmt_mpc.sweeps import aggregate, differences, read_plan, sweep

Z = norm.ppf(0.975)
SHORT = ["duration_s=2"]


def wilson_by_hand(k: int, n: int) -> tuple[float, float]:
    """Wilson (1927): (p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)."""
    p = k / n
    centre, half = p + Z * Z / (2 * n), Z * math.sqrt(p * (1 - p) / n + Z * Z / (4 * n * n))
    return (centre - half) / (1 + Z * Z / n), (centre + half) / (1 + Z * Z / n)


def test_wilson_hand_values():
    assert wilson(0, 10) == pytest.approx((0.0, Z**2 / (10 + Z**2)), abs=1e-12)  # 0.2775
    assert wilson(10, 10) == pytest.approx((10 / (10 + Z**2), 1.0), abs=1e-12)
    assert wilson(2, 2)[0] == pytest.approx(0.3424, abs=1e-4)
    assert wilson(50, 100) == pytest.approx((0.4038, 0.5962), abs=1e-4)


@given(st.integers(1, 500).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_is_the_closed_form(kn):
    assert wilson(*kn) == pytest.approx(wilson_by_hand(*kn), abs=1e-9)


def test_paired_difference_published_value():
    # Fagerland, Lydersen & Laake, "Statistical Analysis of Contingency Tables" (2017), ch. 8: complete
    # response before/after consolidation therapy (Cavo et al., 2012), Newcombe's square-and-add interval
    d = paired_difference(59, 6, 16, 80)
    assert (d.diff, d.low, d.high) == pytest.approx((-0.0621, -0.1186, -0.0046), abs=5e-5)
    assert d.n == 161


def square_and_add_independent(k1: int, k2: int, n: int) -> tuple[float, float]:
    """Newcombe's (1998a) method 10 for two independent proportions: the paired one with phi = 0."""
    (l1, u1), (l2, u2) = wilson_by_hand(k1, n), wilson_by_hand(k2, n)
    p1, p2 = k1 / n, k2 / n
    return p1 - p2 - math.hypot(p1 - l1, u2 - p2), p1 - p2 + math.hypot(p2 - l2, u1 - p1)


def test_paired_difference_without_correlation_is_the_independent_interval():
    # a * d - b * c = 0: phi = 0, so the paired interval is the independent square-and-add one
    d = paired_difference(6, 3, 4, 2)
    assert (d.low, d.high) == pytest.approx(square_and_add_independent(9, 10, 15), abs=1e-9)


def test_correlated_outcomes_narrow_the_interval():
    # the same margins, outcomes that go together: a narrower interval than for independent samples
    d = paired_difference(45, 5, 0, 50)
    lo, hi = square_and_add_independent(50, 45, 100)
    assert lo < d.low < d.diff < d.high < hi


@given(st.lists(st.integers(0, 40), min_size=4, max_size=4).filter(lambda c: sum(c) > 0))
def test_paired_difference_properties(counts):
    a, b, c, d = counts
    one, other = paired_difference(a, b, c, d), paired_difference(a, c, b, d)
    assert -1.0 - 1e-12 <= one.low <= one.diff <= one.high <= 1.0 + 1e-12
    assert (other.low, other.high) == pytest.approx((-one.high, -one.low), abs=1e-12)  # swap the vehicles


def test_paired_difference_refuses_an_empty_table():
    with pytest.raises(ValueError, match="at least one pair"):
        paired_difference(0, 0, 0, 0)


def rows_of(outcomes: dict[int, list[tuple[float, float]]]) -> pd.DataFrame:
    """Rows of a hand-made sweep: point -> [(proposed retention, fixed retention) per seed]."""
    rows = []
    for point, seeds in outcomes.items():
        for seed, pair in enumerate(seeds):
            for vehicle, r in zip(("proposed", "fixed-altitude"), pair, strict=True):
                rows.append({"point": point, "seed": seed, "vehicle": vehicle, "a": point % 2, "b": point // 2,
                             "error": None, "fov_retention": r, "gamma_min": 1.0, "fallback_rate": 0.0})
    return pd.DataFrame(rows)


def test_differences_count_the_paired_table():
    rows = rows_of({0: [(1.0, 1.0), (1.0, 0.5), (1.0, 0.9), (0.2, 1.0), (0.3, 0.4)]})
    d = differences(rows, ["a", "b"]).iloc[0]
    assert (d["both_kept"], d["first_only"], d["second_only"], d["neither"]) == (1, 2, 1, 1)
    assert d["pair"] == "proposed - fixed-altitude" and d["retention_diff"] == pytest.approx(0.2)
    ref = paired_difference(1, 2, 1, 1)
    assert (d["diff_lo"], d["diff_hi"]) == (ref.low, ref.high)
    agg = aggregate(rows, ["a", "b"]).set_index("vehicle")
    assert agg.loc["proposed", "kept"] == 3 and agg.loc["fixed-altitude", "kept"] == 2
    assert agg.loc["proposed", ["retention_lo", "retention_hi"]].tolist() == list(wilson(3, 5))


def test_no_difference_without_the_fixed_altitude_vehicle():
    rows = rows_of({0: [(1.0, 1.0)]})
    assert differences(rows[rows["vehicle"] == "proposed"], ["a", "b"]).empty


def test_heatmap_cells_hold_the_aggregate():
    # 2 x-levels (a) by 2 y-levels (b); point = a + 2 b. Proposed keeps 4, 3, 2, 1 of 4; fixed 1, 2, 3, 4.
    outcomes = {p: [(1.0 if s < 4 - p else 0.0, 1.0 if s <= p else 0.0) for s in range(4)] for p in range(4)}
    rows = rows_of(outcomes)
    agg, diff = aggregate(rows, ["a", "b"]), differences(rows, ["a", "b"])
    fig = plots.robustness_map(agg, diff, ["a", "b"])
    proposed, fixed, delta = (ax.images[0].get_array() for ax in fig.axes if ax.images)
    assert np.allclose(proposed, [[1.0, 0.75], [0.5, 0.25]])  # rows: b = 0, 1; columns: a = 0, 1
    assert np.allclose(fixed, [[0.25, 0.5], [0.75, 1.0]])
    assert np.allclose(delta, [[0.75, 0.25], [-0.25, -0.75]])
    first = fig.axes[0]
    assert [t.get_text() for t in first.get_xticklabels()] == ["0", "1"] and first.get_xlabel() == "a"
    lo, hi = wilson(3, 4)
    assert f"0.75\n[{lo:.2f}, {hi:.2f}]" in [t.get_text() for t in first.texts]
    plt.close(fig)


def test_heatmap_leaves_a_missing_cell_empty():
    rows = rows_of({0: [(1.0, 1.0)], 1: [(0.0, 1.0)], 2: [(1.0, 0.0)]})  # no point 3 (a = 1, b = 1)
    fig = plots.robustness_map(aggregate(rows, ["a", "b"]), differences(rows, ["a", "b"]), ["a", "b"])
    cells = fig.axes[0].images[0].get_array()
    assert cells.mask.tolist() == [[False, False], [False, True]] and cells[1, 0] == 1.0
    plt.close(fig)


def test_map_needs_two_keys():
    rows = rows_of({0: [(1.0, 1.0)]})
    with pytest.raises(ValueError, match="two grid keys"):
        plots.robustness_map(aggregate(rows, ["a"]), differences(rows, ["a"]), ["a"])


@pytest.mark.parametrize("grid, maps", [
    ({"guidance.epsilon_m": [1.5, 2.0]}, False),
    ({"guidance.epsilon_m": [1.5, 2.0], "target.accel_scale": [0.5, 1.0]}, True),
    ({"guidance.epsilon_m": [2.0], "target.accel_scale": [1.0], "disturbance.translational_scale": [1.0]}, False),
])
def test_sweep_writes_a_map_for_two_keys_a_line_plot_for_one_and_a_note_for_three(tmp_path, grid, maps):
    out = tmp_path / "sw"
    res = sweep("paper-nominal", grid, seeds=2, workers=1, overrides=SHORT, out=out, progress=False)
    assert (out / "robustness.png").is_file() == maps and (out / "retention.png").is_file()
    assert any("no robustness map" in n and f"has {len(grid)}" in n for n in res.notes) == (len(grid) > 2)
    body = json.loads((out / "aggregate.json").read_text())
    assert body["keys"] == list(grid) and "Newcombe" in body["intervals"]["difference"]
    first = body["vehicles"][0]
    assert {"runs", "kept", "retention_p", "retention_lo", "retention_hi"} <= set(first)
    assert first["retention_p"] == first["kept"] / first["runs"]
    assert len(body["differences"]) == len(res.aggregate) // 2
    assert (out / "differences.csv").is_file()


def test_sweep_file_runs_through_the_cli(tmp_path, capsys):
    plan = tmp_path / "plan.toml"
    plan.write_text('[sweep]\nscenario = "paper-nominal"\nseeds = 3\nset = ["duration_s=2"]\n'
                    '[sweep.grid]\n"guidance.epsilon_m" = [1.5, 2.0]\n"target.accel_scale" = [1.0, 2.0]\n')
    out = tmp_path / "sw"
    assert cli.main(["sweep", "--file", str(plan), "--seeds", "2", "--workers", "1", "--out", str(out),
                     "--quiet"]) == 0
    manifest = json.loads((out / "sweep.json").read_text())
    assert manifest["request"]["seeds"] == [0, 1] and manifest["runs"] == 8  # --seeds replaced the file's 3
    assert (out / "robustness.png").is_file()


def test_shipped_stress_map_file_has_at_least_100_seeds_and_two_keys():
    plan = read_plan("sweeps/stress-map.toml")
    assert plan["seeds"] >= 100 and len(plan["grid"]) == 2
    for key, values in plan["grid"].items():  # every grid value is a valid scenario
        for v in values:
            load(plan["scenario"], [*plan["overrides"], f"{key}={v}"])


@pytest.mark.parametrize("text, match", [
    (None, "cannot be read"),
    ("[sweep\n", "is not valid TOML"),
    ('scenario = "paper-nominal"\n', "must hold one \\[sweep\\] table"),
    ('[sweep]\nscenario = "paper-nominal"\nseed = 3\n', "sweep \\('seed'\\) must be one of .*did you mean 'seeds'"),
    ("[sweep]\nseeds = 3\n", "sweep.scenario \\(None\\) must be"),
    ('[sweep]\nscenario = "paper-nominal"\ngrid = 3\n', "sweep.grid \\(3\\) must be a table"),
    ('[sweep]\nscenario = "paper-nominal"\nset = "duration_s=2"\n', "sweep.set .* must be a list"),
])
def test_bad_sweep_files_are_one_line(tmp_path, capsys, text, match):
    plan = tmp_path / "plan.toml"
    if text is not None:
        plan.write_text(text)
    with pytest.raises(ConfigError, match=match):
        read_plan(plan)
    code = cli.main(["sweep", "--file", str(plan), "--out", str(tmp_path / "sw")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and err.startswith("gmt-mpc: error: ")


def test_file_with_grid_or_scenario_is_refused(tmp_path, capsys):
    code = cli.main(["sweep", "paper-nominal", "--file", "sweeps/stress-map.toml", "--grid", "seed=1,2",
                     "--out", str(tmp_path / "sw")])
    err = capsys.readouterr().err
    assert code == 2 and "scenario, --grid cannot be given with it" in err and not (tmp_path / "sw").exists()


def test_scale_keys_scale_the_world_exactly():
    window = ["duration_s=45"]  # the z wind starts at 40 s
    base = load("paper-accel-error", window)
    scaled = load("paper-accel-error", [*window, "target.accel_scale=1.5", "disturbance.translational_scale=2"])
    e0, e1 = generate(base), generate(scaled)
    assert np.array_equal(e1.target_accel[:, :2], 1.5 * e0.target_accel[:, :2])
    assert np.array_equal(e1.w[:, :3], 2.0 * e0.w[:, :3]) and np.array_equal(e1.w[:, 3:], e0.w[:, 3:])
    assert np.abs(e0.w[:, :3]).max() > 0  # the wind blows in this window


@pytest.mark.parametrize("key", ["target.accel_scale", "disturbance.translational_scale"])
def test_negative_scale_is_refused(key):
    with pytest.raises(ConfigError, match=rf"{key} \(-1.0\) must be >= 0"):
        load("paper-nominal", [f"{key}=-1.0"])


def test_a_third_vehicle_gets_its_panel_and_its_difference():
    rows = rows_of({0: [(1.0, 0.0), (1.0, 1.0)], 1: [(0.0, 0.0), (1.0, 0.0)]})
    nmpc = rows[rows["vehicle"] == "proposed"].assign(vehicle="nmpc-fov", fov_retention=1.0)
    rows = pd.concat([rows, nmpc], ignore_index=True)
    diff = differences(rows, ["a", "b"])
    assert sorted(set(diff["pair"])) == ["nmpc-fov - fixed-altitude", "proposed - fixed-altitude"]
    third = diff[(diff["pair"] == "nmpc-fov - fixed-altitude") & (diff["point"] == 0)].iloc[0]
    assert (third["both_kept"], third["first_only"], third["second_only"], third["neither"]) == (1, 1, 0, 0)
    fig = plots.robustness_map(aggregate(rows, ["a", "b"]), diff, ["a", "b"])
    titles = [ax.get_title() for ax in fig.axes if ax.images]
    assert len(titles) == 5 and titles[2].endswith("(fixed altitude, eq. 29)")  # the baseline after the others
    assert titles[3:] == ["difference: nmpc-fov - fixed-altitude", "difference: proposed - fixed-altitude"]
    plt.close(fig)


def test_a_repeated_grid_value_is_refused_from_the_cli_and_from_a_mapping():
    """Found by a review: a repeated grid value ran the same point twice (repeated seeds were refused)."""
    from gmt_mpc.errors import ConfigError
    from gmt_mpc.sweeps import _grid

    for grid in (["translational.R=1,1"], {"translational.R": [1.0, 1.0]}):
        with pytest.raises(ConfigError, match=r"translational.R .* has a repeat"):
            _grid(grid)
    assert _grid({"translational.R": [1.0, 2.0]}) == {"translational.R": [1.0, 2.0]}
