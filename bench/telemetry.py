"""Telemetry costs on loopback: offer_state (serialise + put), one-way latency at 1 kHz, and what it adds to a tick.

Usage: ``python -m bench.telemetry [--samples N] [--rate HZ] [--json]``

What is measured, with real zenoh sessions on 127.0.0.1 (multicast scouting and gossip off):

1. ``TelemetryNode.offer_state`` (json.dumps of a full state sample with the six drivers' health
   counters, then ``Publisher.put`` with congestion control DROP, express) over ``--samples`` calls
   (default 10 000) paced at ``--rate`` Hz (default 1000) on a monotonic schedule, each call timed with
   ``time.perf_counter_ns``; twice: with no subscriber anywhere (zenoh has nowhere to send), and with
   a subscriber connected over TCP loopback from a client session in the same process (what a
   viewer costs the robot, including the GIL the subscriber's callback takes in this process).
2. One-way latency in the second run: the sample carries ``time.monotonic_ns()`` taken right before
   ``offer_state``; the subscriber's callback reads the same clock on reception. Delivery is the
   fraction of samples received.
3. What telemetry adds to a tick: ``state_sample`` + ``offer_state`` per offered sample, and that cost
   spread over the ticks between samples at the default 50 Hz telemetry rate (every 10th tick at a
   500 Hz loop, every 20th at 1 kHz).

Targets: offer_state (subscriber connected) p50 <= 50 us and p99 <= 200 us; one-way latency p99 <=
2 ms; delivery >= 99.9 %. Output (bench/common.py): a table on stdout, or with ``--json`` one JSON
object on stdout and the verdict on stderr. Exit 0 when every target is met, else 1.
"""

from __future__ import annotations

import argparse
import gc
import json
import socket
import sys
import threading
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from typing import Any

from bench.common import (
    TimingStats,
    emit_json,
    machine_description,
    print_table,
    python_description,
    timing_stats,
    verdict,
)
from drivers.interfaces import DriverHealth
from runtime.commands import CommandBox
from runtime.telemetry.config import TelemetryConfig, client_config
from runtime.telemetry.publisher import TelemetryNode
from runtime.telemetry.schema import state_sample

TARGET_OFFER_P50_US = 50.0
TARGET_OFFER_P99_US = 200.0
TARGET_LATENCY_P99_US = 2000.0
TARGET_DELIVERY = 0.999
HEALTH = {
    k: DriverHealth(messages=1000) for k in ("drives", "position", "imu", "ranges", "obstacle", "touch")
}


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


def _run(samples: int, rate_hz: float, with_subscriber: bool) -> dict[str, Any]:
    import zenoh

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    node = TelemetryNode(TelemetryConfig(enabled=True, listen=(endpoint,)), "bench", CommandBox(), lambda: {})
    latencies: list[int] = []
    received = 0
    lock = threading.Lock()

    def on_sample(s: zenoh.Sample) -> None:
        nonlocal received
        now = time.monotonic_ns()
        sent = json.loads(s.payload.to_bytes())["mono_ns"]
        with lock:
            latencies.append(now - sent)
            received += 1

    session = None
    sub = None
    node.open()
    try:
        if with_subscriber:
            session = zenoh.open(client_config((endpoint,)))
            sub = session.declare_subscriber("wmr/bench/telemetry/state", on_sample)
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
        if with_subscriber:
            end = time.monotonic() + 2.0
            while time.monotonic() < end and received < samples:
                time.sleep(0.01)
    finally:
        gc.enable()
        if sub is not None:
            sub.undeclare()
        if session is not None:
            session.close()  # type: ignore[no-untyped-call]
        node.close()
    out: dict[str, Any] = {
        "subscriber": "client session in this process, TCP loopback" if with_subscriber else "none",
        "samples": samples,
        "rate_hz": rate_hz,
        "wall_s": round(wall, 3),
        "offer_state": timing_stats(offer),
        "offer_state_max_us": max(offer) / 1e3,
        "state_sample": timing_stats(build),
        "drops": node.drops,
    }
    if with_subscriber:
        out["received"] = received
        out["delivery"] = received / samples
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
    quiet = _run(samples, rate_hz, with_subscriber=False)
    live = _run(samples, rate_hz, with_subscriber=True)
    o, lat = live["offer_state"], live["latency"]
    met = (
        o["median_us"] <= TARGET_OFFER_P50_US
        and o["p99_us"] <= TARGET_OFFER_P99_US
        and lat is not None
        and lat["p99_us"] <= TARGET_LATENCY_P99_US
        and live["delivery"] >= TARGET_DELIVERY
    )
    return {
        "runs": [quiet, live],
        "per_tick": _per_tick(live["state_sample"], o),
        "targets": {
            "offer_state_p50_us_max": TARGET_OFFER_P50_US,
            "offer_state_p99_us_max": TARGET_OFFER_P99_US,
            "latency_p99_us_max": TARGET_LATENCY_P99_US,
            "delivery_min": TARGET_DELIVERY,
        },
        "target_met": bool(met),
        "python": python_description(),
        "machine": machine_description(),
        "date_utc": datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S"),
    }


def _print_report(res: dict[str, Any]) -> None:
    rows: list[tuple[object, ...]] = []
    for r in res["runs"]:
        tag = "with subscriber" if r["subscriber"] != "none" else "no subscriber"
        for name in ("state_sample", "offer_state"):
            s = r[name]
            mx = r["offer_state_max_us"] if name == "offer_state" else ""
            rows.append((f"{name} ({tag})", s["median_us"], s["p90_us"], s["p99_us"], mx, s["mean_us"]))
        if r.get("latency"):
            s = r["latency"]
            rows.append(
                (
                    "one-way latency",
                    s["median_us"],
                    s["p90_us"],
                    s["p99_us"],
                    r["latency_max_us"],
                    s["mean_us"],
                )
            )
    live = res["runs"][1]
    print(
        f"{live['samples']} samples at {live['rate_hz']:g} Hz on 127.0.0.1, delivery {live['delivery'] * 100:.2f} %"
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
    mach = res["machine"]
    print(f"python {res['python']}, {mach['cpu']}, nproc {mach['nproc']}, {mach['platform']}")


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
    live = res["runs"][1]
    o, lat = live["offer_state"], live["latency"] or {"p99_us": float("nan")}
    return verdict(
        res["target_met"],
        f"offer_state p50 {o['median_us']:.1f} us (<= {TARGET_OFFER_P50_US:g}), p99 {o['p99_us']:.1f} us "
        f"(<= {TARGET_OFFER_P99_US:g}); latency p99 {lat['p99_us']:.0f} us (<= {TARGET_LATENCY_P99_US:g}); "
        f"delivery {live['delivery'] * 100:.2f} % (>= {TARGET_DELIVERY * 100:g})",
        json_mode=args.json,
    )


if __name__ == "__main__":
    sys.exit(main())
