"""`sim.devices: emulated`: the real drivers end to end against device emulators fed from the plant."""

from __future__ import annotations

import threading

from wmr.runtime.config.runtime_config import emulated_devices, load_config
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.ports import robot_ports, sim_host


def test_real_drivers_drive_the_emulated_robot() -> None:
    cfg = load_config()
    assert cfg.sim is not None
    cfg = emulated_devices(cfg)
    threads_before = threading.active_count()
    host = sim_host(cfg)
    assert host is not None
    world = host.world
    rt = Runtime(cfg, robot_ports(cfg, sim=host))
    s = rt.run(duration_s=4.0)
    assert rt.drivers is not None
    names = {d.name for d in rt.drivers.all()}
    assert any("cia402" in n for n in names) and any("stargazer" in n for n in names)
    assert s.reason == "duration reached"
    assert s.ticks > 1500  # 4 s at 500 Hz, with some slack for a loaded machine
    assert s.metrics is not None
    assert s.metrics.final_error_m < s.metrics.max_error_m  # it is converging onto the circle
    assert s.estimation_rms_m is not None and s.estimation_rms_m < 0.05
    assert world.torque == (0.0, 0.0)  # stopped through the CiA 402 drive
    for d in rt.drivers.all():
        assert d.health.messages > 0, d.name
    assert threading.active_count() <= threads_before  # every emulator thread was stopped


def test_an_operator_estop_is_a_quick_stop_by_the_emulated_drives_and_a_reset_restarts() -> None:
    """Issue 10.1/10.3 on the real CiA 402 driver: e-stop at 1.5 s -> the drives' own quick stop ramp
    (the robot stands within 0.1 s of braking distance, not a coast), reset and start -> RUN again."""
    from wmr.drivers.cia402.protocol import PowerState as PS

    cfg = load_config()
    assert cfg.sim is not None
    cfg = emulated_devices(cfg)
    host = sim_host(cfg)
    assert host is not None
    world = host.world
    rt = Runtime(cfg, robot_ports(cfg, sim=host))
    seen: dict[str, object] = {}

    def script(r: Runtime, now_s: float) -> None:
        t = now_s - r.motion_start_s
        assert r.plant is not None and not r.plant.fed_by_loop  # the emulators advance the world
        if t >= 1.5 and "estop" not in seen:
            seen["estop"] = world.state().forward_mps
            r.commands.put("estop", source="test")
        if t >= 2.5 and "stood" not in seen:
            emu = host.emulators["drives"]
            seen["stood"] = abs(world.state().forward_mps)
            seen["states"] = (emu.power_state(1), emu.power_state(2))  # type: ignore[attr-defined]
            r.commands.put("reset", source="test")
        if t >= 2.7 and "start" not in seen:
            seen["start"] = True
            r.commands.put("start", source="test")
        if t >= 3.8 and "moving" not in seen and r.safety is not None:
            seen["moving"] = (r.safety.output.state.value, abs(world.state().forward_mps))

    rt.hooks.append(script)
    rt.run(duration_s=4.0)
    assert abs(float(seen["estop"])) > 0.2  # it was moving  # type: ignore[arg-type]
    assert float(seen["stood"]) < 0.01  # type: ignore[arg-type]
    assert seen["states"] == (PS.SWITCH_ON_DISABLED, PS.SWITCH_ON_DISABLED)  # ramped, then off
    state, speed = seen["moving"]  # type: ignore[misc]
    assert state == "RUN" and speed > 0.05
