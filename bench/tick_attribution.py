"""Where the loop's per-stage tail comes from: every tick's stages split into on-CPU time, context
switches, page faults, allocations and garbage collections, with the tick's events (issue 15).

Usage: ``python -m bench.tick_attribution [--seconds S] [--rate HZ] [--top N] [--tracemalloc] [--json]``

What is run: ``Runtime(cfg, robot_ports(cfg))`` in this process on the embedded configs/sim.yaml (fakes
fed by the simulated world, zenoh telemetry on 127.0.0.1), ``loop.rate_hz`` set. The loop's clock port
is wrapped: every read also takes the loop thread's CPU time (``time.thread_time_ns``), its
``getrusage(RUSAGE_THREAD)`` (voluntary and involuntary context switches, minor page faults) and
``sys.getallocatedblocks()``; a tick hook marks where each tick's reads begin, so each stage (read,
estimate, ..., publish, and ``sim``, the world's physics between ticks) gets its wall time, its on-CPU
time, the switches and faults inside it, and the net blocks it allocated. ``gc.callbacks`` times every
collection. A tick observer notes the tick's events: which devices delivered a new sample, whether a
telemetry sample was offered. The wrapper costs a few us a read (the figures are slower than a plain
run's: compare stages with each other, not with tick_compute).

Report: per stage, the wall p50 / p99 / p99.9 / max and, over the ticks at or above the stage's p99
("tail ticks"), the share of their wall time spent off the CPU (wall - on-CPU: preempted by another
task, or blocked, which for a Python thread is mostly waiting for the GIL), the share of tail ticks
with an involuntary / voluntary switch, a page fault, a collection, and each event, beside the same
shares over all ticks. ``--tracemalloc``: the top allocation sites of the loop thread over the run
(lines still holding memory at the end, and the sizes allocated per tick). Exit 0.
"""

from __future__ import annotations

import argparse
import gc
import resource
import sys
import threading
import time
import tracemalloc
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from wmr.runtime.config.runtime_config import load_config
from wmr.runtime.loop.clock import monotonic_ns
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.loop.sdnotify import SdNotifier
from wmr.runtime.ports import robot_ports

from bench.common import emit_json, print_table

STAGES = ("sim", "read", "estimate", "reference", "control", "safety", "write", "publish")
FIELDS = 6  # per clock read: wall, cpu, voluntary switches, involuntary switches, minor faults, blocks


class Probe:
    """The wrapped clock, the tick hook and the tick observer of one attribution run."""

    def __init__(self, capacity: int) -> None:
        self.reads = [0] * (capacity * FIELDS)
        self.n = 0
        self.capacity = capacity
        self.tick_start: list[int] = []
        self.events: list[int] = []  # per tick: a bit per device that delivered, bit 7 telemetry offered
        self.gc: list[tuple[int, int, int]] = []  # (start ns, end ns, generation)
        self._gc_start = 0
        self.loop_thread = 0
        self._counts: list[int] = []
        self.rt: Runtime | None = None

    def clock(self) -> int:
        t = monotonic_ns()
        if threading.get_ident() != self.loop_thread or self.n >= self.capacity:
            return t
        ru = resource.getrusage(resource.RUSAGE_THREAD)
        i = self.n * FIELDS
        r = self.reads
        r[i] = t
        r[i + 1] = time.thread_time_ns()
        r[i + 2] = ru.ru_nvcsw
        r[i + 3] = ru.ru_nivcsw
        r[i + 4] = ru.ru_minflt
        r[i + 5] = sys.getallocatedblocks()
        self.n += 1
        return t

    def hook(self, rt: Runtime, now_s: float) -> None:
        self.tick_start.append(self.n)

    def observe(self, tick: int, now_s: float, tau_r: float, tau_l: float, state: str) -> None:
        rt = self.rt
        assert rt is not None and rt.drivers is not None
        counts = [d.health.messages for d in rt.drivers.all()]
        tel = rt.telemetry
        counts.append(tel.node.states if tel is not None and tel.node is not None else 0)
        bits = 0
        if self._counts:
            for k, (a, b) in enumerate(zip(counts, self._counts, strict=True)):
                if a != b:
                    bits |= 1 << k
        self._counts = counts
        self.events.append(bits)

    def on_gc(self, phase: str, info: dict[str, Any]) -> None:
        if threading.get_ident() != self.loop_thread:
            return
        if phase == "start":
            self._gc_start = monotonic_ns()
        else:
            self.gc.append((self._gc_start, monotonic_ns(), int(info["generation"])))


def _pct(sorted_vals: list[int], q: float) -> float:
    if not sorted_vals:
        return float("nan")
    return sorted_vals[min(len(sorted_vals) - 1, int(len(sorted_vals) * q / 100.0))] / 1000.0


