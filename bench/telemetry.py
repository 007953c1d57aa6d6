"""Telemetry costs on loopback: offer_state (serialise + put), one-way latency at 1 kHz, and what it adds to a tick.

Usage: ``python -m bench.telemetry [--samples N] [--rate HZ] [--json]``

What is measured, with real zenoh sessions on 127.0.0.1 (multicast scouting and gossip off):

1. ``TelemetryNode.offer_state`` (json.dumps of a full state sample with the six drivers' health
   counters, then ``Publisher.put`` with congestion control DROP, express) over ``--samples`` calls
   (default 10 000) paced at ``--rate`` Hz (default 1000) on a monotonic schedule, each call timed with
   ``time.perf_counter_ns``, the garbage collector off as on the runtime's hot path. Three runs:
   no subscriber anywhere (zenoh has nowhere to send); a subscriber in a child process, connected
   over TCP loopback (the robot's real case: the viewer is elsewhere); a subscriber in this process.
2. One-way latency in the second and third runs: the sample carries ``time.monotonic_ns()`` taken
   right before ``offer_state``; the subscriber's callback reads the same clock on reception
   (CLOCK_MONOTONIC is system-wide, so a child process can compare it too). In the third run the
   callback shares this process's GIL with the publishing thread, which is part of what is measured.
   Delivery is the fraction of samples received, in the same two runs.
3. What telemetry adds to a tick (from the second run): ``state_sample`` + ``offer_state`` on a tick
   that offers a sample, and that cost spread over the ticks between samples at the default 50 Hz
   telemetry rate (every 10th tick at a 500 Hz loop, every 20th at 1 kHz).

Targets: offer_state with the subscriber process p50 <= 100 us and p99 <= 400 us; one-way latency
(subscriber process) p99 <= 2 ms; delivery >= 99.9 % in both runs. Output (bench/common.py): a table on stdout, or with
``--json`` one JSON object on stdout and the verdict on stderr. Exit 0 when every target is met, else 1.
"""

from __future__ import annotations

import argparse
import gc
import json
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from typing import Any

from wmr.drivers.interfaces import DriverHealth
from wmr.drivers.registry import KINDS
from wmr.runtime.loop.commands import CommandBox
from wmr.runtime.telemetry.config import TelemetryConfig, client_config
from wmr.runtime.telemetry.publisher import TelemetryNode
from wmr.runtime.telemetry.schema import state_sample

# The helpers every benchmark shares: an import list, not logic.
from bench.common import (
    TimingStats,
    emit_json,
    environment,
    environment_line,
    print_table,
    timing_stats,
    verdict,
)

TARGET_OFFER_P50_US = 100.0
TARGET_OFFER_P99_US = 400.0
TARGET_LATENCY_P99_US = 2000.0
TARGET_DELIVERY = 0.999
HEALTH = {k: DriverHealth(messages=1000) for k in KINDS}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _sample(tick: int, mono_ns: int) -> dict[str, Any]:
    t = tick / 1000.0
    return state_sample(
        robot="bench", t_s=t, tick=tick, x=0.5 * t, y=0.25, yaw=0.1, x_d=0.5 * t + 0.01, y_d=0.26,
        phi_d=0.11, v_d=0.5, w_d=0.0, x_e=0.01, y_e=0.01, phi_e=0.01, v=0.49, w=0.001, v_c=0.51, w_c=0.0,
        tau_cmd_r=2.1, tau_cmd_l=2.0, tau_r=2.1, tau_l=2.0, d_v=-0.3, d_w=0.05, mu_v=1.6, mu_w=1.5,
        safety="ok", reasons=(), wake_p99_us=250.0, compute_p99_us=180.0, overruns=3, missed_ticks=1,
        drivers=HEALTH, mono_ns=mono_ns,
    )  # fmt: skip


_CHILD = """
import json, sys, time, zenoh
from wmr.runtime.telemetry.config import client_config
s = zenoh.open(client_config((sys.argv[1],)))
arrivals = []
def on(sample):  # CLOCK_MONOTONIC is system-wide: comparable with the publisher's
    arrivals.append((time.monotonic_ns(), sample.payload.to_bytes()))
sub = s.declare_subscriber("wmr/bench/telemetry/state", on)
print("ready", flush=True)
sys.stdin.read()
time.sleep(0.5)
sub.undeclare()
s.close()
print(json.dumps([t - json.loads(b)["mono_ns"] for t, b in arrivals]), flush=True)
"""


