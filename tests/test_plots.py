"""Figures that show everything they plot (issue 14): ax=, no hidden traces, axes that fit, true vs measured,
shaded tilt-limit periods, the exogenous inputs, and the sweep's retention figure with gamma_min quantiles."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

import gmt_mpc as g
from gmt_mpc import plots


@pytest.fixture(scope="module")
def burst():
    # the target's burst at 30 s puts the attitude references at the tilt limit
    return g.simulate(g.load_scenario("paper-accel-error", ["duration_s=45"]), progress=False)


def _lines(fig):
    return [line for ax in fig.axes for line in ax.get_lines()]


@pytest.mark.parametrize("name", [n for n in plots.FIGURES if n != "fig04_trajectories_3d"])
def test_every_figure_draws_into_given_axes_and_fits_its_data(name, burst):
    fig = plots.FIGURES[name](burst)
    n = len(fig.axes)
    plt.close(fig)
    target, axes = plt.subplots(n, 1)
    assert plots.FIGURES[name](burst, ax=axes) is target
    for ax in target.axes:
        lo, hi = ax.get_ylim()
        for line in ax.get_lines():
            y = np.asarray(line.get_ydata(), dtype=float)
            y = y[np.isfinite(y)]
            assert y.size == 0 or (lo <= y.min() and y.max() <= hi), (name, line.get_label())
    plt.close(target)


def test_a_wrong_number_of_axes_is_one_clear_error(burst):
    _, ax = plt.subplots()
    with pytest.raises(ValueError, match=r"ax \(1 axes\) must hold 2 axes"):
        plots.relative_distance(burst, ax=ax)
    plt.close("all")


@pytest.mark.parametrize("make", [plots.positions, plots.relative_distance, plots.gamma, plots.criteria])
def test_quad2_is_drawn_dashed_above_quad1(make, burst):
    fig = make(burst)
    for ax in fig.axes:
        mine = {line.get_label(): line for line in ax.get_lines()}
        q1 = next(v for k, v in mine.items() if "Quad1" in k)
        q2 = next(v for k, v in mine.items() if "Quad2" in k)
        assert q2.get_zorder() > q1.get_zorder() and q2.get_linestyle() != "-" and q1.get_linestyle() == "-"
    plt.close(fig)


def test_fig7_tells_true_from_measured_errors(burst):
    fig = plots.position_errors(burst)
    ax = fig.axes[0]  # e_x of Quad1
    lines = {line.get_label(): line for line in ax.get_lines()}
    log = burst.vehicles["proposed"]
    n = burst.scenario.rates.steps_per_guidance
    idx = np.arange(0, burst.steps, n)[: log.guidance_column("t").size]
    true_ex = log.control_column("x")[idx] - burst.exo.target[idx, 2]  # target state [z, dz, x, dx, y, dy]
    assert np.allclose(lines["true"].get_ydata(), true_ex)
    measured = next(v for k, v in lines.items() if k.startswith("measured"))
    assert np.allclose(measured.get_ydata(), log.guidance_column("e_x"))
    assert not np.allclose(measured.get_ydata(), true_ex)  # the sensor errors are there
    plt.close(fig)


def test_fig8_shades_the_tilt_limit_periods(burst):
    fig = plots.attitude_errors(burst)
    labels = [c.get_label() for ax in fig.axes for c in ax.collections]
    assert any(lbl.startswith("reference at the tilt limit") for lbl in labels)
    lines = {line.get_label() for line in fig.axes[0].get_lines()}
    assert {"φ_r (reference)", "φ (true)"} <= lines
    plt.close(fig)


def test_exogenous_figure_plots_the_wind_and_the_target(burst):
    fig = plots.exogenous(burst)
    a, _, c, d = fig.axes
    wz = next(line for line in a.get_lines() if line.get_label() == "w_z")
    assert np.array_equal(wz.get_ydata(), burst.exo.w[: burst.steps, 0])
    speed = next(line for line in c.get_lines() if line.get_label() == "|v_mt|")
    tgt = burst.exo.target[: burst.steps]
    assert np.allclose(speed.get_ydata(), np.hypot(tgt[:, 3], tgt[:, 5]))
    ax_ = next(line for line in d.get_lines() if line.get_label() == "a_x,mt")
    assert np.array_equal(ax_.get_ydata(), burst.exo.target_accel[: burst.steps, 0])
    plt.close(fig)


def test_retention_figure_shows_quantiles_and_no_series_over_another():
    rows = []
    for vehicle in ("proposed", "fixed-altitude"):
        for n_ in (2, 3):
            for r in (0.5, 1.0):
                rows.append({"vehicle": vehicle, "translational.N": n_, "translational.R": r, "retention_p": 1.0,
                             "retention_lo": 0.5, "retention_hi": 1.0, "gamma_min_q05": 0.1 * n_,
                             "gamma_min_q50": 0.2 * n_, "gamma_min_q95": 0.3 * n_})
    agg = pd.DataFrame(rows)
    fig = plots.retention(agg, ["translational.N", "translational.R"])
    top = fig.axes[0]
    assert [c.get_label() for c in top.containers] == ["translational.R=0.5", "translational.R=1.0"]
    xs = [tuple(c.lines[0].get_xdata()) for c in top.containers]
    assert xs[0] != xs[1]  # identical series, offset sideways
    bottom = fig.axes[2]  # gamma_min of the first vehicle: median with the 5-95 % range
    first = bottom.containers[0]
    assert np.allclose(first.lines[0].get_ydata(), [0.4, 0.6])
    segments = first.lines[2][0].get_segments()
    assert np.allclose([seg[:, 1] for seg in segments], [[0.2, 0.6], [0.3, 0.9]])
    plt.close(fig)
