"""What ``wmr run --record`` adds to a tick: the loop with and without the recorder, at 500 Hz in real time.

Usage: ``python -m bench.recording [--seconds S] [--pairs N] [--emulated | --fake] [--json]``

What is measured:

1. A recording of the emulated robot (``--seconds`` of motion, default 8, recorded first) replayed
   at its own pace (``wmr replay --realtime``: each tick starts at its recorded time, on the
   monotonic clock): the real CiA 402, StarGazer, WitMotion and sensor-board drivers decode the
   recorded inputs and the whole stack runs, with outputs identical to the recording, so both arms
   do exactly the same work, at 500 Hz, with no emulator threads in the process. Arm A replays;
   arm B replays and records (``Recorder`` on top of the replay's transports: the wrappers on every
   bus and port, the tick hook and observer, the clock and sleep wrappers, and the writer thread
   with its zstd chunks, to a file in a temporary directory; its windows are the loop's real sleeps).
   A and B alternate, ``--pairs`` times (default 3). Timed on the monotonic clock by a tick hook and
   observer of the bench (the runtime's own histograms run on the replay's clock): compute, from the
   end of the pacing sleep to the end of the tick's observers (the recorder's hook and observer
   included), and wake latency (how late the pacing sleep returned). The figure is B's tick p99
   minus A's, per pair, and its median over the pairs (and the same for the mean).
2. The loop-side cost of one recorded call, timed alone: ``RecordingCanBus.recv`` over a bus that
   returns a frame at once, against that bus alone (200 000 calls each, garbage collector off); the
   same for ``send``, the loop clock and the drivers' clock (``RecordingTransportFactory.monotonic``,
   called in the drivers' blocking phases only, so not in the per-tick estimate).
3. With ``--emulated``, an A/B on the emulated robot itself, ``wmr run`` as it is (emulator threads
   in the process advance the plant and share the GIL: much noisier), from the runtime's histograms.
4. With ``--fake``, instead: recording at the driver interface (issue 14), the default configuration
   (fake drivers fed from the simulated plant, telemetry off) run by ``wmr run`` in real time at
   500 Hz, arm A as it is, arm B with ``--record`` (every driver wrapped: runtime/record/
   record_drivers.py), alternated ``--pairs`` times, from the runtime's histograms (the plant's
   integration is timed apart, so the tick compute is the stack's); and the loop-side cost of one
   wrapped interface call timed alone (a read that returns the same sample, one that returns a new
   one, a call such as ``command``, a ``poll``: 200 000 each, against the bare driver), with the
   calls per tick of the recorded runs for an estimate per tick.

Target: the recorder adds at most 50 us to the tick's p99 (median over the pairs), and drops
nothing. Output (bench/common.py): a table on stdout, or with ``--json`` one JSON object on stdout
and the verdict on stderr. Exit 0 when the target is met, else 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import can
from wmr.drivers.transport import REAL_DEVICES
from wmr.runtime.config.runtime_config import RuntimeConfig
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.loop.sdnotify import SdNotifier
from wmr.runtime.record.reader import read_recording
from wmr.runtime.record.record_transport import RecordingCanBus
from wmr.runtime.record.recorder import Recorder
from wmr.runtime.record.recording import Recording
from wmr.runtime.record.replay import Replayer
from wmr.runtime.record.replay_config import replay_config

from bench.common import emit_json, json_header, print_table, verdict
from bench.replay import record_emulated

TARGET_ADDED_P99_US = 50.0


def _loop_figures(rt: Runtime, rec: Recorder | None) -> dict[str, Any]:
    st = rt.stats
    out: dict[str, Any] = {
        "ticks": st.ticks,
        "tick": st.tick.summary(),
        "wake": st.wake.summary(),
        "overruns": st.overruns,
        "missed_ticks": st.missed_ticks,
    }
    if rec is not None:
        s = rec.close()
        out["recording"] = {"messages": s.messages, "bytes": s.bytes, "dropped": s.dropped, "error": s.error}
    return out


class _PacedRecorder(Recorder):
    """A recorder on a paced replay: the loop's deadlines are the recording's, on the replay's clock;
    the writer's windows need them on the monotonic clock (when the loop really sleeps)."""

    to_real: Callable[[int], int] = staticmethod(lambda d: d)

    def sleep_until(self, deadline_ns: int) -> None:
        self._slept = deadline_ns
        self.writer.sleep_deadline = self.to_real(deadline_ns)
        self.writer.kick.set()
        self._inner_sleep(deadline_ns)


