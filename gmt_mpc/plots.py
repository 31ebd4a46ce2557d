"""The paper's figures (Figs 4-14), the camera-footprint view, the exogenous inputs and the sweep's retention.

Figures are made with pyplot, so that a notebook shows them; without a display matplotlib draws with Agg.
Every function takes ``ax=``: None makes a new figure; otherwise the axes to draw into (one Axes, or a
sequence of as many as the figure has panels, in reading order), and the figure they belong to is returned.

What every figure keeps to: no trace hides another (Quad2 is drawn dashed above Quad1's solid line, or the
vehicles get their own panels), the axes fit the data, and a true quantity is never drawn as a measured
one or the other way round (labels say which).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from .models.quadrotor import X, Y, Z
from .sim.record import SimResult, VehicleLog

LABEL = {"proposed": "Quad1 (proposed, eq. 20)", "fixed-altitude": "Quad2 (fixed altitude, eq. 29)"}
#: Quad1 solid underneath, Quad2 dashed on top: where the two coincide both stay visible.
STYLE = {"proposed": {"color": "tab:blue", "lw": 1.5, "zorder": 2},
         "fixed-altitude": {"color": "tab:orange", "lw": 1.1, "ls": (0, (5, 3)), "zorder": 3}}
#: Shading of the periods a figure marks.
SATURATED = {"color": "tab:red", "alpha": 0.18, "lw": 0}
TILT_LIMIT = {"color": "0.5", "alpha": 0.22, "lw": 0}

Axs = Axes | Sequence[Axes] | np.ndarray | None


def _axes(ax: Axs, rows: int = 1, cols: int = 1, height: float = 3.0, width: float = 9.0,
          **kw: Any) -> tuple[Figure, np.ndarray]:
    """The figure and its axes (flat, reading order): new ones, or ``ax`` checked to have ``rows * cols`` axes."""
    if ax is None:
        fig, axes = plt.subplots(rows, cols, figsize=(width, height * rows), squeeze=False, **kw)
        return fig, axes.ravel()
    axes = np.atleast_1d(np.asarray(ax, dtype=object)).ravel()
    if axes.size != rows * cols:
        raise ValueError(f"ax ({axes.size} axes) must hold {rows * cols} axes for this figure ({rows} x {cols})")
    return axes[0].figure, axes


def _target(result: SimResult) -> np.ndarray:
    """True target positions ``[x, y, z]`` at the logged control steps."""
    return result.target[:, [X, Y, Z]]


def _shade(ax: Axes, t: np.ndarray, mask: np.ndarray, label: str, style: dict[str, Any]) -> None:
    """Shade the spans of ``t`` where ``mask`` holds (nothing, and no legend entry, when it never does)."""
    if mask.any():
        ax.fill_between(t, 0, 1, where=mask, transform=ax.get_xaxis_transform(), label=label, step="post", **style)


def _per_vehicle_grid(result: SimResult, rows: int, ax: Axs, height: float = 2.6) -> tuple[Figure, np.ndarray]:
    """``rows`` x vehicles axes, one column per vehicle, sharing x; axes[r, c] is row r of vehicle c."""
    cols = len(result.vehicles)
    fig, axes = _axes(ax, rows, cols, height=height, width=6.0 * cols, sharex=True, sharey="row")
    return fig, axes.reshape(rows, cols)


def _at_least(a: Axes, half_span: float) -> None:
    """Widen ``a``'s y range to at least +-``half_span`` around its centre (rounding noise reads as zero)."""
    lo, hi = a.get_ylim()
    mid = 0.5 * (lo + hi)
    if hi - lo < 2 * half_span:
        a.set_ylim(mid - half_span, mid + half_span)


