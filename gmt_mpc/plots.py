"""The paper's figures (Figs 4-14) and the camera-footprint view, one function per figure.

Figures are made with pyplot, so that a notebook shows them; without a display matplotlib draws with Agg.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from .models.quadrotor import X, Y, Z
from .sim.record import SimResult, VehicleLog

LABEL = {"proposed": "Quad1 (proposed, eq. 20)", "fixed-altitude": "Quad2 (fixed altitude, eq. 29)"}
STYLE = {"proposed": {"color": "tab:blue"}, "fixed-altitude": {"color": "tab:orange"}}


def _fig(rows: int = 1, cols: int = 1, height: float = 3.0, **kw: bool) -> tuple[Figure, np.ndarray]:
    fig, axes = plt.subplots(rows, cols, figsize=(9, height * rows), squeeze=False, **kw)
    return fig, axes.ravel()


def _target(result: SimResult) -> np.ndarray:
    """True target positions ``[x, y, z]`` at the logged control steps."""
    return result.target[:, [X, Y, Z]]


def trajectories_3d(result: SimResult) -> Figure:
    """Fig. 4: 3-D trajectories of the target and the vehicles."""
    fig = plt.figure(figsize=(8, 6))
    ax = fig.add_subplot(projection="3d")
    tp = _target(result)
    ax.plot(tp[:, 0], tp[:, 1], tp[:, 2], "k-", lw=1, label="target")
    for name, log in result.vehicles.items():
        c = log.control_column
        ax.plot(c("x"), c("y"), c("z"), lw=1, label=LABEL[name], **STYLE[name])
    ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", title="Fig. 4: 3-D trajectories")
    ax.legend(fontsize=8)
    return fig


def planes(result: SimResult) -> Figure:
    """Fig. 5: the trajectories on the x-y and x-z planes."""
    fig, (a, b) = _fig(1, 2, height=4.0)
    tp = _target(result)
    a.plot(tp[:, 0], tp[:, 1], "k-", lw=1, label="target")
    b.plot(tp[:, 0], tp[:, 2], "k-", lw=1, label="target")
    for name, log in result.vehicles.items():
        c = log.control_column
        a.plot(c("x"), c("y"), lw=1, label=LABEL[name], **STYLE[name])
        b.plot(c("x"), c("z"), lw=1, label=LABEL[name], **STYLE[name])
    a.set(xlabel="x (m)", ylabel="y (m)", title="Fig. 5: x-y plane")
    b.set(xlabel="x (m)", ylabel="z (m)", title="x-z plane")
    a.legend(fontsize=7)
    return fig


def _stacked(result: SimResult, title: str, ylabels: Sequence[str],
             series: Callable[[VehicleLog, int], tuple[np.ndarray, np.ndarray]],
             target: Callable[[int], np.ndarray] | None = None) -> Figure:
    """One axis per ``ylabels`` entry, each with a line per vehicle (``series(log, axis) -> (t, y)``)
    and, if given, the target's (``target(axis)`` against the control times)."""
    fig, axes = _fig(len(ylabels), 1, sharex=True)
    for i, (ax, ylabel) in enumerate(zip(axes, ylabels, strict=True)):
        if target is not None:
            ax.plot(result.t, target(i), "k-", lw=1, label="target")
        for name, log in result.vehicles.items():
            ax.plot(*series(log, i), lw=1, label=LABEL[name], **STYLE[name])
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("t (s)")
    return fig


_POS_ROWS = ("x", "y", "z")  # x, y, z in the control log


def positions(result: SimResult) -> Figure:
    """Fig. 6: position components against time."""
    tp = _target(result)
    return _stacked(result, "Fig. 6: positions", ("x (m)", "y (m)", "z (m)"),
                    lambda log, i: (result.t, log.control_column(_POS_ROWS[i])), target=lambda i: tp[:, i])


def position_errors(result: SimResult) -> Figure:
    """Fig. 7: the measured tracking errors e_x, e_y, e_z (eq. 9)."""
    cols = ("e_x", "e_y", "e_z")
    return _stacked(result, "Fig. 7: position tracking errors", [f"{c} (m)" for c in cols],
                    lambda log, i: (log.guidance_column("t"), log.guidance_column(cols[i])))


def attitude_errors(result: SimResult) -> Figure:
    """Fig. 8: attitude errors against the filtered references."""
    pairs = (("phi", "phi_r"), ("theta", "theta_r"), ("psi", "psi_r"))
    return _stacked(result, "Fig. 8: attitude tracking errors", ("e_phi (rad)", "e_theta (rad)", "e_psi (rad)"),
                    lambda log, i: (result.t, log.control_column(pairs[i][0]) - log.control_column(pairs[i][1])))


def motors(result: SimResult) -> Figure:
    """Fig. 9: the commanded motor voltages v_i (eq. 3), with the admissible interval [0, 1]."""
    names = list(result.vehicles)
    fig, axes = _fig(len(names), 1, sharex=True)
    for ax, name in zip(axes, names, strict=True):
        c = result.vehicles[name].control_column
        for i in range(1, 5):
            ax.plot(result.t, c(f"v{i}"), lw=0.6, label=f"v{i}")
        ax.axhspan(0, 1, color="g", alpha=0.06)
        ax.axhline(0, color="k", lw=0.5)
        ax.axhline(1, color="k", lw=0.5)
        ax.set(ylabel="v (-)", title=f"Fig. 9: motor commands, {LABEL[name]}")
        ax.legend(fontsize=7, ncol=4)
    axes[-1].set_xlabel("t (s)")
    return fig


