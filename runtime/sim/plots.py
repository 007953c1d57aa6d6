"""Comparison figures of simulated runs, in the style of the paper's Figures 3 and 4.

One scenario, several controllers overlaid (one colour per controller, the same in every panel and
every figure: asmc blue, eso-asmc red, pi green), the reference dashed black:

  (a) trajectory x-y (equal aspect, start marked)   (b) position error e = |P_d - P| vs t
  (c) linear velocity v, v_d vs t                   (d) angular velocity w, w_d vs t
  (e) velocity tracking errors v_c - v, w_c - w     (f) wheel torques tau_r, tau_l

``write_comparison_figures`` writes the combined 3x2 figure ``<scenario>.png`` and one file per panel
(``<scenario>-a-trajectory.png`` ... ``<scenario>-f-torque.png``); ``write_disturbance_figure`` writes
the ESO estimates and adaptive gains of one run (``<scenario>-disturbance.png``).

matplotlib is optional (``pip install 'wmr-runtime[plot]'``): it is imported only when a figure is
drawn, with the non-interactive Agg backend, so importing this module never needs it.
"""

from __future__ import annotations

import pathlib
from collections.abc import Callable, Sequence
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np
from wmr.control.simulation import SimResult

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["CONTROLLER_COLOURS", "PANELS", "write_comparison_figures", "write_disturbance_figure"]

DPI = 120
CONTROLLER_COLOURS: dict[str, str] = {"asmc": "tab:blue", "eso-asmc": "tab:red", "pi": "tab:green"}
_FALLBACK_COLOURS = ("tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")
_REF_STYLE: dict[str, Any] = {"color": "black", "linestyle": "--", "linewidth": 1.2, "zorder": 5}
_LINE_WIDTH = 1.1
_LEGEND_FONT = "small"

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
_MISSING_MPL = "plotting needs matplotlib: pip install 'wmr-runtime[plot]'"

# Draws one panel on its axes (1 or 2 stacked): axes, results, controller colours.
_Drawer = Callable[[Sequence["Axes"], Sequence[SimResult], dict[str, str]], None]


def _pyplot() -> ModuleType:
    """Import pyplot lazily on the non-interactive Agg backend (a headless runtime has no display)."""
    try:
        import matplotlib
    except ImportError as exc:
        raise RuntimeError(_MISSING_MPL) from exc
    matplotlib.use("Agg")
    try:
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise RuntimeError(_MISSING_MPL) from exc
    return plt


def _colours(results: Sequence[SimResult]) -> dict[str, str]:
    """Fixed colours for the known controllers, the fallback palette in order for any other name."""
    out: dict[str, str] = {}
    spare = [c for c in _FALLBACK_COLOURS if c not in CONTROLLER_COLOURS.values()]
    for r in results:
        if r.controller in out:
            continue
        known = CONTROLLER_COLOURS.get(r.controller)
        out[r.controller] = known if known is not None else (spare.pop(0) if spare else "tab:gray")
    return out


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


def _finish(ax: Axes, xlabel: str, ylabel: str, title: str | None = None, legend: bool = True) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title is not None:
        ax.set_title(title)
    ax.grid(True, alpha=0.4)
    if legend and ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=_LEGEND_FONT, loc="best")


def _draw_trajectory(axes: Sequence[Axes], results: Sequence[SimResult], colours: dict[str, str]) -> None:
    ax = axes[0]
    ref = results[0].signals
    ax.plot(ref["x_d"], ref["y_d"], label="reference", **_REF_STYLE)
    ax.plot(
        ref["x_d"][0],
        ref["y_d"][0],
        marker="s",
        color="black",
        linestyle="none",
        markersize=6,
        zorder=6,
        label="reference start",
    )
    for r in results:
        s, c = r.signals, colours[r.controller]
        ax.plot(s["x"], s["y"], color=c, linewidth=_LINE_WIDTH, label=r.controller)
        ax.plot(s["x"][0], s["y"][0], marker="o", color=c, linestyle="none", markersize=6, zorder=6)
    ax.plot([], [], marker="o", color="gray", linestyle="none", label="robot start")
    ax.set_aspect("equal", adjustable="datalim")
    _finish(ax, "x (m)", "y (m)", "(a) Trajectory")


def _draw_position_error(axes: Sequence[Axes], results: Sequence[SimResult], colours: dict[str, str]) -> None:
    ax = axes[0]
    for r in results:
        s = r.signals
        ax.plot(
            s["t"],
            np.hypot(s["x_d"] - s["x"], s["y_d"] - s["y"]),
            color=colours[r.controller],
            linewidth=_LINE_WIDTH,
            label=r.controller,
        )
    ax.set_ylim(bottom=0.0)
    _finish(ax, "t (s)", "e (m)", "(b) Position error")


def _velocity(key: str, ref_key: str, ylabel: str, title: str) -> _Drawer:
    def draw(axes: Sequence[Axes], results: Sequence[SimResult], colours: dict[str, str]) -> None:
        ax = axes[0]
        for r in results:
            s = r.signals
            ax.plot(s["t"], s[key], color=colours[r.controller], linewidth=_LINE_WIDTH, label=r.controller)
        ref = results[0].signals
        ax.plot(ref["t"], ref[ref_key], label=f"reference {ref_key}", **_REF_STYLE)
        _finish(ax, "t (s)", ylabel, title)

    return draw