def trajectories_3d(result: SimResult, ax: Axes | None = None) -> Figure:
    """Fig. 4: 3-D trajectories of the target and the vehicles (``ax``: a 3-D Axes)."""
    if ax is None:
        fig = plt.figure(figsize=(8, 6))
        ax = fig.add_subplot(projection="3d")
    fig = ax.figure
    tp = _target(result)
    ax.plot(tp[:, 0], tp[:, 1], tp[:, 2], "k-", lw=1, label="target (true)")
    for name, log in result.vehicles.items():
        c = log.control_column
        ax.plot(c("x"), c("y"), c("z"), label=LABEL[name], **STYLE[name])
    ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", title="Fig. 4: 3-D trajectories (true)")
    ax.legend(fontsize=8)
    return fig


def planes(result: SimResult, ax: Axs = None) -> Figure:
    """Fig. 5: the true trajectories on the x-y and x-z planes (``ax``: 2 axes)."""
    fig, (a, b) = _axes(ax, 1, 2, height=4.0)
    tp = _target(result)
    a.plot(tp[:, 0], tp[:, 1], "k-", lw=1, label="target")
    b.plot(tp[:, 0], tp[:, 2], "k-", lw=1, label="target")
    for name, log in result.vehicles.items():
        c = log.control_column
        a.plot(c("x"), c("y"), label=LABEL[name], **STYLE[name])
        b.plot(c("x"), c("z"), label=LABEL[name], **STYLE[name])
    a.set(xlabel="x (m)", ylabel="y (m)", title="Fig. 5: x-y plane (true)")
    b.set(xlabel="x (m)", ylabel="z (m)", title="x-z plane (true)")
    a.legend(fontsize=7)
    return fig


def _stacked(result: SimResult, title: str, ylabels: Sequence[str],
             series: Callable[[VehicleLog, int], tuple[np.ndarray, np.ndarray]],
             target: Callable[[int], np.ndarray] | None = None, ax: Axs = None) -> Figure:
    """One axis per ``ylabels`` entry, each with a line per vehicle (``series(log, axis) -> (t, y)``)
    and, if given, the target's (``target(axis)`` against the control times)."""
    fig, axes = _axes(ax, len(ylabels), 1, sharex=True)
    for i, (a, ylabel) in enumerate(zip(axes, ylabels, strict=True)):
        if target is not None:
            a.plot(result.t, target(i), "k-", lw=0.9, label="target", zorder=1)
        for name, log in result.vehicles.items():
            a.plot(*series(log, i), label=LABEL[name], **STYLE[name])
        a.set_ylabel(ylabel)
        a.grid(alpha=0.3)
    axes[0].set_title(title)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("t (s)")
    return fig


_POS_ROWS = ("x", "y", "z")  # x, y, z in the control log


def positions(result: SimResult, ax: Axs = None) -> Figure:
    """Fig. 6: true position components against time (``ax``: 3 axes)."""
    tp = _target(result)
    return _stacked(result, "Fig. 6: positions (true)", ("x (m)", "y (m)", "z (m)"),
                    lambda log, i: (result.t, log.control_column(_POS_ROWS[i])), target=lambda i: tp[:, i], ax=ax)


def true_errors(result: SimResult, name: str) -> tuple[np.ndarray, np.ndarray]:
    """The true tracking errors at the guidance instants: ``(t, [e_x, e_y, e_z])``.

    ``e_x = x - x_mt`` and ``e_y = y - y_mt`` on the true positions (eq. 9 without the sensor errors);
    ``e_z = z - z_r``, the true altitude against the reference the guidance used.
    """
    log = result.vehicles[name]
    g = log.guidance_column
    idx = np.arange(0, result.steps, result.scenario.rates.steps_per_guidance)[: g("t").size]
    tp = _target(result)[idx]
    c = log.control_column
    z_r = g("z_hat") - g("e_z")  # e_z = z_hat - z_r (sim/loop.py)
    return g("t"), np.column_stack([c("x")[idx] - tp[:, 0], c("y")[idx] - tp[:, 1], c("z")[idx] - z_r])


