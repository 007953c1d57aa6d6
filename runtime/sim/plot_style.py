"""What the figures of ``wmr sim --plot`` share: pyplot (lazily, Agg), the colours, axes finishing, the
shading of slip intervals and of the supervisor's non-RUN states on time axes, and saving.

matplotlib is imported only when a figure is drawn, so importing this module never needs it.
"""

from __future__ import annotations

import pathlib
from collections.abc import Sequence
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np
from wmr.control.simulation import SimResult
from wmr.runtime.sim.plot_data import intervals, safety_intervals

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

DPI = 120
CONTROLLER_COLOURS: dict[str, str] = {
    "asmc": "tab:blue",
    "eso-asmc": "tab:red",
    "pi": "tab:green",
    "slip-asmc": "tab:purple",
}
_FALLBACK_COLOURS = ("tab:orange", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")
REF_STYLE: dict[str, Any] = {"color": "black", "linestyle": "--", "linewidth": 1.2, "zorder": 5}
LINE_WIDTH = 1.1
LEGEND_FONT = "small"
MISSING_MPL = "plotting needs matplotlib: pip install 'wmr-runtime[plot]'"

#: The slip's intervals: hatched (so that a safety state's fill shows through); the label says so.
SLIP_LABEL = "slip active (scenario profile)"
SLIP_STYLE: dict[str, Any] = {
    "facecolor": "none",
    "edgecolor": "tab:cyan",
    "hatch": "///",
    "linewidth": 0.0,
    "alpha": 0.45,
    "zorder": 0,
}
#: The supervisor's non-RUN states: filled, one colour per state.
STATE_COLOURS: dict[str, str] = {
    "SLOW": "gold",
    "STOP": "tab:orange",
    "ESTOP": "tab:red",
    "FAULT": "tab:gray",
}
STATE_ALPHA = 0.22


def pyplot() -> ModuleType:
    """Import pyplot lazily on the non-interactive Agg backend (a headless runtime has no display)."""
    try:
        import matplotlib
    except ImportError as exc:
        raise RuntimeError(MISSING_MPL) from exc
    matplotlib.use("Agg")
    try:
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise RuntimeError(MISSING_MPL) from exc
    return plt


def colours(results: Sequence[SimResult]) -> dict[str, str]:
    """Fixed colours for the known controllers, the fallback palette in order for any other name."""
    out: dict[str, str] = {}
    spare = [c for c in _FALLBACK_COLOURS if c not in CONTROLLER_COLOURS.values()]
    for r in results:
        if r.controller in out:
            continue
        known = CONTROLLER_COLOURS.get(r.controller)
        out[r.controller] = known if known is not None else (spare.pop(0) if spare else "tab:gray")
    return out


def finish(
    ax: Axes, xlabel: str, ylabel: str, title: str | None = None, legend: bool = True, outside: bool = False
) -> None:
    """Labels, title, grid and (``legend``) the legend: inside where it covers least, or (``outside``)
    to the right of the axes, where it covers nothing."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title is not None:
        ax.set_title(title)
    ax.grid(True, alpha=0.4)
    if legend and ax.get_legend_handles_labels()[0]:
        if outside:
            ax.legend(fontsize=LEGEND_FONT, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        else:
            ax.legend(fontsize=LEGEND_FONT, loc="best", framealpha=0.85)


def state_label(state: str, controller: str | None) -> str:
    return f"supervisor {state}" + (f" [{controller}]" if controller else "")


def _same(a: list[tuple[float, float, str]], b: list[tuple[float, float, str]], tol: float) -> bool:
    return len(a) == len(b) and all(
        x[2] == y[2] and abs(x[0] - y[0]) <= tol and abs(x[1] - y[1]) <= tol
        for x, y in zip(a, b, strict=True)
    )


def shade(ax: Axes, results: Sequence[SimResult], labels: bool = True) -> None:
    """Shade the slip's active intervals (of the first result: one scenario, one profile) and the runs'
    non-RUN supervisor states on a time axis; ``labels``: one legend entry per kind. When the runs'
    states differ (by more than two ticks) each run's states are a strip along the top of the axis,
    one strip per run, named at its right end; else they are shaded once, full height."""
    seen: set[str] = set()

    def label(text: str) -> str:
        if not labels or text in seen:
            return "_nolegend_"
        seen.add(text)
        return text

    first = results[0].signals
    if "slip_active" in first:
        for a, b in intervals(first["t"], first["slip_active"] > 0.5):
            ax.axvspan(a, b, label=label(SLIP_LABEL), **SLIP_STYLE)
    runs = [(r, safety_intervals(r.signals)) for r in results]
    runs = [(r, spans) for r, spans in runs if spans]
    if not runs:
        return
    t = first["t"]
    tol = 2.0 * float(np.median(np.diff(t))) if t.size > 1 else 0.0
    if all(_same(runs[0][1], spans, tol) for _, spans in runs[1:]):
        strips = [(runs[0][0], runs[0][1], 0.0, 1.0)]
    else:
        h = min(0.08, 0.5 / len(runs))
        strips = [(r, spans, 1.0 - (i + 1) * h, 1.0 - i * h) for i, (r, spans) in enumerate(runs)]
    palette = colours(results)
    for r, spans, lo, hi in strips:
        for a, b, state in spans:
            colour = STATE_COLOURS.get(state, "tab:gray")
            alpha = STATE_ALPHA if hi - lo == 1.0 else 0.6
            ax.axvspan(a, b, ymin=lo, ymax=hi, color=colour, alpha=alpha, linewidth=0.0, zorder=0,
                       label=label(state_label(state, None)))  # fmt: skip
        if hi - lo < 1.0:
            ax.text(0.995, 0.5 * (lo + hi), r.controller, transform=ax.transAxes, ha="right", va="center",
                    fontsize="xx-small", color=palette[r.controller])  # fmt: skip


def finite_range(*arrays: np.ndarray) -> tuple[float, float] | None:
    """(min, max) over the finite values of the arrays, or None."""
    vals = [a[np.isfinite(a)] for a in arrays]
    vals = [v for v in vals if v.size]
    if not vals:
        return None
    both = np.concatenate(vals)
    return float(both.min()), float(both.max())


def save(plt: ModuleType, fig: Figure, path: pathlib.Path) -> pathlib.Path:
    try:
        fig.tight_layout()
        fig.savefig(path, dpi=DPI)
    finally:
        plt.close(fig)
    return path