def attribute(probe: Probe, names: list[str]) -> dict[str, Any]:
    """Per stage: wall percentiles, and what the tail ticks (>= the stage's p99) had in common."""
    r = probe.reads
    ticks = []
    for k, p in enumerate(probe.tick_start[:-1]):
        if p < 1 or p + 8 > probe.n or k >= len(probe.events):
            continue
        ticks.append((p, probe.events[k]))
    out: dict[str, Any] = {"ticks": len(ticks), "stages": {}}
    gcs = probe.gc
    for s, stage in enumerate(STAGES):
        rows = []
        for p, ev in ticks:
            a, b = (p - 1 + s) * FIELDS, (p + s) * FIELDS
            wall = r[b] - r[a]
            cpu = r[b + 1] - r[a + 1]
            hit_gc = any(r[a] <= g0 < r[b] for g0, _, _ in gcs)
            rows.append((wall, cpu, r[b + 2] - r[a + 2], r[b + 3] - r[a + 3], r[b + 4] - r[a + 4],
                         r[b + 5] - r[a + 5], hit_gc, ev))  # fmt: skip
        walls = sorted(x[0] for x in rows)
        p99 = walls[int(len(walls) * 0.99)] if walls else 0
        tail = [x for x in rows if x[0] >= p99]

        def share(sel: list[tuple[Any, ...]], f: Any) -> float:
            return round(100.0 * sum(1 for x in sel if f(x)) / len(sel), 1) if sel else float("nan")

        def shares(sel: list[tuple[Any, ...]]) -> dict[str, float]:
            d = {
                "off_cpu_pct_of_wall": round(
                    100.0 * sum(x[0] - x[1] for x in sel) / max(1, sum(x[0] for x in sel)), 1
                ),
                "involuntary_switch": share(sel, lambda x: x[3] > 0),
                "voluntary_switch": share(sel, lambda x: x[2] > 0),
                "page_fault": share(sel, lambda x: x[4] > 0),
                "gc": share(sel, lambda x: x[6]),
                "net_blocks_mean": round(sum(x[5] for x in sel) / len(sel), 1) if sel else float("nan"),
                "cpu_p50_us": _pct(sorted(x[1] for x in sel), 50),
            }
            for k, name in enumerate(names):
                d[f"event {name}"] = share(sel, lambda x, k=k: x[7] >> k & 1)
            return d

        out["stages"][stage] = {
            "p50_us": _pct(walls, 50), "p99_us": _pct(walls, 99), "p99_9_us": _pct(walls, 99.9),
            "max_us": _pct(walls, 100), "tail": shares(tail), "all": shares(rows),
        }  # fmt: skip
    out["gc"] = {"collections": len(gcs), "max_us": max(((e - s) / 1000 for s, e, _ in gcs), default=0.0),
                 "generations": sorted({g for _, _, g in gcs})}  # fmt: skip
    return out


def run(seconds: float, rate_hz: float, trace: bool, top: int) -> dict[str, Any]:
    cfg = load_config()
    cfg = replace(cfg, loop=replace(cfg.loop, rate_hz=rate_hz))
    probe = Probe(int(seconds * rate_hz * 12) + 10_000)
    probe.loop_thread = threading.get_ident()
    ports = robot_ports(cfg, notifier=SdNotifier(None), clock=probe.clock, tick_hooks=[probe.hook],
                        tick_observers=[probe.observe])  # fmt: skip
    rt = Runtime(cfg, ports)
    probe.rt = rt
    gc.callbacks.append(probe.on_gc)
    if trace:
        tracemalloc.start(8)
    try:
        summary = rt.run(seconds)
    finally:
        gc.callbacks.remove(probe.on_gc)
    sites: list[dict[str, Any]] = []
    if trace:
        snap = tracemalloc.take_snapshot()
        tracemalloc.stop()
        for st in snap.statistics("lineno")[:top]:
            fr = st.traceback[0]
            sites.append(
                {"site": f"{fr.filename}:{fr.lineno}", "kib": round(st.size / 1024, 1), "blocks": st.count}
            )
    assert rt.drivers is not None
    names = [d.name for d in rt.drivers.all()] + ["telemetry"]
    res = attribute(probe, names)
    res.update({"rate_hz": rate_hz, "seconds": seconds, "overruns": summary.stats.overruns,
                "missed_ticks": summary.stats.missed_ticks, "alloc_sites": sites,
                "threads": sorted(t.name for t in threading.enumerate())})  # fmt: skip
    return res


def print_report(res: dict[str, Any]) -> None:
    print(f"{res['rate_hz']:g} Hz, {res['seconds']:g} s, {res['ticks']} ticks, overruns {res['overruns']}, "
          f"missed {res['missed_ticks']}; gc: {res['gc']}; threads: {', '.join(res['threads'])}")  # fmt: skip
    keys = list(next(iter(res["stages"].values()))["tail"])
    rows = []
    for stage, s in res["stages"].items():
        rows.append((f"{stage} p50/p99/p99.9/max", f"{s['p50_us']:.0f}/{s['p99_us']:.0f}/{s['p99_9_us']:.0f}/{s['max_us']:.0f}",
                     *(f"{s['tail'][k]} ({s['all'][k]})" for k in keys)))  # fmt: skip
    print_table(["stage (us)", "wall", *keys], rows)
    print("(tail ticks: at or above the stage's p99; in brackets: over all ticks)")
    for site in res["alloc_sites"]:
        print(f"  {site['kib']:8.1f} KiB {site['blocks']:7d} blocks  {site['site']}")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.tick_attribution", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--top", type=int, default=15)
    ap.add_argument("--tracemalloc", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    res = run(args.seconds, args.rate, args.tracemalloc, args.top)
    if args.json:
        emit_json(res)
    else:
        print_report(res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