def position_errors(result: SimResult, ax: Axs = None) -> Figure:
    """Fig. 7: tracking errors e_x, e_y, e_z, true (line) and measured (dots, eq. 9 with the sensor errors),
    one column per vehicle (``ax``: 3 x vehicles axes)."""
    fig, grid = _per_vehicle_grid(result, 3, ax)
    for j, name in enumerate(result.vehicles):
        t, true = true_errors(result, name)
        g = result.vehicles[name].guidance_column
        for i, col in enumerate(("e_x", "e_y", "e_z")):
            a = grid[i, j]
            a.plot(t, g(col), ".", ms=1.8, color="0.45", label="measured (eq. 9, sensor errors in)", zorder=1)
            a.plot(t, true[:, i], lw=1.2, color=STYLE[name]["color"], label="true", zorder=2)
            a.set_ylabel(f"{col} (m)")
            a.grid(alpha=0.3)
        grid[0, j].set_title(f"Fig. 7: tracking errors, {LABEL[name]}", fontsize=9)
        grid[0, j].legend(fontsize=7, markerscale=4)
        grid[-1, j].set_xlabel("t (s)")
    return fig


def attitude_errors(result: SimResult, ax: Axs = None) -> Figure:
    """Fig. 8: attitude (true) against its filtered reference, one column per vehicle (``ax``: 3 x vehicles).

    Shaded: control steps with a motor command outside [0, 1] (clipped: saturation), and, for roll and pitch,
    steps whose reference sits at the tilt limit (the attitude error is then the limit's, not the MPC's).
    """
    fig, grid = _per_vehicle_grid(result, 3, ax)
    limits = result.scenario.quadrotor.attitude_limits
    t = result.t
    for j, name in enumerate(result.vehicles):
        c = result.vehicles[name].control_column
        saturated = c("saturated") > 0.5
        for i, (angle, sym) in enumerate((("phi", "φ"), ("theta", "θ"), ("psi", "ψ"))):
            a = grid[i, j]
            ref = c(f"{angle}_r")
            at_limit = np.abs(ref) >= limits[i] * (1.0 - 1e-6) if i < 2 else np.zeros(t.size, dtype=bool)
            _shade(a, t, at_limit, f"reference at the tilt limit ({limits[i]:g} rad)", TILT_LIMIT)
            _shade(a, t, saturated, "motor command clipped (saturation)", SATURATED)
            a.plot(t, ref, color="k", lw=0.9, label=f"{sym}_r (reference)", zorder=2)
            a.plot(t, c(angle), color=STYLE[name]["color"], lw=1.0, ls=(0, (4, 2)), label=f"{sym} (true)", zorder=3)
            a.set_ylabel(f"{sym} (rad)")
            a.grid(alpha=0.3)
            a.legend(fontsize=6, loc="upper right")
            _at_least(a, 0.01)
        grid[0, j].set_title(f"Fig. 8: attitude against its reference, {LABEL[name]}", fontsize=9)
        grid[-1, j].set_xlabel("t (s)")
    return fig


def motors(result: SimResult, ax: Axs = None) -> Figure:
    """Fig. 9: the commanded motor voltages v_i (eq. 3) before clipping, with [0, 1] (``ax``: one per vehicle)."""
    names = list(result.vehicles)
    fig, axes = _axes(ax, len(names), 1, sharex=True)
    for a, name in zip(axes, names, strict=True):
        c = result.vehicles[name].control_column
        _shade(a, result.t, c("saturated") > 0.5, "clipped (saturation)", SATURATED)
        for i in range(1, 5):
            a.plot(result.t, c(f"v{i}"), lw=0.6, label=f"v{i}")
        a.axhline(0, color="k", lw=0.8, ls=":")
        a.axhline(1, color="k", lw=0.8, ls=":", label="limits 0 and 1")
        a.set(ylabel="v (-)", title=f"Fig. 9: motor commands before clipping, {LABEL[name]}")
        a.legend(fontsize=7, ncol=6)
    axes[-1].set_xlabel("t (s)")
    return fig