def run_paced(rec: Recording, cfg: RuntimeConfig, out: Path | None) -> dict[str, Any]:
    """The recording replayed at its own pace (``wmr replay --realtime``), recorded to ``out`` if given.

    The loop runs the real drivers' decoding and the whole stack on the recorded inputs and ticks,
    with identical outputs, so both arms do the same work; the pacing sleep is in the replay's tick
    hook. Timed here on the monotonic clock (the runtime's own histograms run on the replay's clock):
    compute from the end of the pacing sleep to the end of the tick's observers, and wake latency
    (how late the pacing sleep returned)."""
    rp = Replayer(rec, cfg)
    compute = TickHistogram()
    wake = TickHistogram()
    marks = {"t": 0}

    def start(runtime: Runtime, now_s: float) -> None:  # after the replay's hook (it paces)
        t = time.monotonic_ns()
        k = runtime.stats.ticks
        if k < len(rec.ticks):
            target = rp._wall0_ns + (rec.ticks[k].t_ns - rp._first_ns)
            wake.record(max(0, t - target))
        marks["t"] = t

    def end(tick: int, now_s: float, tau_r: float, tau_l: float, state: str) -> None:
        compute.record(time.monotonic_ns() - marks["t"])

    recorder = None
    if out is not None:
        recorder = _PacedRecorder(out, cfg)
        recorder.to_real = lambda d: rp._wall0_ns + (d - rp._first_ns)
    # The recorder's own tick observer runs after ``end`` (one tuple appended); its transports, where
    # its cost is, run inside the tick and are timed.
    result = rp.run(realtime=True, tick_hooks=[start], tick_observers=[end], record=recorder)
    out_d: dict[str, Any] = {
        "ticks": result.ticks_replayed,
        "identical": result.identical,
        "tick": compute.summary(),
        "wake": wake.summary(),
        "overruns": sum(1 for v in compute.values if v > 2_000_000),
        "missed_ticks": 0,
    }
    if recorder is not None:
        s = recorder.close()
        out_d["recording"] = {
            "messages": s.messages,
            "bytes": s.bytes,
            "dropped": s.dropped,
            "error": s.error,
        }
    return out_d


class TickHistogram:
    """Per-tick durations (ns) and their percentiles (us)."""

    def __init__(self) -> None:
        self.values: list[int] = []

    def record(self, ns: int) -> None:
        self.values.append(ns)

    def summary(self) -> dict[str, float]:
        v = sorted(self.values)
        if not v:
            return {}

        def pct(q: float) -> float:
            return round(v[min(len(v) - 1, int(q / 100.0 * len(v)))] / 1000.0, 1)

        return {
            "count": len(v),
            "p50_us": pct(50),
            "p99_us": pct(99),
            "p99_9_us": pct(99.9),
            "max_us": round(v[-1] / 1000.0, 1),
            "mean_us": round(sum(v) / len(v) / 1000.0, 2),
        }


def run_emulated(seconds: float, out: Path | None) -> dict[str, Any]:
    from wmr.runtime.config.runtime_config import emulated_devices, load_config
    from wmr.runtime.telemetry.config import TelemetryConfig

    cfg = load_config()
    assert cfg.sim is not None
    return run_live(dataclasses.replace(emulated_devices(cfg), telemetry=TelemetryConfig()), seconds, out)


def run_live(cfg: RuntimeConfig, seconds: float, out: Path | None) -> dict[str, Any]:
    """``wmr run`` of ``cfg`` for ``seconds`` of motion, recorded to ``out`` if given."""
    from wmr.runtime.ports import robot_ports
    from wmr.runtime.record.recorder import start_recording

    recorder = start_recording(out, cfg) if out is not None else None
    quiet = SdNotifier(None)
    ports = recorder.ports(notifier=quiet) if recorder is not None else robot_ports(cfg, notifier=quiet)
    rt = Runtime(cfg, ports)
    rt.run(seconds)
    return _loop_figures(rt, recorder)


