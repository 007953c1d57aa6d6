"""The runs of ``wmr sim``: one controller on one scenario, in the pure simulation or through the
runtime's loop in simulated time, each with its twin (the same controller, start, reference, torque
limit and sensor seeds, without slip, load and plant mismatch) in the same mode, for the disturbance
metrics (control/metrics.py, RejectionMetrics)."""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING

import numpy as np
from wmr.control.metrics import RejectionMetrics, TrackingMetrics, compute_metrics, rejection_metrics
from wmr.control.simulation import SimResult, simulate, twin_setup
from wmr.control.slip import slip_active_until_s
from wmr.runtime.config.controller import build_controller
from wmr.runtime.config.tools import ConfigError
from wmr.runtime.sim.report import Run
from wmr.runtime.sim.scenario import Scenario, check_loop_timeouts, with_controller

if TYPE_CHECKING:
    from wmr.runtime.loop.runtime import RunSummary
    from wmr.runtime.sim.events import EventOutcome


def twin_scenario(s: Scenario) -> Scenario:
    """The scenario's twin: no slip, no load, the plant equal to the controller's model."""
    return dataclasses.replace(s, setup=twin_setup(s.setup, s.model), name=f"{s.name} (twin)")


def _pure_rejection(s: Scenario, result: SimResult, twin: SimResult | None) -> RejectionMetrics:
    sig = result.signals
    failure = result.cut_short
    if not failure and result.nonfinite_torque_steps:
        failure = f"commanded torque not finite on {result.nonfinite_torque_steps} steps"
    return rejection_metrics(
        sig["t"],
        sig["x"],
        sig["y"],
        sig["x_d"],
        sig["y_d"],
        sig["tau_r"],
        sig["tau_l"],
        twin=(twin.signals["x"], twin.signals["y"]) if twin is not None else None,
        slip_end_s=slip_active_until_s(s.setup.slip),
        state=(sig["phi"], sig["v"], sig["w"]),
        failure=failure,
    )


def _aligned(t: np.ndarray, t_twin: np.ndarray, a: np.ndarray) -> np.ndarray:
    """The twin's signal ``a`` (sampled at t_twin) on the run's time grid t."""
    n = min(t.size, t_twin.size)
    if t.size == t_twin.size and np.array_equal(t[:n], t_twin[:n]):
        return a
    if t_twin.size < 2:
        return np.full(t.shape, np.nan)
    out: np.ndarray = np.interp(t, t_twin, a, left=np.nan, right=np.nan)
    return out


def _run_pure(s: Scenario, kind: str, with_twin: bool) -> Run:
    controller = build_controller(s.controller, s.model)
    t0 = time.perf_counter()
    result = simulate(s.setup, controller)
    wall = time.perf_counter() - t0
    twin: SimResult | None = None
    twin_wall = 0.0
    if with_twin:
        t1 = time.perf_counter()
        twin = simulate(twin_setup(s.setup, s.model), build_controller(s.controller, s.model))
        twin_wall = time.perf_counter() - t1
    assert result.metrics is not None
    return Run(
        s,
        result.controller,
        result.metrics,
        result.steps,
        result.dt_s,
        wall,
        result.invalid_steps,
        result,
        rejection=_pure_rejection(s, result, twin),
        twin_wall_s=twin_wall,
    )


def _loop_run(
    s: Scenario, kind: str, telemetry: str
) -> tuple[RunSummary | None, list[EventOutcome], float, dict[str, np.ndarray], str]:
    """One loop run: (summary, event outcomes, wall time, truth trace, failure).

    A plant that blows up raises from inside the loop (math domain errors of a non-finite state):
    the run is then cut short, not a crash, when its trace already shows the divergence."""
    from wmr.runtime.sim.scenario_loop import LoopTrace, run_in_loop

    trace = LoopTrace()
    t0 = time.perf_counter()
    try:
        summary, outcomes, wall = run_in_loop(s, kind, telemetry, trace)
    except (ArithmeticError, ValueError) as exc:
        tr = trace.arrays()
        probe = _rejection(s, tr, None, "")
        if not probe.diverged:
            raise
        reason = (
            f"cut short: the plant failed at t = {tr['t'][-1]:.3f} s ({exc}) after {probe.diverged_reason}"
        )
        return None, [], time.perf_counter() - t0, tr, reason
    failure = "" if summary.reason == "duration reached" else f"cut short: {summary.reason}"
    return summary, outcomes, wall, trace.arrays(), failure


