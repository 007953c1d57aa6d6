"""Comparison figures of simulated runs, in the style of the paper's Figures 3 and 4.

One scenario, several controllers overlaid (one colour per controller, the same in every panel and
every figure: asmc blue, eso-asmc red, pi green, slip-asmc purple), the reference dashed black:

  (a) trajectory x-y (equal aspect, start marked)   (b) position error e = |P_d - P| vs t
  (c) linear velocity v, v_d vs t                   (d) angular velocity w, w_d vs t
  (e) velocity tracking errors v_c - v, w_c - w     (f) wheel torques tau_r, tau_l

On every time panel the slip profile's active intervals are hatched and, for runs in the loop, the
supervisor's non-RUN states (SLOW, STOP, ESTOP, FAULT) shaded by state (runtime/sim/plot_style.py).
The torque panel draws the raw torque thin and light and its 20 ms centred moving average bold over it
(sign switching chatters at the loop rate: the raw trace alone is a solid band).

``comparison_figure`` builds the combined 3x2 figure or one panel's; ``write_comparison_figures`` writes
``<scenario>.png`` and one file per panel (``<scenario>-a-trajectory.png`` ... ``<scenario>-f-torque.png``).
The true disturbance beside the ESO's estimate is runtime/sim/plots_disturbance.py's
(``write_disturbance_figure``, re-exported here). The signals come from runtime/sim/plot_data.py.

matplotlib is optional (``pip install 'wmr-runtime[plot]'``): it is imported only when a figure is
drawn, with the non-interactive Agg backend, so importing this module never needs it.
"""

from __future__ import annotations

import pathlib
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
from wmr.control.simulation import SimResult
from wmr.runtime.sim.plot_data import moving_average
from wmr.runtime.sim.plot_style import (
    CONTROLLER_COLOURS,
    LINE_WIDTH,
    REF_STYLE,
    finish,
    pyplot,
    save,
    shade,
)
from wmr.runtime.sim.plot_style import colours as _colours
from wmr.runtime.sim.plots_disturbance import disturbance_figure, write_disturbance_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "CONTROLLER_COLOURS",
    "PANELS",
    "TORQUE_FILTER_S",
    "comparison_figure",
    "disturbance_figure",
    "write_comparison_figures",
    "write_disturbance_figure",
]

#: The torque panel's filter: a centred moving average over this window (zero phase: no lag).
TORQUE_FILTER_S = 0.020

# Panel letter, file suffix, title, number of stacked axes.
PANELS: tuple[tuple[str, str, str, int], ...] = (
    ("a", "trajectory", "Trajectory", 1),
    ("b", "position-error", "Position error", 1),
    ("c", "linear-velocity", "Linear velocity", 1),
    ("d", "angular-velocity", "Angular velocity", 1),
    ("e", "velocity-error", "Velocity tracking error", 2),
    ("f", "torque", "Control input torque", 2),
)
_REQUIRED = ("t", "x", "y", "x_d", "y_d", "v", "w", "v_d", "w_d", "v_c", "w_c", "tau_r", "tau_l")

# Draws one panel's lines on its axes (1 or 2 stacked): axes, results, controller colours. The caller
# shades the time axes and finishes them (labels, legend).
_Drawer = Callable[[Sequence["Axes"], Sequence[SimResult], dict[str, str]], None]
# Per panel: (x label, y label) of each axis, and the title.
_LABELS: dict[str, tuple[tuple[tuple[str, str], ...], str]] = {
    "a": ((("x (m)", "y (m)"),), "(a) Trajectory"),
    "b": ((("t (s)", "e = |P_d - P| (m)"),), "(b) Position error"),
    "c": ((("t (s)", "v (m/s)"),), "(c) Linear velocity"),
    "d": ((("t (s)", "w (rad/s)"),), "(d) Angular velocity"),
    "e": ((("", "v_c - v (m/s)"), ("t (s)", "w_c - w (rad/s)")), "(e) Velocity tracking error"),
    "f": ((("", "tau_r (N m)"), ("t (s)", "tau_l (N m)")), "(f) Wheel torque"),
}