class _Instant(can.BusABC):
    def __init__(self) -> None:
        super().__init__(channel="instant")
        self.msg = can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=False)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.msg

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        return None


def per_call_cost(tmp: Path, n: int = 200_000) -> dict[str, float]:
    """ns added per call by the recorder's loop-side code (the writer held off), and per tick."""
    from wmr.runtime.config.runtime_config import load_config

    cfg = load_config()
    inner = _Instant()
    rec = Recorder(tmp / "calls.mcap", cfg, buffer_items=8 * n + 10, realtime=True)
    rec.writer.paused = True  # the writer stays off while timing: the loop side alone
    wrapped = RecordingCanBus(inner, rec, rec.new_stream("can", "bench", {}))
    rt = Runtime(cfg, rec.ports(notifier=SdNotifier(None)))

    def timed(fn: Callable[[], object]) -> float:
        t0 = time.perf_counter_ns()
        for _ in range(n):
            fn()
        return (time.perf_counter_ns() - t0) / n

    msg = inner.msg
    gc.disable()
    try:
        bare_recv = timed(lambda: inner.recv(0.0))
        rec_recv = timed(lambda: wrapped.recv(0.0))
        bare_send = timed(lambda: inner.send(msg, 0.0))
        rec_send = timed(lambda: wrapped.send(msg, 0.0))
        bare_clock = timed(time.monotonic_ns)
        rec_clock = timed(rec.clock)
        bare_dclock = timed(REAL_DEVICES.monotonic)
        rec_dclock = timed(rec.factory.monotonic)  # the drivers' clock (blocking phases only)

        def hook_and_observer() -> None:
            rec.on_tick_start(rt, 0.0)
            rec.on_tick(0, 0.0, 1.0, 1.0, "RUN")

        hooks = timed(hook_and_observer)
    finally:
        gc.enable()
    rec.q.clear()
    rec.writer.paused = False
    rec.close()
    wrapped.shutdown()
    out = {
        "recv_bare_ns": bare_recv,
        "recv_added_ns": rec_recv - bare_recv,
        "send_added_ns": rec_send - bare_send,
        "clock_added_ns": rec_clock - bare_clock,
        "driver_clock_added_ns": rec_dclock - bare_dclock,
        "hook_and_observer_ns": hooks,
    }
    # Calls per tick of the emulated robot at 500 Hz: ~14.5 recv (12.5 frames, one empty per bus),
    # ~3.4 send, ~3 serial calls (read / in_waiting), 10 clock reads, one hook and one observer.
    per_tick = 14.5 * out["recv_added_ns"] + 6.4 * out["send_added_ns"] + 10 * out["clock_added_ns"] + hooks
    out["estimated_per_tick_us"] = per_tick / 1000.0
    return out


class _StubDrives:
    """A wheel-drive stub whose every call is free: what is timed is the wrapper's own cost."""

    name = "stub"

    def __init__(self, fresh: bool) -> None:
        from wmr.drivers.interfaces import DriverHealth, WheelState

        self.health = DriverHealth()
        self.samples = [WheelState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), WheelState(1.0, 0, 0, 0, 0, 0, 0)]
        self.i = 0
        self.step = 1 if fresh else 0  # fresh: another sample at every call
        self.fault = ""

    def latest(self) -> Any:
        self.i ^= self.step
        return self.samples[self.i]

    def command(self, tau_r_nm: float, tau_l_nm: float) -> None:
        return None

    def poll(self, now_s: float) -> None:
        return None