def _rejection(
    s: Scenario, tr: dict[str, np.ndarray], twin: tuple[np.ndarray, np.ndarray] | None, failure: str
) -> RejectionMetrics:
    # The slip profile runs on the plant's clock, which started with the runtime, before motion.
    offset = float(tr["t_plant"][0] - tr["t"][0]) if tr["t"].size else 0.0
    return rejection_metrics(
        tr["t"],
        tr["x"],
        tr["y"],
        tr["x_d"],
        tr["y_d"],
        tr["tau_r"],
        tr["tau_l"],
        twin=twin,
        slip_end_s=slip_active_until_s(s.setup.slip) - offset,
        state=(tr["phi"], tr["v"], tr["w"]),
        failure=failure,
    )


def _trace_metrics(tr: dict[str, np.ndarray]) -> TrackingMetrics:
    """Tracking metrics of a run cut short, from its truth trace (no velocity error: nan)."""
    nan = np.full(tr["t"].shape, np.nan)
    with np.errstate(all="ignore"):
        return compute_metrics(
            tr["t"], tr["x"], tr["y"], tr["x_d"], tr["y_d"], nan, nan, tr["tau_r"], tr["tau_l"], nan, nan
        )


def _run_loop(s: Scenario, kind: str, telemetry: str, with_twin: bool) -> Run:
    if not s.loop:  # `wmr sim --loop`: the checks a loop scenario passed when it was read
        check_loop_timeouts(s.setup.dt_s, s.safety)
    summary, outcomes, wall, tr, failure = _loop_run(s, kind, telemetry)
    if tr["t"].size < 2 or (summary is not None and summary.metrics is None):
        raise ConfigError(s.source, "the run ended before it could be measured")
    twin_xy: tuple[np.ndarray, np.ndarray] | None = None
    twin_wall = 0.0
    if with_twin:
        _, _, twin_wall, tw, _ = _loop_run(twin_scenario(s), kind, "")
        if tw["t"].size:
            twin_xy = (_aligned(tr["t"], tw["t"], tw["x"]), _aligned(tr["t"], tw["t"], tw["y"]))
    rejection = _rejection(s, tr, twin_xy, failure)
    if summary is None or summary.metrics is None:  # cut short by the plant: what the trace says
        return Run(s, kind, _trace_metrics(tr), int(tr["t"].size), s.setup.dt_s, wall, mode="loop",
                   rejection=rejection, twin_wall_s=twin_wall, trace=tr)  # fmt: skip
    state = str(summary.safety["state"]) if summary.safety is not None else None
    return Run(
        s,
        kind,
        summary.metrics,
        summary.ticks,
        s.setup.dt_s,
        wall,
        summary.invalid_commands,
        events=[o.as_json() for o in outcomes] if s.events else None,
        final_state=state,
        mode="loop",
        rejection=rejection,
        twin_wall_s=twin_wall,
        trace=tr,
    )


def run_one(
    scenario: Scenario, kind: str, telemetry: str = "", *, loop: bool = False, twin: bool = True
) -> Run:
    """One run and (``twin``) its twin: through the loop when the scenario has events or ``loop: true``,
    or ``loop`` asks for it, else the pure simulation. A loop run publishes over zenoh on
    ``telemetry`` when given (else no port; never the twin)."""
    s = with_controller(scenario, kind)
    if s.events or s.loop or loop:
        return _run_loop(s, kind, telemetry, twin)
    return _run_pure(s, kind, twin)
