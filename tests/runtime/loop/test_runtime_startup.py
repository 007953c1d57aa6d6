"""Start-up order: the zenoh node opens before any device (so commands may arrive while start-up waits
for the drives and a fix); those are not applied late, except an e-stop. A stop requested during
start-up never enables the drives."""

from __future__ import annotations

import dataclasses

import pytest
from wmr.drivers.sim.fake.drives import FakeWheelDrives
from wmr.runtime.config.runtime_config import load_config
from wmr.runtime.loop.clock import VirtualClock
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.ports import virtual_time_ports


def _runtime(autostart: bool = False) -> Runtime:
    cfg = load_config()
    cfg = dataclasses.replace(
        cfg,
        loop=dataclasses.replace(cfg.loop, autostart=autostart),
        telemetry=dataclasses.replace(cfg.telemetry, enabled=False),
    )
    clock = VirtualClock()
    return Runtime(cfg, virtual_time_ports(cfg, None, clock))


def test_a_command_that_arrived_during_start_up_is_refused_not_applied_late() -> None:
    rt = _runtime()
    token = rt.commands.put("start", source="zenoh")  # as the node does while start-up waits
    s = rt.run(duration_s=1.0)
    result = rt.commands.wait(token, 0.0)
    assert result is not None and not result.accepted and "during start-up" in result.reason
    assert s.safety is not None and s.safety["state"] == "STOP", "a stale start must not move the robot"


def test_an_e_stop_that_arrived_during_start_up_latches() -> None:
    rt = _runtime(autostart=True)
    token = rt.commands.put("estop", source="zenoh")
    s = rt.run(duration_s=1.0)
    result = rt.commands.wait(token, 0.0)
    assert result is not None and result.accepted
    assert s.safety is not None and s.safety["state"] == "ESTOP"


def test_a_stop_during_start_up_never_enables_the_drives(monkeypatch: pytest.MonkeyPatch) -> None:
    activated: list[bool] = []
    activate = FakeWheelDrives.activate

    def counting(self: FakeWheelDrives) -> None:
        activated.append(True)
        activate(self)

    monkeypatch.setattr(FakeWheelDrives, "activate", counting)
    rt = _runtime(autostart=True)
    rt.request_stop("SIGINT received")  # the signal came while start-up waited
    s = rt.run(duration_s=1.0)
    assert s.reason == "SIGINT received" and s.ticks == 0
    assert activated == []
    assert rt.drivers is not None and all(not getattr(d, "opened", False) for d in rt.drivers.all())


def test_the_duration_counts_from_the_enabled_drives_not_from_before_enabling(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Enabling the drives may take seconds (a slow machine, an emulated CPU); `--duration` is motion:
    a run whose enabling took longer than its duration ran 0 ticks before."""
    clock = VirtualClock()
    activate = FakeWheelDrives.activate

    def slow(self: FakeWheelDrives) -> None:
        activate(self)
        clock.stall(2.0)  # enabling took 2 s of the loop's clock

    monkeypatch.setattr(FakeWheelDrives, "activate", slow)
    cfg = load_config()
    cfg = dataclasses.replace(cfg, telemetry=dataclasses.replace(cfg.telemetry, enabled=False))
    rt = Runtime(cfg, virtual_time_ports(cfg, None, clock))
    s = rt.run(duration_s=1.0)
    assert s.reason == "duration reached"
    expected = round(1.0 * cfg.loop.rate_hz)
    assert expected - 2 <= s.ticks <= expected + 1, s.ticks
