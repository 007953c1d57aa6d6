"""The drivers' own clock (TransportFactory.monotonic / sleep: their blocking phases' deadlines) is
recorded (``/clock/drivers``) and given back in a replay, so a deadline that ran out in the recording
(a GC pause, a loaded machine) runs out at the same call in the replay (docs/replay.md)."""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import yaml
from rec_helpers import emulated_yaml
from wmr.drivers import transport
from wmr.runtime.config.runtime_config import RuntimeConfig, load_config
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.loop.sdnotify import SdNotifier
from wmr.runtime.record import format as rf
from wmr.runtime.record.capture_transport import Capture, CaptureTransportFactory, VirtualTime
from wmr.runtime.record.reader import read_recording
from wmr.runtime.record.recorder import Recorder
from wmr.runtime.record.replay import Replayer
from wmr.runtime.record.replay_config import replay_config
from wmr.runtime.record.replay_transport import ReplayTransportFactory, Segments


def _cfg(tmp_path: Path) -> RuntimeConfig:
    path = tmp_path / "emulated.yaml"
    path.write_text(yaml.safe_dump(emulated_yaml()), encoding="utf-8")
    return load_config(path)


class _SdoDeadlineJump(transport.TransportFactory):
    """The real devices, but the drivers' clock jumps 10 s ahead once: at the CiA 402 driver's fifth
    look at the clock while it waits for an SDO answer in the start-up. That SDO wait times out
    (as a GC pause makes one time out) and the driver sends the request again."""

    def __init__(self) -> None:
        self.sdo_reads = 0

    def monotonic(self) -> float:
        t = super().monotonic()
        caller = sys._getframe(1)
        while caller.f_code.co_name == "monotonic" and caller.f_back is not None:
            caller = caller.f_back  # past the recording factory's wrapper
        outer = caller.f_back
        if caller.f_code.co_name == "_pump" and outer is not None and outer.f_code.co_name == "_sdo":
            self.sdo_reads += 1
            if self.sdo_reads == 5:
                return t + 10.0
        return t


def test_a_recording_whose_start_up_deadline_expired_replays_identically(tmp_path: Path) -> None:
    cfg = _cfg(tmp_path)
    path = tmp_path / "jump.mcap"
    recorder = Recorder(path, cfg)
    jumping = _SdoDeadlineJump()
    summary = Runtime(cfg, recorder.ports(transports=jumping, notifier=SdNotifier(None))).run(0.5)
    recorder.close(summary.reason)
    assert jumping.sdo_reads > 5
    rec = read_recording(path)
    startup = rec.driver_clock[rf.SEG_STARTUP]
    assert any(b - a > 5.0 for a, b in itertools.pairwise(startup))  # the jump is on file
    result = Replayer(rec, replay_config(rec)).run()
    assert result.identical, (result.first, result.mismatches)

    # Without the recorded clock (as before /clock/drivers) the SDO does not time out in the replay:
    # one request fewer in the start-up.
    old = read_recording(path)
    old.driver_clock = {}
    diverged = Replayer(old, replay_config(old)).run()
    assert not diverged.identical
    assert diverged.first is not None and diverged.first.seg == rf.SEG_STARTUP
    assert diverged.first.channel == "/can/cia402/tx"


def test_the_replay_clock_gives_the_recorded_values_then_the_real_clock_from_the_last(tmp_path: Path) -> None:
    cfg = _cfg(tmp_path)
    path = tmp_path / "short.mcap"
    recorder = Recorder(path, cfg)
    summary = Runtime(cfg, recorder.ports(notifier=SdNotifier(None))).run(0.1)
    recorder.close(summary.reason)
    rec = read_recording(path)
    rec.driver_clock = {rf.SEG_STARTUP: [1000.0, 1000.5], rf.seg_tick(3): [2000.0]}
    where = Segments()
    f = ReplayTransportFactory(rec, where, [])
    assert (f.monotonic(), f.monotonic()) == (1000.0, 1000.5)
    f.sleep(5.0)  # at once: the clock is the recorded one
    past = f.monotonic()  # past the recorded values: the real clock, on from the last one
    assert 1000.5 <= past < 1001.5 and f.clock_fallbacks == 1
    where.seg = rf.seg_tick(3)
    assert f.monotonic() == 2000.0
    where.seg = rf.SEG_STARTUP
    assert 2000.0 <= f.monotonic() < 2001.0


def test_a_capture_times_the_drivers_on_its_virtual_clock(tmp_path: Path) -> None:
    cap = Capture(tmp_path, tmp_path / "robot.yaml", [], [], {}, 5_000_000_000, 6_000_000_000)
    clock = VirtualTime(cap.start_ns)
    cfg = _cfg(tmp_path)
    f = CaptureTransportFactory(cap, cfg, clock, lambda: False)
    assert f.monotonic() == 0.0
    f.sleep(0.002)
    assert clock.now_ns == 5_002_000_000 and f.monotonic() == 0.002
    bus = f.open_can_bus("virtual", "can0")
    assert bus.recv(timeout=0.25) is None  # nothing captured: the wait moves the clock by its timeout
    assert f.monotonic() == 0.252