def _check(results: Sequence[SimResult]) -> None:
    if not results:
        raise ValueError("write_comparison_figures needs at least one SimResult")
    for r in results:
        missing = [k for k in _REQUIRED if k not in r.signals]
        if missing:
            raise ValueError(f"SimResult {r.controller!r} lacks signals {missing}")
        n = r.signals["t"].size
        if n == 0:
            raise ValueError(f"SimResult {r.controller!r} has no samples")
        short = [k for k in _REQUIRED if r.signals[k].size != n]
        if short:
            raise ValueError(f"SimResult {r.controller!r}: signals {short} differ in length from t ({n})")


def _draw_trajectory(axes: Sequence[Axes], results: Sequence[SimResult], colours: dict[str, str]) -> None:
    ax = axes[0]
    ref = results[0].signals
    ax.plot(ref["x_d"], ref["y_d"], label="reference", **REF_STYLE)
    ax.plot(ref["x_d"][0], ref["y_d"][0], marker="s", color="black", linestyle="none", markersize=6,
            zorder=6, label="reference start")  # fmt: skip
    for r in results:
        s, c = r.signals, colours[r.controller]
        ax.plot(s["x"], s["y"], color=c, linewidth=LINE_WIDTH, label=r.controller)
        ax.plot(s["x"][0], s["y"][0], marker="o", color=c, linestyle="none", markersize=6, zorder=6)
    ax.plot([], [], marker="o", color="gray", linestyle="none", label="robot start")
    ax.set_aspect("equal", adjustable="datalim")


def _draw_position_error(axes: Sequence[Axes], results: Sequence[SimResult], colours: dict[str, str]) -> None:
    ax = axes[0]
    for r in results:
        s = r.signals
        e = np.hypot(s["x_d"] - s["x"], s["y_d"] - s["y"])
        ax.plot(s["t"], e, color=colours[r.controller], linewidth=LINE_WIDTH, label=r.controller)
    ax.set_ylim(bottom=0.0)


def _velocity(key: str, ref_key: str) -> _Drawer:
    def draw(axes: Sequence[Axes], results: Sequence[SimResult], colours: dict[str, str]) -> None:
        ax = axes[0]
        for r in results:
            s = r.signals
            ax.plot(s["t"], s[key], color=colours[r.controller], linewidth=LINE_WIDTH, label=r.controller)
        ref = results[0].signals
        ax.plot(ref["t"], ref[ref_key], label=f"reference {ref_key}", **REF_STYLE)

    return draw


def _draw_velocity_error(axes: Sequence[Axes], results: Sequence[SimResult], colours: dict[str, str]) -> None:
    for ax, (a, b) in zip(axes, (("v_c", "v"), ("w_c", "w")), strict=True):
        for r in results:
            s = r.signals
            ax.plot(s["t"], s[a] - s[b], color=colours[r.controller], linewidth=LINE_WIDTH * 0.7, alpha=0.8,
                    label=r.controller)  # fmt: skip
            # several runs overlap: keep the ones below visible
        ax.axhline(0.0, color="black", linewidth=0.6, alpha=0.5)


def _draw_torque(axes: Sequence[Axes], results: Sequence[SimResult], colours: dict[str, str]) -> None:
    """Raw torque thin and light, its centred moving average (TORQUE_FILTER_S) bold over it."""
    window = 1
    for ax, key in zip(axes, ("tau_r", "tau_l"), strict=True):
        for r in results:
            s, c = r.signals, colours[r.controller]
            ax.plot(s["t"], s[key], color=c, linewidth=0.5, alpha=0.3, zorder=2)
            smooth, window = moving_average(s["t"], s[key], TORQUE_FILTER_S)
            ax.plot(s["t"], smooth, color=c, linewidth=1.6, zorder=3, label=r.controller)
        ax.axhline(0.0, color="black", linewidth=0.6, alpha=0.5)
    ms = TORQUE_FILTER_S * 1e3
    axes[0].plot([], [], color="gray", linewidth=0.5, alpha=0.5, label="raw (thin)")
    axes[0].plot(
        [], [], color="gray", linewidth=1.6, label=f"{ms:.0f} ms centred moving average ({window} samples)"
    )