def gamma(result: SimResult, ax: Axs = None) -> Figure:
    """Fig. 10: gamma = e_z + epsilon (Lemma 3, from the measured e_z); positive keeps the target in view."""
    fig, (a,) = _axes(ax)
    for name, log in result.vehicles.items():
        g = log.guidance_column
        a.plot(g("t"), g("gamma"), label=LABEL[name], **STYLE[name])
    a.axhline(0, color="r", lw=0.8)
    a.set(xlabel="t (s)", ylabel="gamma (m)", title="Fig. 10: gamma = e_z + epsilon (measured e_z; eq. 20's z_r)")
    a.legend(fontsize=7)
    return fig


def guidance_quantities(result: SimResult, ax: Axs = None) -> Figure:
    """Fig. 11: what the altitude law sees: |e_x|, |e_y| (measured), z_mt, the law's z_r, the filtered z_r, z."""
    name = "proposed" if "proposed" in result.vehicles else next(iter(result.vehicles))
    g = result.vehicles[name].guidance_column
    n = result.scenario.rates.steps_per_guidance
    zmt = result.exo.target_at(np.arange(0, result.steps, n))[: g("t").size, Z]
    fig, (a, b) = _axes(ax, 2, 1, sharex=True)
    a.plot(g("t"), np.abs(g("e_x")), lw=0.8, label="|e_x| (measured)")
    a.plot(g("t"), np.abs(g("e_y")), lw=0.8, ls=(0, (4, 2)), label="|e_y| (measured)")
    a.set(ylabel="m", title=f"Fig. 11: guidance quantities, {LABEL[name]}")
    a.legend(fontsize=7)
    b.plot(g("t"), zmt, "k-", lw=1, label="z_mt (true)")
    b.plot(g("t"), g("z_0"), lw=0.8, label="z_0")
    b.plot(g("t"), g("z_r_law"), lw=0.6, label="z_r, eq. 20")
    b.plot(g("t"), g("z_r"), lw=1, label="z_r filtered")
    b.plot(g("t"), g("z_hat"), lw=1, ls=(0, (4, 2)), label="z (measured)")
    b.set(xlabel="t (s)", ylabel="m")
    b.legend(fontsize=7, ncol=3)
    return fig


def relative_distance(result: SimResult, ax: Axs = None) -> Figure:
    """Fig. 12: true x and y distances between each vehicle and the target (``ax``: 2 axes)."""
    tp = _target(result)
    return _stacked(result, "Fig. 12: relative distance to the target (true)", ("x - x_mt (m)", "y - y_mt (m)"),
                    lambda log, i: (result.t, log.control_column(_POS_ROWS[i]) - tp[:, i]), ax=ax)


def criteria(result: SimResult, ax: Axs = None) -> Figure:
    """Fig. 13: gamma of Quad1 (Lemma 3) and lambda of Quad2 (Lemma 4), from measured quantities."""
    fig, (a,) = _axes(ax)
    for name, log in result.vehicles.items():
        col = "gamma" if name == "proposed" else "lambda"
        g = log.guidance_column
        a.plot(g("t"), g(col), label=f"{col}, {LABEL[name]}", **STYLE[name])
    a.axhline(0, color="r", lw=0.8)
    a.set(xlabel="t (s)", ylabel="m", title="Fig. 13: gamma > 0 keeps the target; lambda < 0 indicates its loss")
    a.legend(fontsize=7)
    return fig


