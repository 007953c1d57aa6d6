"""A replay skips exactly the deadlines the recorded loop skipped, however the clock moved between reads.

The recorded loop once read its clock twice at a tick boundary (the scheduler's read, then its own): a
late tick whose second read fell a period later than the scheduler's made a replay skip one deadline
more than the recording did (a loaded machine's fresh recording diverged on /ticks missed_ticks).
"""

from __future__ import annotations

import dataclasses
import random
from pathlib import Path

from wmr.runtime.config.runtime_config import load_config
from wmr.runtime.loop.clock import VirtualClock
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.loop.sdnotify import SdNotifier
from wmr.runtime.record.reader import read_recording
from wmr.runtime.record.recorder import start_recording
from wmr.runtime.record.replay import replay_file
from wmr.runtime.telemetry.config import TelemetryConfig


class BusyClock(VirtualClock):
    """Virtual time that also passes while the loop works: every read costs 0.3 ms, and now and then
    the loop stalls for 1-4 periods (a loaded machine)."""

    def __init__(self, period_ns: int, seed: int) -> None:
        super().__init__()
        self._period = period_ns
        self._rng = random.Random(seed)
        self.stalls = 0

    def __call__(self) -> int:
        self.now_ns += 300_000
        if self._rng.random() < 0.01:
            self.now_ns += int(self._rng.uniform(1.0, 4.0) * self._period)
            self.stalls += 1
        return self.now_ns


def test_a_recording_with_late_ticks_replays_the_same_skips(tmp_path: Path) -> None:
    cfg = dataclasses.replace(load_config(), telemetry=TelemetryConfig())
    period_ns = round(1e9 / cfg.loop.rate_hz)
    path = tmp_path / "late.mcap"
    rec = start_recording(path, cfg, realtime=False)
    clock = BusyClock(period_ns, seed=7)
    rt = Runtime(cfg, rec.ports(clock=clock, sleep_until=clock.sleep_until, notifier=SdNotifier(None)))
    summary = rt.run(2.0)
    assert rec.close(summary.reason).dropped == 0
    recording = read_recording(path)
    assert clock.stalls >= 10 and recording.ticks[-1].missed_ticks >= 10, "the run must have skipped ticks"
    result = replay_file(path)
    assert result.identical, (result.first, result.mismatches)
    assert result.compared_ticks == len(recording.ticks)
