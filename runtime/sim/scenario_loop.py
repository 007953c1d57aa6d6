"""Scenarios through the real loop (drivers, estimator, supervisor) in simulated time, as fast as the
machine goes: the same pipeline as `wmr run` on the simulated robot, with a virtual clock instead of
the wall clock. Scenarios with scripted events always run here; any other does with ``loop: true`` or
``wmr sim --loop``.

A simulation opens no network port: the embedded configuration's telemetry (a zenoh listener on
tcp/127.0.0.1:7447, where a robot on the same machine listens) is off unless asked for with an
endpoint (``wmr sim --telemetry [ENDPOINT]``); asked for, a node that cannot open is an error.

Besides the runtime's own summary (its metrics are on the estimated pose, as on the robot), every
tick's simulated truth is traced (``LoopTrace``): the true position of P, the reference the
controller was given and the applied torque, for the rejection metrics (control/metrics.py), and what
the plots need besides (TRACE_COLUMNS).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
from wmr.drivers.sim.fake.drives import FakeDriveSettings
from wmr.drivers.sim.world import SimWorld
from wmr.runtime.config.runtime_config import RuntimeConfig, load_config
from wmr.runtime.loop.clock import VirtualClock
from wmr.runtime.loop.ports import TickObserver
from wmr.runtime.loop.realtime import RealtimeConfig
from wmr.runtime.loop.runtime import RunSummary, Runtime
from wmr.runtime.ports import sim_host, virtual_time_ports
from wmr.runtime.safety.inputs import SafetyState
from wmr.runtime.sim.events import EventOutcome, EventRunner
from wmr.runtime.sim.scenario import Scenario

#: Trace columns: run time (from motion start), true P (x, y), heading, v, w, reference (x, y), applied
#: torque, and the plant's own time (it started with the runtime, before motion: the slip's clock).
#: For plots (runtime/sim/plot_data.py): the reference rates as the controller got them (scaled by the
#: supervisor), the controller's status (zeta_c, D_hat, mu_hat), the torque the simulated drives hold
#: (for the true lumped disturbance) and the supervisor's state (its index in SAFETY_STATES).
TRACE_COLUMNS: tuple[str, ...] = ("t", "x", "y", "phi", "v", "w", "x_d", "y_d", "tau_r", "tau_l", "t_plant")
TRACE_COLUMNS += ("v_d", "w_d", "v_c", "w_c", "d_hat_v", "d_hat_w", "mu_v", "mu_w")
TRACE_COLUMNS += ("tau_plant_r", "tau_plant_l", "safety_state")
SAFETY_STATES = tuple(s.value for s in SafetyState)


def loop_config(scenario: Scenario, kind: str, telemetry: str = "") -> RuntimeConfig:
    """The embedded sim configuration with the scenario's robot, trajectory, controller, plant and safety.

    The plant's torque limit (``plant.torque_limit_nm``) becomes the fake drives' own clamp, after the
    supervisor's (``safety.torque_limit_nm``). Telemetry off, unless ``telemetry`` names the endpoint
    to listen on (then it must open)."""
    base = load_config()
    assert base.sim is not None
    s = scenario.setup
    if telemetry:
        tel = dataclasses.replace(base.telemetry, enabled=True, listen=(telemetry,), required=True)
    else:
        tel = dataclasses.replace(base.telemetry, enabled=False)
    drivers = dict(base.drivers)
    drives = drivers["drives"]
    if isinstance(drives.settings, FakeDriveSettings):
        clamp = s.torque_limit_nm if math.isfinite(s.torque_limit_nm) else 0.0  # 0: no clamp
        drivers["drives"] = dataclasses.replace(
            drives, settings=dataclasses.replace(drives.settings, torque_limit_nm=clamp)
        )
    return dataclasses.replace(
        base,
        telemetry=tel,
        model=scenario.model,
        trajectory=s.trajectory,
        trajectory_kind=getattr(s.trajectory, "name", "?"),
        controller=dataclasses.replace(scenario.controller, kind=kind),
        drivers=drivers,
        loop=dataclasses.replace(
            base.loop, rate_hz=1.0 / s.dt_s, autostart=True, realtime=RealtimeConfig(gc_freeze=False)
        ),
        sim=dataclasses.replace(
            base.sim,
            slip=s.slip,
            plant=s.plant_params,
            initial_pose=s.initial_pose,
            initial_velocity=s.initial_velocity,
            devices="fake",
        ),
        safety=scenario.safety if scenario.safety is not None else base.safety,
    )


@dataclass(slots=True)
class LoopTrace:
    """The simulated truth of every tick of a loop run (columns as TRACE_COLUMNS)."""

    rows: list[tuple[float, ...]] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        data = np.array(self.rows, dtype=np.float64).reshape(-1, len(TRACE_COLUMNS))
        return {name: data[:, i].copy() for i, name in enumerate(TRACE_COLUMNS)}


def _trace(rt: Runtime, world: SimWorld, trace: LoopTrace) -> TickObserver:
    """A tick observer tracing the truth (the world was advanced to now_s at the tick's start) beside
    the tick's reference (the trajectory's sample at the path time, ``Runtime.path_sample``)."""
    append = trace.rows.append
    codes = {name: float(i) for i, name in enumerate(SAFETY_STATES)}
    nan = math.nan

    def observe(tick: int, now_s: float, tau_r: float, tau_l: float, state: str) -> None:
        ref = rt.path_sample
        st = world.state()
        if ref is not None:
            xd, yd = ref.x_m, ref.y_m
            scale = rt.safety.scaler.scale if rt.safety is not None else 1.0
            vd, wd = scale * ref.v_mps, scale * ref.w_radps
        else:
            xd = yd = vd = wd = nan
        v_c, w_c, _, _, _, d_v, d_w, mu_v, mu_w = rt.controller.status
        held_r, held_l = world.torque
        append((
            now_s - rt.motion_start_s, st.x_p_m, st.y_p_m, st.phi_rad, st.v_mps, st.w_radps, xd, yd,
            tau_r, tau_l, st.t_s, vd, wd, v_c, w_c, d_v, d_w, mu_v, mu_w, held_r, held_l,
            codes.get(state, nan),
        ))  # fmt: skip

    return observe


def run_in_loop(
    scenario: Scenario, kind: str, telemetry: str = "", trace: LoopTrace | None = None
) -> tuple[RunSummary, list[EventOutcome], float]:
    """One loop run of ``scenario`` with controller ``kind``; ``trace`` (when given) gets its truth."""
    cfg = loop_config(scenario, kind, telemetry)
    clock = VirtualClock()
    host = sim_host(cfg)
    assert host is not None, "a scenario runs the simulated robot"
    runner = EventRunner(scenario.events, stall=clock.stall, world=host.world)
    ports = virtual_time_ports(cfg, host, clock, tick_hooks=[runner])
    rt = Runtime(cfg, ports)
    if trace is not None:
        ports.tick_observers.append(_trace(rt, host.world, trace))
    t0 = time.perf_counter()
    summary = rt.run(scenario.setup.duration_s)
    return summary, runner.outcomes, time.perf_counter() - t0