def gamma(result: SimResult) -> Figure:
    """Fig. 10: gamma = e_z + epsilon (Lemma 3); positive keeps the target in view."""
    fig, (ax,) = _fig(1, 1)
    for name, log in result.vehicles.items():
        g = log.guidance_column
        ax.plot(g("t"), g("gamma"), lw=1, label=LABEL[name], **STYLE[name])
    ax.axhline(0, color="r", lw=0.8)
    ax.set(xlabel="t (s)", ylabel="gamma (m)", title="Fig. 10: gamma = e_z + epsilon (z_r of eq. 20)")
    ax.legend(fontsize=7)
    return fig


def guidance_quantities(result: SimResult) -> Figure:
    """Fig. 11: what the altitude law sees: |e_x|, |e_y|, z_mt, the law's z_r, the filtered z_r, and z."""
    name = "proposed" if "proposed" in result.vehicles else next(iter(result.vehicles))
    g = result.vehicles[name].guidance_column
    n = result.scenario.rates.steps_per_guidance
    zmt = result.exo.target_at(np.arange(0, result.steps, n))[: g("t").size, Z]
    fig, (a, b) = _fig(2, 1, sharex=True)
    a.plot(g("t"), np.abs(g("e_x")), lw=0.8, label="|e_x|")
    a.plot(g("t"), np.abs(g("e_y")), lw=0.8, label="|e_y|")
    a.set(ylabel="m", title=f"Fig. 11: guidance quantities, {LABEL[name]}")
    a.legend(fontsize=7)
    b.plot(g("t"), zmt, "k-", lw=1, label="z_mt (true)")
    b.plot(g("t"), g("z_0"), lw=0.8, label="z_0")
    b.plot(g("t"), g("z_r_law"), lw=0.6, label="z_r, eq. 20")
    b.plot(g("t"), g("z_r"), lw=1, label="z_r filtered")
    b.plot(g("t"), g("z_hat"), lw=1, label="z (measured)")
    b.set(xlabel="t (s)", ylabel="m")
    b.legend(fontsize=7, ncol=3)
    return fig


def relative_distance(result: SimResult) -> Figure:
    """Fig. 12: true x and y distances between each vehicle and the target."""
    tp = _target(result)
    return _stacked(result, "Fig. 12: relative distance to the target", ("x - x_mt (m)", "y - y_mt (m)"),
                    lambda log, i: (result.t, log.control_column(_POS_ROWS[i]) - tp[:, i]))


def criteria(result: SimResult) -> Figure:
    """Fig. 13: gamma of Quad1 (Lemma 3) and lambda of Quad2 (Lemma 4)."""
    fig, (ax,) = _fig(1, 1)
    for name, log in result.vehicles.items():
        col = "gamma" if name == "proposed" else "lambda"
        g = log.guidance_column
        ax.plot(g("t"), g(col), lw=1, label=f"{col}, {LABEL[name]}", **STYLE[name])
    ax.axhline(0, color="r", lw=0.8)
    ax.set(xlabel="t (s)", ylabel="m", title="Fig. 13: gamma > 0 keeps the target; lambda < 0 indicates its loss")
    ax.legend(fontsize=7)
    return fig


def altitudes(result: SimResult) -> Figure:
    """Fig. 14: reference and actual altitudes of Quad1 and Quad2."""
    fig, (ax,) = _fig(1, 1)
    for name, log in result.vehicles.items():
        g = log.guidance_column
        ax.plot(g("t"), g("z_r"), "--", lw=1, label=f"z_r, {LABEL[name]}", **STYLE[name])
        ax.plot(result.t, log.control_column("z"), lw=1, label=f"z, {LABEL[name]}", **STYLE[name])
    ax.set(xlabel="t (s)", ylabel="z (m)", title="Fig. 14: reference and actual altitudes")
    ax.legend(fontsize=7)
    return fig


def footprint(result: SimResult) -> Figure:
    """The target in the true camera footprint: image coordinates (edges at +-1) and in-view flags."""
    names = list(result.vehicles)
    fig, axes = _fig(len(names), 1, sharex=True)
    for ax, name in zip(axes, names, strict=True):
        c = result.vehicles[name].control_column
        ax.plot(result.t, c("c_x"), lw=0.8, label="c_x (body x)")
        ax.plot(result.t, c("c_y"), lw=0.8, label="c_y (body y)")
        lost = c("in_view") < 0.5
        top = max(1.6, 1.05 * float(np.nanmax(np.abs(np.r_[c("c_x"), c("c_y")]), initial=0.0)))
        if lost.any():
            ax.fill_between(result.t, -top, top, where=lost, color="r", alpha=0.15, label="target out of view")
        ax.axhline(1, color="k", lw=0.6)
        ax.axhline(-1, color="k", lw=0.6)
        ax.set(ylim=(-top, top), ylabel="image coord. (±1: edge)",
               title=f"Target in the camera footprint, {LABEL[name]}: retention {np.mean(~lost):.3f}")
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("t (s)")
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
