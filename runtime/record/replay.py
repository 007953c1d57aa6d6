"""``wmr replay``: a recording's inputs through the real decoders and the whole control stack, compared.

The runtime is built from the recorded configuration (or another one, for ``--config``; see
runtime/record/replay_config.py) with the recorded driver settings and no simulated world (the
recording is the world), and run with

- a ReplayTransportFactory (runtime/record/replay_transport.py): each bus or port a driver opens is
  the recorded stream of the same driver (in the same order), serving what the recorded calls
  returned in the same phase or tick; what is sent goes nowhere and is compared;
- a ReplayClock (runtime/record/replay_clock.py): the loop clock's recorded values before the first
  tick, then each tick's recorded start (set at the end of the previous tick), so ``now_s``, ``dt``
  and the missed ticks are the recorded ones;
- at the start of each tick, the recorded overrun streak (a replay has no overruns of its own) and
  the operator commands the loop took in that tick.

Each tick's outputs (tau_r, tau_l as IEEE doubles, bit for bit; the safety state) are compared with
the recorded ones; so are the frames and bytes the drivers sent, and how many recorded inputs each
driver consumed in each tick (runtime/record/compare.py). The first divergence (tick, channel,
expected, actual) is reported. With another configuration the replay is open loop (the recorded
sensor data do not answer the new torques): it reports the first divergence, the largest and RMS
torque difference, and the ticks whose safety state changed.
"""

from __future__ import annotations

import gc
import io
import math
import time
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from wmr.drivers.errors import DriverError
from wmr.runtime.config.runtime_config import RuntimeConfig
from wmr.runtime.log import Log
from wmr.runtime.loop.clock import sleep_until_ns
from wmr.runtime.loop.ports import Ports, TickHook, TickObserver
from wmr.runtime.record import format as rf
from wmr.runtime.record.compare import (
    ReplayResult,
    channel_rank,
    compare_streams,
    compare_ticks,
)
from wmr.runtime.record.driver_calls import DRIVER_INTERFACE
from wmr.runtime.record.reader import read_recording
from wmr.runtime.record.recording import Mismatch, Recording, RecordingError
from wmr.runtime.record.replay_clock import ReplayClock, ReplayCommandBox
from wmr.runtime.record.replay_config import replay_config
from wmr.runtime.record.replay_drivers import InterfaceReplay, check_recording_kind
from wmr.runtime.record.replay_transport import ReplayTransportFactory, Segments

if TYPE_CHECKING:
    from wmr.runtime.record.recorder import Recorder


