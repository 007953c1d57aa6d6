"""What ``wmr sim --plot`` draws of a run, as signals: no matplotlib here (runtime/sim/plots.py draws).

``plot_result(run)`` gives one SimResult per run, pure or loop, with the signals of the pure simulation
(control/simulation.py, SIGNALS; a loop run's from its truth trace, runtime/sim/scenario_loop.py) and:

- ``d_true_v``, ``d_true_w``: the true lumped disturbance D of (10) from the plant (control/disturbance.py:
  the plant's zeta_dot minus the controller model's f(zeta) + S2 tau_applied), for runs with an ESO;
- ``slip_active``: 1 where the scenario's slip profile is active (below), else 0;
- ``safety_state`` (loop runs): the supervisor's state, its index in SAFETY_STATES.

The slip is active where max(|u|, r |theta_r|, r |theta_l|) (m/s, r the wheel radius) exceeds 1 % of
its peak over the run (the paper's slip ends by the same 1 %: docs/scenarios.md, settling_time_s), gaps
shorter than SLIP_GAP_S closed (a sinusoid's zero crossings).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from wmr.control.disturbance import true_lumped_disturbance
from wmr.control.simulation import SimResult
from wmr.runtime.sim.scenario_loop import SAFETY_STATES

if TYPE_CHECKING:
    from wmr.runtime.sim.report import Run
    from wmr.runtime.sim.scenario import Scenario

__all__ = [
    "SAFETY_STATES",
    "SLIP_GAP_S",
    "SLIP_THRESHOLD",
    "has_estimate",
    "intervals",
    "moving_average",
    "plot_result",
    "safety_intervals",
]

SLIP_THRESHOLD = 0.01  # of the run's peak slip magnitude
SLIP_GAP_S = 0.25
_RUN = float(SAFETY_STATES.index("RUN"))
# A loop trace's columns under the names of the pure simulation's signals (the same meaning).
_LOOP_SIGNALS: tuple[str, ...] = (
    "t",
    "x",
    "y",
    "phi",
    "v",
    "w",
    "x_d",
    "y_d",
    "v_d",
    "w_d",
    "v_c",
    "w_c",
    "tau_r",
    "tau_l",
)
_LOOP_SIGNALS += ("d_hat_v", "d_hat_w", "mu_v", "mu_w", "safety_state")


def has_estimate(signals: dict[str, np.ndarray]) -> bool:
    """The run has an ESO: its disturbance estimates are present and not identically zero."""
    d_v, d_w = signals.get("d_hat_v"), signals.get("d_hat_w")
    return d_v is not None and d_w is not None and bool(np.any(d_v != 0.0) or np.any(d_w != 0.0))


def _slip_active(s: Scenario, t_plant: np.ndarray) -> np.ndarray:
    sample = s.setup.slip.sample
    r = s.setup.plant_params.robot.wheel_radius_m
    mag = np.array([max(abs(p.u_mps), r * abs(p.theta_r_radps), r * abs(p.theta_l_radps))
                    for p in map(sample, t_plant.tolist())])  # fmt: skip
    if mag.size == 0 or not np.any(np.isfinite(mag)):
        return np.zeros(t_plant.shape)
    peak = float(np.nanmax(mag))
    active = mag > max(SLIP_THRESHOLD * peak, 1e-9)
    # Close the short gaps (zero crossings of an oscillating slip).
    spans = intervals(t_plant, active)
    out = np.zeros(t_plant.shape)
    merged: list[list[float]] = []
    for a, b in spans:
        if merged and a - merged[-1][1] < SLIP_GAP_S:
            merged[-1][1] = b
        else:
            merged.append([a, b])
    for a, b in merged:
        out[(t_plant >= a) & (t_plant < b)] = 1.0
    return out


def intervals(t: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    """The [start, end) time intervals where ``mask`` holds: a sample holds until the next one."""
    if t.size == 0:
        return []
    m = np.asarray(mask, dtype=bool)
    edges = np.flatnonzero(np.diff(np.concatenate(([False], m, [False])).astype(np.int8)))
    step = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    ends = np.append(t[1:], t[-1] + step)
    return [(float(t[a]), float(ends[b - 1])) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def safety_intervals(signals: dict[str, np.ndarray]) -> list[tuple[float, float, str]]:
    """(start, end, state) of every stretch the supervisor spent outside RUN (none for a pure run)."""
    codes = signals.get("safety_state")
    if codes is None:
        return []
    t = signals["t"]
    out: list[tuple[float, float, str]] = []
    for code in np.unique(codes[np.isfinite(codes)]):
        if code == _RUN:
            continue
        out += [(a, b, SAFETY_STATES[int(code)]) for a, b in intervals(t, codes == code)]
    return sorted(out)


def moving_average(t: np.ndarray, y: np.ndarray, window_s: float) -> tuple[np.ndarray, int]:
    """The centred moving average of y over window_s (an odd number of samples, shortened at the ends;
    non-finite samples left out) and the number of samples in the window."""
    step = float(np.median(np.diff(t))) if t.size > 1 else window_s
    n = max(1, round(window_s / step) if step > 0.0 and math.isfinite(step) else 1)
    n += 1 - n % 2
    ok = np.isfinite(y)
    kernel = np.ones(n)
    total = np.convolve(np.where(ok, y, 0.0), kernel, mode="same")
    count = np.convolve(ok.astype(np.float64), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(count > 0, total / np.maximum(count, 1.0), np.nan)
    return out, n


def _with_truth(s: Scenario, sig: dict[str, np.ndarray], t_plant: np.ndarray, held: tuple[str, str]) -> None:
    sig["slip_active"] = _slip_active(s, t_plant)
    if not has_estimate(sig):
        return
    sig["d_true_v"], sig["d_true_w"] = true_lumped_disturbance(
        s.setup.plant_params, s.setup.slip, s.model, t_plant, sig["phi"], sig["v"], sig["w"],
        sig[held[0]], sig[held[1]], sig["tau_r"], sig["tau_l"],
    )  # fmt: skip


def plot_result(run: Run) -> SimResult | None:
    """The run's signals for the figures (module docstring); None when the run has none."""
    if run.result is not None:  # the pure simulation: plant time = run time, the torque held = applied
        sig = dict(run.result.signals)
        _with_truth(run.scenario, sig, sig["t"], ("tau_r", "tau_l"))
        return SimResult(run.result.controller, run.result.dt_s, sig, run.result.metrics)
    tr = run.trace
    if tr is None or tr["t"].size == 0:
        return None
    sig = {k: tr[k] for k in _LOOP_SIGNALS}
    sig["tau_plant_r"], sig["tau_plant_l"] = tr["tau_plant_r"], tr["tau_plant_l"]
    _with_truth(run.scenario, sig, tr["t_plant"], ("tau_plant_r", "tau_plant_l"))
    return SimResult(run.controller, run.dt_s, sig, run.metrics)