def fake_per_call_cost(tmp: Path, n: int = 200_000) -> dict[str, float]:
    """ns added per interface call by the recording wrappers (runtime/record/record_drivers.py), the
    writer held off: a read returning the sample it returned before (a counter and an identity test),
    a read returning a new one (and a tuple queued), a call (queued with its arguments), a poll."""
    from wmr.runtime.config.runtime_config import load_config
    from wmr.runtime.record.record_drivers import RecordedWheelDrives

    rec = Recorder(tmp / "fake-calls.mcap", load_config(), buffer_items=8 * n + 10, realtime=True)
    rec.writer.paused = True
    stub, fresh = _StubDrives(False), _StubDrives(True)
    wrapped, wrapped_fresh = (
        RecordedWheelDrives(stub, rec, "drives"),
        RecordedWheelDrives(fresh, rec, "drives"),
    )

    def timed(fn: Callable[[], object]) -> float:
        t0 = time.perf_counter_ns()
        for _ in range(n):
            fn()
        return (time.perf_counter_ns() - t0) / n

    gc.disable()
    try:
        bare_same = timed(stub.latest)
        rec_same = timed(wrapped.latest)
        bare_fresh = timed(fresh.latest)
        rec_fresh = timed(wrapped_fresh.latest)
        bare_attr = timed(lambda: stub.fault)
        rec_attr = timed(lambda: wrapped.fault)
        bare_cmd = timed(lambda: stub.command(1.0, -1.0))
        rec_cmd = timed(lambda: wrapped.command(1.0, -1.0))
        bare_poll = timed(lambda: stub.poll(0.0))
        rec_poll = timed(lambda: wrapped.poll(0.0))
    finally:
        gc.enable()
    rec.q.clear()
    rec.writer.paused = False
    rec.close()
    return {
        "read_same_added_ns": rec_same - bare_same,
        "read_new_added_ns": rec_fresh - bare_fresh,
        "property_same_added_ns": rec_attr - bare_attr,
        "call_added_ns": rec_cmd - bare_cmd,
        "poll_added_ns": rec_poll - bare_poll,
    }


def fake_calls_per_tick(path: Path) -> dict[str, float]:
    """From a recording on fake drivers: interface calls per tick (reads, the new samples among them,
    calls, polls), from its summary's counters and its recorded reads."""
    from wmr.runtime.record.driver_calls import CALL_NAMES

    rec = read_recording(path)
    ticks = max(len(rec.ticks), 1)
    assert rec.summary is not None
    counts: dict[str, dict[str, int]] = rec.summary["driver_calls"]
    read_names = {CALL_NAMES[c] for c in range(8)}
    reads = sum(v for c in counts.values() for k, v in c.items() if k in read_names)
    polls = sum(c.get("poll", 0) for c in counts.values())
    calls = sum(v for c in counts.values() for k, v in c.items() if k not in read_names and k != "poll")
    new = sum(len(r) for d in rec.driver_calls.values() for r in d.reads.values())
    return {"reads": reads / ticks, "new_reads": new / ticks, "calls": calls / ticks, "polls": polls / ticks}


