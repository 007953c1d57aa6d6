"""The loop process closed on the fake drivers and the plant: timing, faults, shutdown, sd_notify."""

from __future__ import annotations

import dataclasses
import socket
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from wmr.drivers.sim.world import SimWorld
from wmr.runtime.config.runtime_config import RuntimeConfig, load_config
from wmr.runtime.loop.clock import VirtualClock
from wmr.runtime.loop.runtime import Runtime, StartupError
from wmr.runtime.loop.sdnotify import SdNotifier
from wmr.runtime.ports import robot_ports, sim_host


def sim_config(**loop_changes: object) -> RuntimeConfig:
    cfg = load_config()
    if loop_changes:
        cfg = dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, **loop_changes))  # type: ignore[arg-type]
    return cfg


def sim_runtime(cfg: RuntimeConfig, **ports: Any) -> tuple[Runtime, SimWorld]:
    """A Runtime on the simulated robot of ``cfg``, and that robot's world (made here, not by the loop)."""
    host = sim_host(cfg)
    assert host is not None
    return Runtime(cfg, robot_ports(cfg, sim=host, **ports)), host.world


def test_tick_count_within_one_and_summary() -> None:
    cfg = sim_config(rate_hz=500.0)
    rt, _ = sim_runtime(cfg)
    s = rt.run(duration_s=2.0)
    assert s.reason == "duration reached"
    # Every deadline is either run or counted as skipped: 2 s at 500 Hz = 1000 (+-1).
    assert abs(s.ticks + s.stats.missed_ticks - 1000) <= 1
    assert s.metrics is not None and s.metrics.max_error_m <= 1.05
    assert s.stats.tick.count == s.ticks
    assert s.stats.wake.count == s.ticks
    assert s.invalid_commands == 0


def test_commanded_stop_leaves_torque_zero_and_drives_disabled() -> None:
    rt, world = sim_runtime(sim_config())
    seen: list[tuple[float, float]] = []

    def stop_at_half_second(r: Runtime, now_s: float) -> None:
        seen.append(world.torque)
        if now_s > 0.8:
            r.request_stop("test stop")

    rt.hooks.append(stop_at_half_second)
    s = rt.run()
    assert s.reason == "test stop"
    assert any(abs(t[0]) > 0.1 for t in seen)  # it was driving
    assert world.torque == (0.0, 0.0)
    assert rt.drivers is not None and not rt.drivers.drives.enabled


def test_overrun_skips_missed_ticks_and_counts_them() -> None:
    cfg = sim_config(rate_hz=500.0)
    rt, _ = sim_runtime(cfg)
    stalled = []

    def stall_once(r: Runtime, now_s: float) -> None:
        if now_s > 0.5 and not stalled:
            stalled.append(now_s)
            time.sleep(0.0203)  # a 20 ms stall: ~10 deadlines missed

    rt.hooks.append(stall_once)
    s = rt.run(duration_s=1.5)
    assert s.stats.overruns >= 1
    assert s.stats.missed_ticks >= 9  # the stall alone misses 10 deadlines; a loaded machine may add some
    assert abs(s.ticks + s.stats.missed_ticks - 750) <= 2  # skipped, not caught up
    assert s.stats.dt_clamped >= 1  # the long dt after the stall was clamped


def test_estimator_within_2cm_under_paper_slip() -> None:
    """Fake StarGazer 10 Hz, 50 ms late, 1 cm noise; IMU 200 Hz with bias; encoders every tick. The
    filter itself within 2 cm RMS; what the controller sees (the output, its fix corrections smoothed
    over 0.1 s: docs/estimation.md) lags it during the start-up skid, within 2.5 cm. On a virtual
    clock: the estimator's accuracy, not the machine's load (on the real clock an early stall of a
    loaded CI run once left the filter 12 cm off for the whole run: an open follow-up)."""
    rt, world = sim_runtime(
        sim_config(rate_hz=500.0), clock=(clock := VirtualClock()), sleep_until=clock.sleep_until
    )
    err2: list[float] = []

    def filter_error(r: Runtime, now_s: float) -> None:
        if r.estimator.initialised:
            truth = world.state()
            x, y, _ = r.estimator.filter_pose()
            err2.append((truth.x_p_m - x) ** 2 + (truth.y_p_m - y) ** 2)

    rt.hooks.append(filter_error)
    s = rt.run(duration_s=10.0)
    assert s.estimation_rms_m is not None
    assert (sum(err2) / len(err2)) ** 0.5 <= 0.02
    assert s.estimation_rms_m <= 0.025