def altitudes(result: SimResult, ax: Axs = None) -> Figure:
    """Fig. 14: reference and true altitudes of Quad1 and Quad2, one panel each (``ax``: one per vehicle)."""
    names = list(result.vehicles)
    fig, axes = _axes(ax, len(names), 1, sharex=True, sharey=True)
    for a, name in zip(axes, names, strict=True):
        log = result.vehicles[name]
        g = log.guidance_column
        a.plot(g("t"), g("z_r"), color="k", lw=0.9, label="z_r (reference)")
        a.plot(result.t, log.control_column("z"), color=STYLE[name]["color"], lw=1.0, ls=(0, (4, 2)),
               label="z (true)")
        a.set(ylabel="z (m)", title=f"Fig. 14: reference and actual altitude, {LABEL[name]}")
        a.legend(fontsize=7)
        a.grid(alpha=0.3)
    axes[-1].set_xlabel("t (s)")
    return fig


def footprint(result: SimResult, ax: Axs = None) -> Figure:
    """The target in the true camera footprint: image coordinates (edges at +-1) and in-view flags.

    Both panels share one y range that holds every finite sample of both vehicles (and the edges).
    """
    names = list(result.vehicles)
    fig, axes = _axes(ax, len(names), 1, sharex=True, sharey=True)
    samples = np.concatenate([result.vehicles[n].control_column(k) for n in names for k in ("c_x", "c_y")])
    finite = samples[np.isfinite(samples)]
    top = max(1.2, 1.05 * float(np.max(np.abs(finite), initial=0.0)))
    for a, name in zip(axes, names, strict=True):
        c = result.vehicles[name].control_column
        lost = c("in_view") < 0.5
        _shade(a, result.t, lost, "target out of view", SATURATED)
        a.plot(result.t, c("c_x"), lw=0.8, label="c_x (body x)")
        a.plot(result.t, c("c_y"), lw=0.8, ls=(0, (4, 2)), label="c_y (body y)")
        a.axhline(1, color="k", lw=0.6)
        a.axhline(-1, color="k", lw=0.6)
        a.set(ylim=(-top, top), ylabel="image coord. (±1: edge)",
              title=f"Target in the camera footprint, {LABEL[name]}: retention {np.mean(~lost):.3f}")
        a.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("t (s)")
    return fig


def exogenous(result: SimResult, ax: Axs = None) -> Figure:
    """The exogenous inputs: the disturbances of eq. (1)-(2) (translational, rotational) and the target's true
    speed and acceleration (``ax``: 4 axes)."""
    exo, n = result.exo, result.steps
    t = exo.t[:n]
    fig, (a, b, c, d) = _axes(ax, 4, 1, height=2.4, sharex=True)
    w = exo.w[:n]
    for k, (label, ls) in enumerate((("w_z", "-"), ("w_x", (0, (4, 2))), ("w_y", ":"))):
        a.plot(t, w[:, k], lw=1.0, ls=ls, label=label)
    for k, (label, ls) in enumerate((("w_phi", "-"), ("w_theta", (0, (4, 2))), ("w_psi", ":")), 3):
        b.plot(t, w[:, k], lw=1.0, ls=ls, label=label)
    target = exo.target[:n]
    c.plot(t, target[:, X + 1], lw=1.0, label="dx_mt")
    c.plot(t, target[:, Y + 1], lw=1.0, ls=(0, (4, 2)), label="dy_mt")
    c.plot(t, np.hypot(target[:, X + 1], target[:, Y + 1]), "k", lw=0.8, label="|v_mt|")
    acc = exo.target_accel[:n]
    d.plot(t, acc[:, 0], lw=1.0, label="a_x,mt")
    d.plot(t, acc[:, 1], lw=1.0, ls=(0, (4, 2)), label="a_y,mt")
    a.set(ylabel="w, translational (m/s²)", title="Exogenous inputs: disturbances (eq. 1-2) and the target (true)")
    b.set(ylabel="w, rotational (rad/s²)")
    c.set(ylabel="target speed (m/s)")
    d.set(ylabel="target accel. (m/s²)", xlabel="t (s)")
    for x in (a, b, c, d):
        x.grid(alpha=0.3)
        x.legend(fontsize=7, ncol=3, loc="upper right")
    return fig


