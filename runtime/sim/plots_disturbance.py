"""The true lumped disturbance beside the ESO's estimate: ``<scenario>-disturbance.png``.

One column per run with an ESO (eso-asmc, slip-asmc: their disturbance estimates are not identically
zero), three rows: the linear channel D_v (m/s^2), the angular channel D_w (rad/s^2), the adaptive
switching gains mu_v, mu_w. On the disturbance rows the true D of (10), computed from the plant
(control/disturbance.py: the plant's zeta_dot minus the controller model's f(zeta) + S2 tau_applied;
runtime/sim/plot_data.py adds it as ``d_true_v``, ``d_true_w``), is drawn thick, black and light, the
ESO's estimate d_hat over it in the controller's colour. The slip's intervals and the supervisor's
non-RUN states are shaded as on the comparison figure. A peak far beyond the rest (a quick stop's
brake torque, which the controller is told is 0) would flatten the traces: the y axis then spans the
0.5-99.5 % range of the values and the axis says so, with the peaks' extent.
"""

from __future__ import annotations

import pathlib
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from wmr.control.simulation import SimResult
from wmr.runtime.sim.plot_data import has_estimate
from wmr.runtime.sim.plot_style import colours, finish, finite_range, pyplot, save, shade

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["TRUTH_LABEL", "disturbance_figure", "estimate_label", "write_disturbance_figure"]

TRUTH_LABEL = "true D (plant)"
_CLIP_RATIO = 4.0  # the full range beyond this many times the 0.5-99.5 % range: the axis is clipped


def estimate_label(channel: str) -> str:
    return f"ESO estimate d_hat_{channel}"


def _as_list(results: SimResult | Sequence[SimResult]) -> list[SimResult]:
    return [results] if isinstance(results, SimResult) else list(results)


def _robust_limits(ax: Axes, arrays: Sequence[np.ndarray]) -> str:
    """Clip the y axis to the values' 0.5-99.5 % range (with a margin) when their full range is more than
    _CLIP_RATIO times that; return the note saying so ("" when not clipped)."""
    full = finite_range(*arrays)
    vals = np.concatenate([a[np.isfinite(a)] for a in arrays]) if arrays else np.empty(0)
    if full is None or vals.size < 20:
        return ""
    lo, hi = (float(x) for x in np.percentile(vals, [0.5, 99.5]))
    span = max(hi - lo, 1e-9)
    if full[1] - full[0] <= _CLIP_RATIO * span:
        return ""
    margin = 0.15 * span
    ax.set_ylim(lo - margin, hi + margin)
    return f"(y clipped to the 0.5-99.5 % range; the values span [{full[0]:.3g}, {full[1]:.3g}])"


def _channel(ax: Axes, r: SimResult, colour: str, channel: str, unit: str, first: bool) -> None:
    s = r.signals
    t = s["t"]
    truth = s.get(f"d_true_{channel}")
    estimate = s[f"d_hat_{channel}"]
    shade(ax, [r], labels=first)
    lines = [estimate]
    if truth is not None:
        ax.plot(t, truth, color="black", linewidth=2.2, alpha=0.45, zorder=3, label=TRUTH_LABEL)
        lines.append(truth)
    else:
        ax.text(0.5, 0.92, "no true D for this run", transform=ax.transAxes, ha="center", fontsize="small")
    ax.plot(t, estimate, color=colour, linewidth=1.1, zorder=4, label=estimate_label(channel))
    ax.axhline(0.0, color="black", linewidth=0.6, alpha=0.5)
    note = _robust_limits(ax, lines)
    name = "linear" if channel == "v" else "angular"
    title = f"{r.controller}: {name} channel D_{channel}"
    finish(ax, "", f"D_{channel} ({unit})", f"{title}\n{note}" if note else title)


def disturbance_figure(results: SimResult | Sequence[SimResult], scenario: str) -> Figure | None:
    """The figure (module docstring) of the runs with an ESO, or None when none has one; the caller
    closes it."""
    eso = [r for r in _as_list(results) if has_estimate(r.signals)]
    for r in eso:
        if "t" not in r.signals:
            raise ValueError(f"SimResult {r.controller!r} lacks signal 't'")
    if not eso:
        return None
    plt = pyplot()
    palette = colours(eso)
    fig: Figure
    fig, axs = plt.subplots(
        3, len(eso), figsize=(max(9.5, 8.0 * len(eso)), 10.0), sharex="col", squeeze=False
    )
    try:
        for col, r in enumerate(eso):
            c = palette[r.controller]
            _channel(axs[0, col], r, c, "v", "m/s²", True)
            _channel(axs[1, col], r, c, "w", "rad/s²", False)
            ax = axs[2, col]
            s = r.signals
            shade(ax, [r], labels=False)
            for key, style, unit in (("mu_v", "-", "m/s²"), ("mu_w", "--", "rad/s²")):
                if key in s:
                    ax.plot(s["t"], s[key], color=c, linestyle=style, linewidth=1.2, label=f"{key} ({unit})")
            finish(ax, "t (s)", "mu_hat", f"{r.controller}: adaptive switching gains")
            for a in axs[:2, col]:
                a.tick_params(labelbottom=False)
        fig.suptitle(
            f"{scenario}: the true lumped disturbance D of (10) and the ESO's estimate\n"
            "D = plant's zeta_dot - f(zeta) - S2 tau_applied (controller's model): slip, mismatch, load",
            fontsize="medium",
        )
    except BaseException:
        plt.close(fig)
        raise
    return fig


def write_disturbance_figure(
    results: SimResult | Sequence[SimResult], out_dir: pathlib.Path, scenario: str
) -> pathlib.Path | None:
    """Write ``<scenario>-disturbance.png`` (module docstring) and return its path; None (nothing
    written, no folder made) when no run has a disturbance estimate (asmc, pi)."""
    eso = [r for r in _as_list(results) if has_estimate(r.signals)]
    if not eso:
        for r in _as_list(results):
            if "t" not in r.signals:
                raise ValueError(f"SimResult {r.controller!r} lacks signal 't'")
        return None
    plt = pyplot()
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fig = disturbance_figure(eso, scenario)
    assert fig is not None
    return save(plt, fig, out_dir / f"{scenario}-disturbance.png")