def test_startup_without_position_fix_fails_cleanly() -> None:
    cfg = sim_config(startup_timeout_s=0.3)
    position = cfg.drivers["position"]
    blind = dataclasses.replace(position.settings, dead_zones=((-100.0, -100.0, 100.0, 100.0),))
    cfg = dataclasses.replace(
        cfg, drivers={**cfg.drivers, "position": dataclasses.replace(position, settings=blind)}
    )
    rt, world = sim_runtime(cfg)
    with pytest.raises(StartupError, match="no position fix within loop.startup_timeout_s"):
        rt.run(duration_s=1.0)
    assert world.torque == (0.0, 0.0)


class NotifyListener:
    """A real NOTIFY_SOCKET datagram socket, read by a thread as promptly as systemd reads it (the
    kernel queues only ~10 datagrams per unix socket, so an unread socket makes sends fail)."""

    def __init__(self, tmp_path: Path) -> None:
        self.path = tmp_path / "notify.sock"
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(self.path))
        self.sock.settimeout(0.05)
        self.messages: list[str] = []
        self._lock = threading.Lock()
        self._run = True
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while self._run:
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            with self._lock:
                self.messages.append(data.decode())

    def env(self) -> dict[str, str]:
        return {"NOTIFY_SOCKET": str(self.path), "WATCHDOG_USEC": "200000"}

    def take(self) -> list[str]:
        with self._lock:
            out, self.messages = self.messages, []
        return out

    def close(self) -> list[str]:
        time.sleep(0.1)
        self._run = False
        self._thread.join()
        self.sock.close()
        return self.take()


def test_sd_notify_ready_watchdog_status_stopping(tmp_path: Path) -> None:
    listener = NotifyListener(tmp_path)
    notifier = SdNotifier.from_env(listener.env())
    rt, _ = sim_runtime(sim_config(), notifier=notifier)
    rt.run(duration_s=1.0)
    msgs = listener.close()
    assert notifier.send_failures == 0
    assert msgs.count("READY=1") == 1
    ready_at = msgs.index("READY=1")
    assert all(not m.startswith("WATCHDOG=1") for m in msgs[:ready_at])
    assert sum(m == "WATCHDOG=1" for m in msgs) >= 8  # 1 s at 100 ms (half the 200 ms interval)
    assert any(m.startswith("STATUS=") for m in msgs)
    assert msgs[-1] == "STOPPING=1"


def test_no_watchdog_while_loop_is_unhealthy(tmp_path: Path) -> None:
    """A loop that overruns every tick stops kicking the watchdog, so systemd would kill it."""
    listener = NotifyListener(tmp_path)
    cfg = sim_config(rate_hz=500.0)
    cfg = dataclasses.replace(cfg, systemd=dataclasses.replace(cfg.systemd, max_overrun_streak=5))
    rt, _ = sim_runtime(cfg, notifier=SdNotifier.from_env(listener.env()))
    kicks_before: list[int] = []

    def overload(r: Runtime, now_s: float) -> None:
        if now_s > 0.5:
            if not kicks_before:
                kicks_before.append(sum(m == "WATCHDOG=1" for m in listener.take()))
            time.sleep(0.0045)  # every tick overruns its 2 ms period

    rt.hooks.append(overload)
    rt.run(duration_s=1.5)
    later = listener.close()
    assert kicks_before and kicks_before[0] >= 2
    assert sum(m == "WATCHDOG=1" for m in later) <= 1  # at most one before the streak crossed 5