def _run(samples: int, rate_hz: float, subscriber: str) -> dict[str, Any]:
    """subscriber: "none", "process" (a client in a child process) or "in-process" (in this process)."""
    import zenoh

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    node = TelemetryNode(TelemetryConfig(enabled=True, listen=(endpoint,)), "bench", CommandBox(), lambda: {})
    latencies: list[int] = []

    arrivals: list[tuple[int, bytes]] = []

    def on_sample(s: zenoh.Sample) -> None:  # as little as possible under the GIL: parse afterwards
        arrivals.append((time.monotonic_ns(), s.payload.to_bytes()))

    session = None
    sub = None
    child: subprocess.Popen[str] | None = None
    received = 0
    node.open()
    try:
        if subscriber == "in-process":
            session = zenoh.open(client_config((endpoint,)))
            sub = session.declare_subscriber("wmr/bench/telemetry/state", on_sample)
            time.sleep(0.5)
        elif subscriber == "process":
            child = subprocess.Popen(
                [sys.executable, "-c", _CHILD, endpoint],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                text=True,
            )
            assert child.stdout is not None and child.stdin is not None
            if child.stdout.readline().strip() != "ready":
                raise RuntimeError("the subscriber process did not start")
            time.sleep(0.5)
        offer: list[int] = []
        build: list[int] = []
        period = 1.0 / rate_hz
        gc.collect()
        gc.disable()  # as on the runtime's hot path (gc frozen, collected at safe points)
        start = time.monotonic()
        for i in range(samples):
            delay = start + i * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            t0 = time.perf_counter_ns()
            s = _sample(i, time.monotonic_ns())
            t1 = time.perf_counter_ns()
            node.offer_state(s)
            t2 = time.perf_counter_ns()
            build.append(t1 - t0)
            offer.append(t2 - t1)
        gc.enable()
        wall = time.monotonic() - start
        if subscriber == "in-process":
            end = time.monotonic() + 2.0
            while time.monotonic() < end and len(arrivals) < samples:
                time.sleep(0.01)
            received = len(arrivals)
            latencies = [t - json.loads(b)["mono_ns"] for t, b in arrivals]
        elif child is not None:
            out_text, _ = child.communicate("", timeout=20.0)
            latencies = json.loads(out_text.splitlines()[-1])
            received = len(latencies)
            child = None
    finally:
        gc.enable()
        if child is not None:
            child.kill()
            child.wait(timeout=5.0)
        if sub is not None:
            sub.undeclare()  # type: ignore[no-untyped-call]
        if session is not None:
            session.close()  # type: ignore[no-untyped-call]
        node.close()
    out: dict[str, Any] = {
        "subscriber": subscriber,
        "samples": samples,
        "rate_hz": rate_hz,
        "wall_s": round(wall, 3),
        "offer_state": timing_stats(offer),
        "offer_state_max_us": max(offer) / 1e3,
        "state_sample": timing_stats(build),
        "drops": node.drops,
    }
    if subscriber != "none":
        out["received"] = received
        out["delivery"] = received / samples
    if subscriber != "none":
        out["latency"] = timing_stats(latencies) if latencies else None
        out["latency_max_us"] = max(latencies) / 1e3 if latencies else None
    return out


def _per_tick(build: TimingStats, offer: TimingStats) -> list[dict[str, Any]]:
    per_sample_mean = build["mean_us"] + offer["mean_us"]
    rows = []
    for loop_hz in (500.0, 1000.0):
        every = TelemetryConfig().every(loop_hz)
        rows.append(
            {
                "loop_hz": loop_hz,
                "telemetry_hz": 50.0,
                "every_ticks": every,
                "on_a_sample_tick_p50_us": build["median_us"] + offer["median_us"],
                "on_a_sample_tick_p99_us": build["p99_us"] + offer["p99_us"],
                "mean_per_tick_us": per_sample_mean / every,
            }
        )
    return rows