def retention(agg: Any, keys: Sequence[str], ax: Axs = None) -> Figure:
    """A sweep's outcome against its first swept key, one column per vehicle (``ax``: 2 x vehicles axes).

    Top: P(target never lost) with its Wilson 95 % interval; bottom: gamma_min's median with its 5-95 %
    quantile range over seeds. Series of the other keys are offset sideways so that none covers another.
    """
    x_key, others = keys[0], list(keys[1:])
    vehicles = list(dict.fromkeys(agg["vehicle"]))
    fig, axes = _axes(ax, 2, len(vehicles), height=3.4, width=5.5 * len(vehicles), sharex=True)
    grid = axes.reshape(2, len(vehicles))
    levels = list(dict.fromkeys(str(v) for v in agg[x_key]))
    for j, vehicle in enumerate(vehicles):
        sub = agg[agg["vehicle"] == vehicle]
        groups = list(sub.groupby(others)) if others else [((), sub)]
        for k, (label, grp) in enumerate(groups):
            shift = (k - (len(groups) - 1) / 2) * 0.12
            xs = np.array([levels.index(str(v)) for v in grp[x_key]]) + shift
            name = ", ".join(f"{key}={v}" for key, v in zip(others, label if isinstance(label, tuple) else (label,),
                                                           strict=False)) or "all runs"
            p = grp["retention_p"].to_numpy(dtype=float)
            lo, hi = grp["retention_lo"].to_numpy(dtype=float), grp["retention_hi"].to_numpy(dtype=float)
            err = np.vstack([p - lo, hi - p])
            marker = "osD^v<>"[k % 7]
            grid[0, j].errorbar(xs, p, yerr=err, marker=marker, capsize=3, lw=1, label=name)
            q50 = grp["gamma_min_q50"].to_numpy(dtype=float)
            gerr = np.vstack([q50 - grp["gamma_min_q05"].to_numpy(dtype=float),
                              grp["gamma_min_q95"].to_numpy(dtype=float) - q50])
            grid[1, j].errorbar(xs, q50, yerr=gerr, marker=marker, capsize=3, lw=1, label=name)
        grid[0, j].set(title=LABEL.get(vehicle, vehicle), ylim=(-0.05, 1.05))
        grid[1, j].axhline(0, color="r", lw=0.8)
        grid[1, j].set(xlabel=x_key, xticks=range(len(levels)), xticklabels=levels)
        for a in grid[:, j]:
            a.grid(alpha=0.3)
        grid[0, j].legend(fontsize=7)
    grid[0, 0].set_ylabel("P(target never lost)\nWilson 95 % interval")
    grid[1, 0].set_ylabel("gamma_min (m)\nmedian, 5-95 % of seeds")
    return fig


def map_cells(frame: Any, keys: Sequence[str], column: str) -> tuple[list[str], list[str], np.ndarray]:
    """A two-key table's ``column`` as a matrix: ``(x levels, y levels, values[y, x])``, NaN where no row.

    Levels keep the sweep's grid order (the rows' ``point`` order); x is ``keys[0]``, y is ``keys[1]``.
    """
    ordered = frame.sort_values("point", kind="stable")
    xs = list(dict.fromkeys(str(v) for v in ordered[keys[0]]))
    ys = list(dict.fromkeys(str(v) for v in ordered[keys[1]]))
    cells = np.full((len(ys), len(xs)), np.nan)
    for x, y, v in zip(ordered[keys[0]], ordered[keys[1]], ordered[column], strict=True):
        cells[ys.index(str(y)), xs.index(str(x))] = v
    return xs, ys, cells