_DRAW: dict[str, _Drawer] = {
    "a": _draw_trajectory,
    "b": _draw_position_error,
    "c": _velocity("v", "v_d"),
    "d": _velocity("w", "w_d"),
    "e": _draw_velocity_error,
    "f": _draw_torque,
}


def _panel(
    letter: str, axes: Sequence[Axes], results: Sequence[SimResult], colours: dict[str, str], alone: bool
) -> None:
    """One panel: its lines, then (time panels) the shading, labels, title, one legend on the top axis
    (``alone``, a panel's own figure: outside the axes, on the right)."""
    _DRAW[letter](axes, results, colours)
    labels, title = _LABELS[letter]
    for i, (ax, (xlabel, ylabel)) in enumerate(zip(axes, labels, strict=True)):
        if letter != "a":
            shade(ax, results, labels=i == 0)
        finish(ax, xlabel, ylabel, title if i == 0 else None, legend=i == 0, outside=alone)
    if len(axes) > 1:
        axes[0].tick_params(labelbottom=False)


def comparison_figure(results: Sequence[SimResult], scenario: str, letter: str | None = None) -> Figure:
    """The combined figure (panels a-f in a 3x2 grid; ``letter`` None) or one panel's; the caller closes
    it (``matplotlib.pyplot.close``). Raises as ``write_comparison_figures``."""
    _check(results)
    plt = pyplot()
    colours = _colours(results)
    names = ", ".join(dict.fromkeys(r.controller for r in results))
    if letter is not None:
        n_axes = next(p[3] for p in PANELS if p[0] == letter)
        width = 9.0 if letter == "a" else 11.0
        one: Figure
        one, axs = plt.subplots(n_axes, 1, figsize=(width, 4.8 if n_axes == 1 else 6.5), sharex=True,
                                squeeze=False)  # fmt: skip
        try:
            _panel(letter, list(axs[:, 0]), results, colours, True)
            one.suptitle(f"{scenario}: {names}", fontsize="medium")
        except BaseException:
            plt.close(one)
            raise
        return one
    fig: Figure = plt.figure(figsize=(14.0, 15.0))
    try:
        grid = fig.add_gridspec(3, 2)
        for i, (key, _suffix, _title, n_axes) in enumerate(PANELS):
            cell = grid[i // 2, i % 2]
            if n_axes == 1:
                axes = [fig.add_subplot(cell)]
            else:
                sub = cell.subgridspec(n_axes, 1, hspace=0.08)
                first = fig.add_subplot(sub[0])
                axes = [first] + [fig.add_subplot(sub[j], sharex=first) for j in range(1, n_axes)]
            _panel(key, axes, results, colours, False)
        fig.suptitle(f"{scenario}: {names}")
    except BaseException:
        plt.close(fig)
        raise
    return fig


def write_comparison_figures(
    results: Sequence[SimResult], out_dir: pathlib.Path, scenario: str
) -> list[pathlib.Path]:
    """Write ``<scenario>.png`` (panels a-f in a 3x2 grid) and one PNG per panel; return the paths.

    The reference is taken from the first result (all runs of a scenario track the same one).
    Raises RuntimeError when matplotlib is missing, ValueError on an empty or incomplete result list.
    """
    _check(results)
    plt = pyplot()
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [save(plt, comparison_figure(results, scenario), out_dir / f"{scenario}.png")]
    for letter, suffix, _title, _n in PANELS:
        fig = comparison_figure(results, scenario, letter)
        written.append(save(plt, fig, out_dir / f"{scenario}-{letter}-{suffix}.png"))
    return written