def run_all(samples: int, rate_hz: float) -> dict[str, Any]:
    quiet = _run(samples, rate_hz, "none")
    remote = _run(samples, rate_hz, "process")
    local = _run(samples, rate_hz, "in-process")
    o, lat = remote["offer_state"], remote["latency"]
    met = (
        o["median_us"] <= TARGET_OFFER_P50_US
        and o["p99_us"] <= TARGET_OFFER_P99_US
        and lat is not None
        and lat["p99_us"] <= TARGET_LATENCY_P99_US
        and remote["delivery"] >= TARGET_DELIVERY
        and local["delivery"] >= TARGET_DELIVERY
    )
    return {
        "runs": [quiet, remote, local],
        "per_tick": _per_tick(remote["state_sample"], o),
        "targets": {
            "offer_state_p50_us_max": TARGET_OFFER_P50_US,
            "offer_state_p99_us_max": TARGET_OFFER_P99_US,
            "latency_p99_us_max": TARGET_LATENCY_P99_US,
            "delivery_min": TARGET_DELIVERY,
        },
        "target_met": bool(met),
        **environment(),
        "date_utc": datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S"),
    }


def _print_report(res: dict[str, Any]) -> None:
    rows: list[tuple[object, ...]] = []
    tags = {"none": "no subscriber", "process": "subscriber process", "in-process": "subscriber in-process"}
    for r in res["runs"]:
        tag = tags[r["subscriber"]]
        for name in ("state_sample", "offer_state"):
            s = r[name]
            mx = r["offer_state_max_us"] if name == "offer_state" else ""
            rows.append((f"{name} ({tag})", s["median_us"], s["p90_us"], s["p99_us"], mx, s["mean_us"]))
        if r.get("latency"):
            s = r["latency"]
            rows.append(
                (
                    f"one-way latency ({tag})",
                    s["median_us"],
                    s["p90_us"],
                    s["p99_us"],
                    r["latency_max_us"],
                    s["mean_us"],
                )
            )
    _q, remote, local = res["runs"]
    print(
        f"{remote['samples']} samples per run at {remote['rate_hz']:g} Hz on 127.0.0.1; delivery "
        f"{remote['delivery'] * 100:.2f} % (subscriber process), {local['delivery'] * 100:.2f} % (in-process)"
    )
    print_table(["us per call", "p50", "p90", "p99", "max", "mean"], rows)
    print()
    print_table(
        ["loop", "sample every", "sample tick p50 (us)", "sample tick p99 (us)", "mean per tick (us)"],
        [
            (f"{t['loop_hz']:g} Hz", t["every_ticks"], t["on_a_sample_tick_p50_us"], t["on_a_sample_tick_p99_us"],
             t["mean_per_tick_us"])
            for t in res["per_tick"]
        ],
    )  # fmt: skip
    print(environment_line(res))


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.telemetry", description=(__doc__ or "").splitlines()[0]
    )
    ap.add_argument("--samples", type=int, default=10_000, help="state samples per run (default 10000)")
    ap.add_argument("--rate", type=float, default=1000.0, help="offer rate in Hz (default 1000)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = ap.parse_args(argv)
    if args.samples < 100:
        ap.error("--samples must be >= 100")
    if not 1.0 <= args.rate <= 5000.0:
        ap.error("--rate must be between 1 and 5000 Hz")
    res = run_all(args.samples, args.rate)
    if args.json:
        emit_json(res)
    else:
        _print_report(res)
    _q, remote, local = res["runs"]
    o, lat = remote["offer_state"], remote["latency"] or {"p99_us": float("nan")}
    return verdict(
        res["target_met"],
        f"offer_state p50 {o['median_us']:.1f} us (<= {TARGET_OFFER_P50_US:g}), p99 {o['p99_us']:.1f} us "
        f"(<= {TARGET_OFFER_P99_US:g}); latency p99 {lat['p99_us']:.0f} us (<= {TARGET_LATENCY_P99_US:g}); "
        f"delivery {min(remote['delivery'], local['delivery']) * 100:.2f} % (>= {TARGET_DELIVERY * 100:g})",
        json_mode=args.json,
    )


if __name__ == "__main__":
    sys.exit(main())