class Replayer:
    """One replay of ``rec`` through a runtime built from ``cfg`` (see the module doc)."""

    def __init__(self, rec: Recording, cfg: RuntimeConfig, *, other_config: bool = False) -> None:
        if not rec.ticks and not rec.gaps:
            raise RecordingError(f"{rec.path}: no tick was recorded (the run did not reach its loop)")
        self.rec = rec
        self.cfg = cfg
        self.other_config = other_config
        self.where = Segments()
        self.mism: list[Mismatch] = []
        self.realtime = False
        self._ticks = rec.ticks
        n = rec.complete_ticks
        if rec.partial:
            # A file cut short lacks the inputs still being batched (batch_ms) when it was cut.
            period_ms = 1000.0 / float(rec.config.get("rate_hz", 500.0))
            n = max(0, n - math.ceil(float(rec.config.get("batch_ms", 20.0)) / period_ms) - 2)
        gap = rec.first_gap_tick()
        self.compare_until = n if gap is None else max(0, min(n, gap))
        self._limit_seg = rf.seg_tick(self.compare_until)  # segments compared: those before it
        if rec.gaps and any(g.get("first_phase") == "startup" for g in rec.gaps):
            self._limit_seg = rf.SEG_STARTUP
        self._has_shutdown = bool(rec.ticks) and any(
            seg == rf.seg_after(len(rec.ticks) - 1) for s in rec.streams.values() for seg in s.rx
        )
        self._last = n - 1 if n == len(rec.ticks) else len(rec.ticks) - 1
        self._starts: list[tuple[float, int]] = []
        self._outputs: list[tuple[float, float, str]] = []
        self._dtau2 = 0.0
        self._dtau_n = 0
        self._dtau_max = 0.0
        self.state_changes: list[tuple[int, str, str]] = []
        self._t_loop0 = 0.0
        self._t_loop1 = 0.0
        self._wall0_ns = 0
        self._first_ns = rec.ticks[0].t_ns if rec.ticks else 0
        self._runtime: Any = None
        self._streak = 0  # the recorded overrun streak of the tick being replayed
        self.clock = ReplayClock(rec.clock_startup, self._first_ns, rec.config)
        self.kind = check_recording_kind(rec)  # transport, or the driver interface (fake drivers)

    # hook and observer -----------------------------------------------------------------

    def _on_start(self, runtime: Any, now_s: float) -> None:
        st = runtime.stats
        k = st.ticks
        self.where.seg = 2 * k + 1
        if not k:
            self._t_loop0 = time.perf_counter()
        ticks = self._ticks
        if k >= len(ticks):
            runtime.request_stop("replay: past the end of the recording")
            self._note_mismatch(
                2 * k + 1, "/ticks", "no tick (the recording ends)", "the loop ran another tick"
            )
            return
        t = ticks[k]
        self._streak = t.overrun_streak
        self._starts.append((now_s, st.missed_ticks))
        if self.realtime:
            sleep_until_ns(self._wall0_ns + (t.t_ns - self._first_ns))

    def _recorded_overrun_streak(self, tick: int) -> int:
        """What the safety stage saw on this tick: a replay has no overruns of its own (Ports)."""
        return self._streak

    def _on_end(self, tick: int, now_s: float, tau_r: float, tau_l: float, state: str) -> None:
        self.where.seg = 2 * tick + 2
        self._outputs.append((tau_r, tau_l, state))
        nxt = tick + 1
        if nxt < len(self._ticks):
            self.clock.advance(self._ticks[nxt])
        if tick >= self._last:
            self._t_loop1 = time.perf_counter()
            self._runtime.request_stop("replay: end of the recording")
            self.where.ended = not self._has_shutdown

    def _compare_ticks(self) -> None:
        """Each replayed tick against the recorded one (runtime/record/compare.py)."""
        self._dtau2, self._dtau_n, self._dtau_max = compare_ticks(
            self._ticks,
            self._starts,
            self._outputs,
            self.compare_until,
            self._note_mismatch,
            self.state_changes,
        )

    def _note_mismatch(self, seg: int, channel: str, expected: str, actual: str) -> None:
        self.mism.append(Mismatch(seg, channel, expected, actual))

    # running -----------------------------------------------------------------------------

    def run(
        self,
        *,
        realtime: bool = False,
        tick_hooks: Sequence[TickHook] = (),
        tick_observers: Sequence[TickObserver] = (),
        record: Recorder | None = None,
    ) -> ReplayResult:
        """Replay once. ``tick_hooks`` and ``tick_observers`` run after the replay's own (to watch it);
        ``record``: the replay is itself recorded (the recorder's ports wrap the replay's)."""
        from wmr.runtime.loop.runtime import Runtime, StartupError
        from wmr.runtime.loop.sdnotify import SdNotifier
        from wmr.runtime.ports import robot_ports

        rec = self.rec
        self.realtime = realtime
        if not rec.ticks or self._limit_seg == rf.SEG_STARTUP:
            return self._nothing_comparable()
        self.clock = ReplayClock(rec.clock_startup, rec.ticks[0].t_ns, rec.config)
        factory = ReplayTransportFactory(rec, self.where, self.mism)
        logs = io.StringIO()
        # A recording at the driver interface (fake drivers): its devices serve the recorded calls.
        interface = InterfaceReplay(rec, self.where) if self.kind == DRIVER_INTERFACE else None
        build: Any = partial(robot_ports, self.cfg) if record is None else record.ports
        if interface is None:
            build = partial(build, transports=factory)
        elif record is None:
            build = partial(Ports, interface.devices)
        else:  # recorded again (benchmarks): the recorder wraps the replay's drivers
            build = partial(build, make_devices=interface.devices)
        ports = build(
            notifier=SdNotifier(None),
            clock=self.clock,
            sleep_until=self.clock.sleep_until,
            commands=ReplayCommandBox(rec.commands, self.where),
            tick_hooks=[self._on_start, *tick_hooks],
            tick_observers=[self._on_end, *tick_observers],
            overrun_streak=self._recorded_overrun_streak,
            log=Log(logs),  # the replayed runtime's lines are kept, not mixed into ours
        )
        rt = Runtime(self.cfg, ports, record_metrics=False)
        self._runtime = rt
        ended = ""
        gc.freeze()  # the recording's objects: out of the collector's sight (the runtime collects at start)
        t0 = time.perf_counter()
        self._wall0_ns = time.monotonic_ns()
        try:
            summary = rt.run(None)
            ended = summary.reason
        except (StartupError, DriverError) as exc:
            ended = f"{type(exc).__name__}: {exc}"
        finally:
            gc.unfreeze()
        wall = time.perf_counter() - t0
        self._replayed = len(self._outputs)
        self._compare_ticks()
        if not self._t_loop1:
            self._t_loop1 = time.perf_counter()
        for c in factory.cursors:
            c.finish()
        self._compare_streams(factory)
        if interface is not None:
            interface.compare(self._limit_seg, self._note_mismatch)
        recorded_end = (rec.summary or {}).get("reason", "") if rec.summary else ""
        notes = self._notes(ended, recorded_end)
        first = min(self.mism, key=lambda m: (m.seg, channel_rank(m.channel))) if self.mism else None
        counts: dict[str, int] = {}
        for m in self.mism:
            counts[m.channel] = counts.get(m.channel, 0) + 1
        compared = min(self.compare_until, self._replayed)
        rms = math.sqrt(self._dtau2 / self._dtau_n) if self._dtau_n else 0.0
        loop_wall = max(self._t_loop1 - self._t_loop0, 1e-9) if self._t_loop0 else wall
        recorded_s = (
            (rec.ticks[min(compared, len(rec.ticks)) - 1].t_ns - rec.ticks[0].t_ns) / 1e9
            + 1.0 / self.cfg.loop.rate_hz
            if compared
            else 0.0
        )
        return ReplayResult(
            rec.path,
            len(rec.ticks),
            self._replayed,
            compared,
            not self.mism and compared > 0,  # comparing nothing is not a pass
            first,
            counts,
            wall,
            loop_wall,
            recorded_s,
            self._dtau_max,
            rms,
            self.state_changes,
            self.state_changes[0] if self.state_changes else None,
            notes,
            ended,
            [line for line in logs.getvalue().splitlines() if line],
            self.other_config,
            self.kind,
        )

    def _nothing_comparable(self) -> ReplayResult:
        rec = self.rec
        first = Mismatch(
            rf.SEG_STARTUP,
            "/recorder/gap",
            "recorded inputs",
            "lost before tick 0: no tick could be compared",
        )
        notes = [f"the recording has {len(rec.gaps)} gap(s); the first lost inputs of the start-up"]
        return ReplayResult(
            rec.path, len(rec.ticks), 0, 0, False, first, {"/recorder/gap": 1}, 0.0, 0.0, 0.0, 0.0, 0.0, [], None,
            notes, "not replayed", [], self.other_config,
        )  # fmt: skip

    def _notes(self, ended: str, recorded_end: str) -> list[str]:
        rec = self.rec
        notes: list[str] = []
        if rec.partial:
            notes.append(f"partial recording: {rec.partial}")
        if rec.gaps:
            g = rec.gaps[0]
            dropped = sum(int(x.get("dropped", 0)) for x in rec.gaps)
            notes.append(
                f"the recording has {len(rec.gaps)} gap(s) ({dropped} inputs lost, the first from "
                f"{g.get('first_phase')} {g.get('first_tick')}): compared up to tick {self.compare_until - 1} only"
            )
        if rec.complete_ticks < len(rec.ticks):
            notes.append(
                f"the recorded run ended inside tick {rec.ticks[-1].tick} ({recorded_end or 'no summary'})"
            )
        if self._replayed < rec.complete_ticks:
            self._note_mismatch(
                rf.seg_tick(self._replayed),
                "/ticks",
                f"{rec.complete_ticks} ticks",
                f"the replay stopped after {self._replayed} ticks ({ended})",
            )
        return notes

    def _compare_streams(self, factory: ReplayTransportFactory) -> None:
        compare_streams(factory.cursors, self._limit_seg, self._note_mismatch)


def replay_file(
    path: str | Path, *, other: Path | None = None, realtime: bool = False, partial: bool = False
) -> ReplayResult:
    rec = read_recording(path, partial=partial)
    cfg = replay_config(rec, other)
    return Replayer(rec, cfg, other_config=other is not None).run(realtime=realtime)