def _heatmap(a: Axes, frame: Any, keys: Sequence[str], value: str, lo: str, hi: str, **style: Any) -> Any:
    """One heatmap panel: ``value`` per cell (the image's data), annotated with ``[lo, hi]``."""
    xs, ys, cells = map_cells(frame, keys, value)
    low, high = map_cells(frame, keys, lo)[2], map_cells(frame, keys, hi)[2]
    image = a.imshow(np.ma.masked_invalid(cells), origin="lower", aspect="auto", interpolation="nearest", **style)
    for (i, j), v in np.ndenumerate(cells):
        if np.isfinite(v):
            a.text(j, i, f"{v:.2f}\n[{low[i, j]:.2f}, {high[i, j]:.2f}]", ha="center", va="center", fontsize=6.5,
                   bbox={"facecolor": "w", "alpha": 0.65, "lw": 0, "pad": 1})
    a.set(xticks=range(len(xs)), xticklabels=xs, yticks=range(len(ys)), yticklabels=ys, xlabel=keys[0],
          ylabel=keys[1])
    return image


def robustness_map(agg: Any, diff: Any, keys: Sequence[str], ax: Axs = None) -> Figure:
    """A two-key sweep as heatmaps: P(target never lost) of each vehicle, then each vehicle's minus the
    fixed-altitude vehicle's (``ax``: vehicles + differences axes, in that order).

    Cells print the value and its 95 % interval (Wilson for a vehicle; Newcombe's paired hybrid score for a
    difference, ``gmt_mpc.intervals``); the colour is the value.
    """
    if len(keys) != 2:
        raise ValueError(f"keys ({list(keys)}) must be two grid keys for a map")
    vehicles = sorted(dict.fromkeys(agg["vehicle"]), key=lambda v: v == "fixed-altitude")  # the baseline last
    pairs = list(dict.fromkeys(diff["pair"])) if diff is not None and len(diff) else []
    first = {v: i for i, v in enumerate(vehicles)}
    pairs.sort(key=lambda p: first.get(p.split(" - ")[0], len(first)))  # in the order of the vehicles' panels
    panels = len(vehicles) + len(pairs)
    fig, axes = _axes(ax, 1, panels, height=3.6, width=4.2 * panels, layout="constrained")
    images = []
    for a, vehicle in zip(axes, vehicles, strict=False):
        images.append(_heatmap(a, agg[agg["vehicle"] == vehicle], keys, "retention_p", "retention_lo",
                               "retention_hi", cmap="viridis", vmin=0.0, vmax=1.0))
        a.set_title(f"P(never lost): {LABEL.get(vehicle, vehicle)}", fontsize=8)
    fig.colorbar(images[0], ax=list(axes[: len(vehicles)]), label="P(never lost), Wilson 95 % in cells")
    for a, pair in zip(axes[len(vehicles):], pairs, strict=True):
        image = _heatmap(a, diff[diff["pair"] == pair], keys, "retention_diff", "diff_lo", "diff_hi", cmap="RdBu",
                         vmin=-1.0, vmax=1.0)
        a.set_title(f"difference: {pair}", fontsize=8)
        fig.colorbar(image, ax=a, label="difference, Newcombe paired 95 % in cells")
    return fig


FIGURES: dict[str, Callable[[SimResult], Figure]] = {
    "fig04_trajectories_3d": trajectories_3d,
    "fig05_planes": planes,
    "fig06_positions": positions,
    "fig07_position_errors": position_errors,
    "fig08_attitude_errors": attitude_errors,
    "fig09_motors": motors,
    "fig10_gamma": gamma,
    "fig11_guidance": guidance_quantities,
    "fig12_relative_distance": relative_distance,
    "fig13_criteria": criteria,
    "fig14_altitudes": altitudes,
    "footprint": footprint,
    "exogenous": exogenous,
}


def save_figures(result: SimResult, folder: Path,
                 writer: Callable[[Path, Callable[[Path], None]], None]) -> list[str]:
    """Save every figure as PNG through ``writer(path, write)`` (atomic); returns the file names."""
    names = []
    for name, make in FIGURES.items():
        fig = make(result)
        fig.tight_layout()
        writer(folder / f"{name}.png", lambda p, fig=fig: fig.savefig(p, dpi=110, format="png"))
        plt.close(fig)
        names.append(f"{name}.png")
    return names