def main_fake(args: argparse.Namespace) -> int:
    """``--fake``: recording at the driver interface (the default configuration's fake drivers).

    Paced (the target, as for the raw recording): a recording of the fake robot replayed at its own
    pace, arm B recorded again (the recorder wraps the replay's drivers, as it wraps the fakes), so
    both arms do the same work without the plant. Live: ``wmr run`` itself with and without
    ``--record`` (the plant in the process: its integration is timed apart, but it shares the CPU)."""
    from wmr.runtime.config.runtime_config import load_config
    from wmr.runtime.telemetry.config import TelemetryConfig

    cfg = dataclasses.replace(load_config(), telemetry=TelemetryConfig())
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        source = tmp / "source.mcap"
        run_live(cfg, args.seconds, source)
        rec = read_recording(source)
        replay_cfg = replay_config(rec)
        paced = []
        for i in range(args.pairs):
            a = run_paced(rec, replay_cfg, None)
            b = run_paced(rec, replay_cfg, tmp / f"p{i}.mcap")
            paced.append({"without": a, "with": b})
        pairs = []
        for i in range(args.pairs):
            a = run_live(cfg, args.seconds, None)
            b = run_live(cfg, args.seconds, tmp / f"f{i}.mcap")
            pairs.append({"without": a, "with": b})
        per_tick = fake_calls_per_tick(source)
        calls = fake_per_call_cost(tmp)
    hooks = per_call_cost_hooks()
    estimate_ns = (
        per_tick["polls"] * calls["poll_added_ns"]
        + (per_tick["reads"] - per_tick["new_reads"]) * calls["read_same_added_ns"]
        + per_tick["new_reads"] * calls["read_new_added_ns"]
        + per_tick["calls"] * calls["call_added_ns"]
        + hooks
    )

    def added(runs: list[dict[str, Any]], key: str) -> list[float]:
        return [float(x["with"]["tick"].get(key, 0)) - float(x["without"]["tick"].get(key, 0)) for x in runs]

    deltas, mean_deltas = added(paced, "p99_us"), added(paced, "mean_us")
    live_deltas, live_mean_deltas = added(pairs, "p99_us"), added(pairs, "mean_us")
    median_delta = sorted(deltas)[len(deltas) // 2]
    dropped = sum(int(x["with"]["recording"]["dropped"]) for x in paced + pairs)
    identical = all(x[arm]["identical"] for x in paced for arm in ("without", "with"))
    met = median_delta <= TARGET_ADDED_P99_US and dropped == 0 and identical
    if args.json:
        emit_json(
            {
                **json_header("recording_fake"),
                "seconds": args.seconds,
                "paced": paced,
                "live": pairs,
                "per_call": calls,
                "calls_per_tick": per_tick,
                "hook_and_observer_ns": hooks,
                "estimated_per_tick_us": estimate_ns / 1000.0,
                "added_tick_p99_us_median": median_delta,
                "added_tick_p99_us": deltas,
                "added_tick_mean_us": mean_deltas,
                "live_added_tick_p99_us": live_deltas,
                "live_added_tick_mean_us": live_mean_deltas,
                "target_met": met,
            }
        )
    else:
        rows = []
        for name, runs in (("paced", paced), ("live", pairs)):
            for i, x in enumerate(runs):
                for arm in ("without", "with"):
                    r = x[arm]
                    rs = r.get("recording", {})
                    t, w = r["tick"], r["wake"]
                    rows.append(
                        [f"{name} {i + 1} {arm}", r["ticks"], t.get("p50_us", 0), t.get("p99_us", 0),
                         t.get("p99_9_us", 0), t.get("mean_us", 0), w.get("p99_us", 0), r["overruns"],
                         r["missed_ticks"], rs.get("bytes", ""), rs.get("dropped", "")]
                    )  # fmt: skip
        print_table(
            ["run", "ticks", "tick p50", "tick p99", "tick p99.9", "tick mean", "wake p99", "overruns", "missed",
             "bytes", "dropped"],
            rows,
        )  # fmt: skip
        print(
            f"per tick: {per_tick['reads']:.1f} reads ({per_tick['new_reads']:.1f} new samples), "
            f"{per_tick['calls']:.1f} calls, {per_tick['polls']:.1f} polls; added per call: read (same) "
            f"+{calls['read_same_added_ns']:.0f} ns, property (same) +{calls['property_same_added_ns']:.0f} ns, "
            f"read (new) +{calls['read_new_added_ns']:.0f} ns, call +{calls['call_added_ns']:.0f} ns, "
            f"poll +{calls['poll_added_ns']:.0f} ns, hook and observer {hooks:.0f} ns; "
            f"about {estimate_ns / 1000.0:.1f} us a tick"
        )
        for name, p99s, means in (("paced", deltas, mean_deltas), ("live", live_deltas, live_mean_deltas)):
            print(
                f"{name}: tick p99 added (with - without), per pair: "
                + ", ".join(f"{d:+.0f} us" for d in p99s)
                + "; tick mean added: "
                + ", ".join(f"{d:+.1f} us" for d in means)
            )
    msg = (
        f"recording at the driver interface adds {median_delta:+.0f} us to the paced tick p99 (median of "
        f"{args.pairs} pairs), {dropped} inputs dropped, replays {'identical' if identical else 'DIVERGED'}"
    )
    return verdict(met, msg, json_mode=args.json)


def per_call_cost_hooks(n: int = 100_000) -> float:
    """ns of the recorder's tick hook and observer (the start and end of every tick), the writer held off."""
    from wmr.runtime.config.runtime_config import load_config

    with tempfile.TemporaryDirectory() as d:
        cfg = load_config()
        rec = Recorder(Path(d) / "hooks.mcap", cfg, buffer_items=4 * n + 10, realtime=True)
        rec.writer.paused = True
        rt = Runtime(cfg, rec.ports(notifier=SdNotifier(None)))
        gc.disable()
        try:
            t0 = time.perf_counter_ns()
            for _ in range(n):
                rec.on_tick_start(rt, 0.0)
                rec.on_tick(0, 0.0, 1.0, 1.0, "RUN")
            ns = (time.perf_counter_ns() - t0) / n
        finally:
            gc.enable()
        rec.q.clear()
        rec.writer.paused = False
        rec.close()
    return ns


def _p99(run: dict[str, Any], key: str) -> float:
    return float(run[key].get("p99_us", 0.0))


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.recording", description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=8.0, help="seconds of motion per run")
    p.add_argument("--pairs", type=int, default=3)
    p.add_argument("--emulated", action="store_true", help="also A/B on the emulated robot itself")
    p.add_argument("--fake", action="store_true", help="instead: recording at the driver interface (fakes)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    if args.fake:
        return main_fake(args)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        source = tmp / "source.mcap"
        record_emulated(source, args.seconds)
        rec = read_recording(source)
        cfg = replay_config(rec)
        pairs = []
        for i in range(args.pairs):
            a = run_paced(rec, cfg, None)
            b = run_paced(rec, cfg, tmp / f"b{i}.mcap")
            pairs.append({"without": a, "with": b})
        emulated = []
        if args.emulated:
            for i in range(args.pairs):
                a = run_emulated(args.seconds, None)
                b = run_emulated(args.seconds, tmp / f"e{i}.mcap")
                emulated.append({"without": a, "with": b})
        calls = per_call_cost(tmp)
    deltas = sorted(_p99(x["with"], "tick") - _p99(x["without"], "tick") for x in pairs)
    median_delta = deltas[len(deltas) // 2]
    mean_deltas = sorted(
        float(x["with"]["tick"].get("mean_us", 0)) - float(x["without"]["tick"].get("mean_us", 0))
        for x in pairs
    )
    dropped = sum(int(x["with"]["recording"]["dropped"]) for x in pairs)
    met = median_delta <= TARGET_ADDED_P99_US and dropped == 0
    if args.json:
        emit_json(
            {
                **json_header("recording"),
                "seconds": args.seconds,
                "fed": pairs,
                "emulated": emulated,
                "per_call": calls,
                "added_tick_p99_us_median": median_delta,
                "added_tick_mean_us": mean_deltas,
                "target_met": met,
            }
        )
    else:
        rows = []
        for name, runs in (("paced", pairs), ("emulated", emulated)):
            for i, x in enumerate(runs):
                for arm in ("without", "with"):
                    r = x[arm]
                    rec_s = r.get("recording", {})
                    rows.append(
                        [
                            f"{name} {i + 1} {arm}",
                            r["ticks"],
                            r["tick"].get("p50_us", 0),
                            r["tick"].get("p99_us", 0),
                            r["tick"].get("p99_9_us", 0),
                            r["tick"].get("mean_us", 0),
                            r["wake"].get("p99_us", 0),
                            r["overruns"],
                            r["missed_ticks"],
                            rec_s.get("bytes", ""),
                            rec_s.get("dropped", ""),
                        ]
                    )
        print_table(
            [
                "run",
                "ticks",
                "tick p50",
                "tick p99",
                "tick p99.9",
                "tick mean",
                "wake p99",
                "overruns",
                "missed",
                "bytes",
                "dropped",
            ],
            rows,
        )
        print(
            f"loop side, added per call: recv +{calls['recv_added_ns']:.0f} ns, send +{calls['send_added_ns']:.0f} ns, "
            f"clock +{calls['clock_added_ns']:.0f} ns, hook and observer {calls['hook_and_observer_ns']:.0f} ns; "
            f"about {calls['estimated_per_tick_us']:.1f} us a tick; drivers' clock (start-up only) "
            f"+{calls['driver_clock_added_ns']:.0f} ns"
        )
        print("tick p99 added (with - without), per pair: " + ", ".join(f"{d:+.0f} us" for d in deltas))
        print("tick mean added (with - without), per pair: " + ", ".join(f"{d:+.1f} us" for d in mean_deltas))
    msg = f"recording adds {median_delta:+.0f} us to the tick p99 (median of {args.pairs} pairs), {dropped} inputs dropped"
    return verdict(met, msg, json_mode=args.json)


if __name__ == "__main__":
    sys.exit(main())
