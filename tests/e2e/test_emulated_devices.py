"""`sim.devices: emulated`: the real drivers end to end against device emulators fed from the plant."""

from __future__ import annotations

import dataclasses
import threading

from runtime.app import Runtime
from runtime.config import load_config


def test_real_drivers_drive_the_emulated_robot() -> None:
    cfg = load_config()
    assert cfg.sim is not None
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, devices="emulated"))
    threads_before = threading.active_count()
    rt = Runtime(cfg)
    s = rt.run(duration_s=4.0)
    assert rt.drivers is not None
    names = {d.name for d in rt.drivers.all()}
    assert any("cia402" in n for n in names) and any("stargazer" in n for n in names)
    assert s.reason == "duration reached"
    assert s.ticks > 1500  # 4 s at 500 Hz, with some slack for a loaded machine
    assert s.metrics is not None
    assert s.metrics.final_error_m < s.metrics.max_error_m  # it is converging onto the circle
    assert s.estimation_rms_m is not None and s.estimation_rms_m < 0.05
    assert rt.world is not None and rt.world.torque == (0.0, 0.0)  # stopped through the CiA 402 drive
    for d in rt.drivers.all():
        assert d.health.messages > 0, d.name
    assert threading.active_count() <= threads_before  # every emulator thread was stopped