def _pair(keys: tuple[tuple[str, str, str], tuple[str, str, str]], title: str) -> _Drawer:
    """Two stacked axes sharing t: one signal (or difference a - b) per axis."""

    def draw(axes: Sequence[Axes], results: Sequence[SimResult], colours: dict[str, str]) -> None:
        for i, (ax, (a, b, ylabel)) in enumerate(zip(axes, keys, strict=True)):
            for r in results:
                s = r.signals
                y = s[a] - s[b] if b else s[a]
                ax.plot(
                    s["t"],
                    y,
                    color=colours[r.controller],
                    linewidth=_LINE_WIDTH * 0.7,
                    alpha=0.8,  # chattering torques of several runs overlap: keep the ones below visible
                    label=r.controller,
                )
            ax.axhline(0.0, color="black", linewidth=0.6, alpha=0.5)
            _finish(
                ax, "t (s)" if i == len(axes) - 1 else "", ylabel, title if i == 0 else None, legend=i == 0
            )
        if len(axes) > 1:
            axes[0].tick_params(labelbottom=False)

    return draw


_DRAW: dict[str, _Drawer] = {
    "a": _draw_trajectory,
    "b": _draw_position_error,
    "c": _velocity("v", "v_d", "v (m/s)", "(c) Linear velocity"),
    "d": _velocity("w", "w_d", "w (rad/s)", "(d) Angular velocity"),
    "e": _pair(
        (("v_c", "v", "v_c - v (m/s)"), ("w_c", "w", "w_c - w (rad/s)")), "(e) Velocity tracking error"
    ),
    "f": _pair((("tau_r", "", "tau_r (N m)"), ("tau_l", "", "tau_l (N m)")), "(f) Control input torque"),
}


def _save(plt: ModuleType, fig: Figure, path: pathlib.Path) -> pathlib.Path:
    try:
        fig.tight_layout()
        fig.savefig(path, dpi=DPI)
    finally:
        plt.close(fig)
    return path


def write_comparison_figures(
    results: Sequence[SimResult], out_dir: pathlib.Path, scenario: str
) -> list[pathlib.Path]:
    """Write ``<scenario>.png`` (panels a-f in a 3x2 grid) and one PNG per panel; return the paths.

    The reference is taken from the first result (all runs of a scenario track the same one).
    Raises RuntimeError when matplotlib is missing, ValueError on an empty or incomplete result list.
    """
    _check(results)
    plt = _pyplot()
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    colours = _colours(results)
    names = ", ".join(dict.fromkeys(r.controller for r in results))
    written: list[pathlib.Path] = []

    fig = plt.figure(figsize=(13.0, 14.0))
    try:
        grid = fig.add_gridspec(3, 2)
        for i, (letter, _suffix, _title, n_axes) in enumerate(PANELS):
            cell = grid[i // 2, i % 2]
            if n_axes == 1:
                axes = [fig.add_subplot(cell)]
            else:
                sub = cell.subgridspec(n_axes, 1, hspace=0.08)
                first = fig.add_subplot(sub[0])
                axes = [first] + [fig.add_subplot(sub[j], sharex=first) for j in range(1, n_axes)]
            _DRAW[letter](axes, results, colours)
        fig.suptitle(f"{scenario}: {names}")
    except BaseException:
        plt.close(fig)
        raise
    written.append(_save(plt, fig, out_dir / f"{scenario}.png"))

    for letter, suffix, _title, n_axes in PANELS:
        height = 4.5 if n_axes == 1 else 6.0
        width = 6.5 if letter == "a" else 8.0
        fig, axs = plt.subplots(n_axes, 1, figsize=(width, height), sharex=True, squeeze=False)
        try:
            _DRAW[letter](list(axs[:, 0]), results, colours)
            fig.suptitle(f"{scenario}: {names}", fontsize="medium")
        except BaseException:
            plt.close(fig)
            raise
        written.append(_save(plt, fig, out_dir / f"{scenario}-{letter}-{suffix}.png"))
    return written


def write_disturbance_figure(result: SimResult, out_dir: pathlib.Path, scenario: str) -> pathlib.Path | None:
    """Write ``<scenario>-disturbance.png``: ESO estimates d_hat_v, d_hat_w and adaptive gains mu_v, mu_w.

    Meant for the ESO-ASMC run; returns None (and writes nothing) when the result has no disturbance
    estimate (d_hat_v and d_hat_w absent or identically zero, as for asmc and pi).
    """
    s = result.signals
    if "t" not in s:
        raise ValueError(f"SimResult {result.controller!r} lacks signal 't'")
    d_v, d_w = s.get("d_hat_v"), s.get("d_hat_w")
    if d_v is None or d_w is None or not (np.any(d_v != 0.0) or np.any(d_w != 0.0)):
        return None
    plt = _pyplot()
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    colour = _colours([result])[result.controller]
    t = s["t"]
    panels = (
        ("d_hat_v", "d_hat_v (m/s²)", "ESO estimate, linear channel"),
        ("d_hat_w", "d_hat_w (rad/s²)", "ESO estimate, angular channel"),
        ("mu_v", "mu_v (m/s²)", "Adaptive gain, linear channel"),
        ("mu_w", "mu_w (rad/s²)", "Adaptive gain, angular channel"),
    )
    fig, axs = plt.subplots(2, 2, figsize=(11.0, 7.0), sharex=True)
    try:
        for ax, (key, ylabel, title) in zip(axs.flat, panels, strict=True):
            if key in s:
                ax.plot(t, s[key], color=colour, linewidth=_LINE_WIDTH, label=result.controller)
            else:
                ax.text(0.5, 0.5, f"no {key} signal", transform=ax.transAxes, ha="center", va="center")
            ax.axhline(0.0, color="black", linewidth=0.6, alpha=0.5)
            _finish(ax, "t (s)", ylabel, title)
        fig.suptitle(f"{scenario}: {result.controller} disturbance estimate and adaptive gains")
    except BaseException:
        plt.close(fig)
        raise
    return _save(plt, fig, out_dir / f"{scenario}-disturbance.png")
