"""Scenarios with scripted events run through the real loop (drivers, estimator, supervisor) in
simulated time, as fast as the machine goes: the same pipeline as `wmr run` on the simulated robot,
with a virtual clock instead of the wall clock.

A simulation opens no network port: the embedded configuration's telemetry (a zenoh listener on
tcp/127.0.0.1:7447, where a robot on the same machine listens) is off unless asked for with an
endpoint (``wmr sim --telemetry [ENDPOINT]``); asked for, a node that cannot open is an error."""

from __future__ import annotations

import dataclasses
import time

from runtime.app import RunSummary, Runtime
from runtime.clock import VirtualClock
from runtime.config import RuntimeConfig, load_config
from runtime.events import EventOutcome, EventRunner
from runtime.realtime import RealtimeConfig
from runtime.scenario import Scenario
from runtime.sdnotify import SdNotifier


def loop_config(scenario: Scenario, kind: str, telemetry: str = "") -> RuntimeConfig:
    """The embedded sim configuration with the scenario's robot, trajectory, controller, plant and safety.

    Telemetry off, unless ``telemetry`` names the endpoint to listen on (then it must open)."""
    base = load_config()
    assert base.sim is not None
    s = scenario.setup
    if telemetry:
        tel = dataclasses.replace(base.telemetry, enabled=True, listen=(telemetry,), required=True)
    else:
        tel = dataclasses.replace(base.telemetry, enabled=False)
    return dataclasses.replace(
        base,
        telemetry=tel,
        model=scenario.model,
        trajectory=s.trajectory,
        trajectory_kind=getattr(s.trajectory, "name", "?"),
        controller=dataclasses.replace(scenario.controller, kind=kind),
        loop=dataclasses.replace(
            base.loop, rate_hz=1.0 / s.dt_s, autostart=True, realtime=RealtimeConfig(gc_freeze=False)
        ),
        sim=dataclasses.replace(
            base.sim,
            slip=s.slip,
            plant_params=s.plant_params,
            load_torque_nm=s.load_torque_nm,
            load_ripple_nm=s.load_ripple_nm,
            load_ripple_hz=s.load_ripple_hz,
            initial_pose=s.initial_pose,
            initial_velocity=s.initial_velocity,
            devices="fake",
            rolling_resistance=s.rolling_resistance,
            friction_mu=s.friction_mu,
        ),
        safety=scenario.safety if scenario.safety is not None else base.safety,
    )


def run_in_loop(
    scenario: Scenario, kind: str, telemetry: str = ""
) -> tuple[RunSummary, list[EventOutcome], float]:
    cfg = loop_config(scenario, kind, telemetry)
    clock = VirtualClock()
    rt = Runtime(cfg, notifier=SdNotifier(None), clock=clock, sleep_until=clock.sleep_until)
    runner = EventRunner(scenario.events, stall=clock.stall)
    rt.hooks.append(runner)
    t0 = time.perf_counter()
    summary = rt.run(scenario.setup.duration_s)
    return summary, runner.outcomes, time.perf_counter() - t0
