"""Whole-tick compute time of the runtime loop (and per stage) with the embedded sim config, at 1 kHz and 500 Hz.

Usage: ``python -m bench.tick_compute [--seconds S] [--rates 1000,500] [--json]``

What is measured: ``Runtime(cfg, robot_ports(cfg)).run(duration_s)`` (runtime/loop/runtime.py) with the
embedded configs/sim.yaml (every driver a fake fed from the simulated plant, ESO-ASMC on the paper's
circle), its ``loop.rate_hz`` set by ``dataclasses.replace``. The loop measures itself: ``stats.tick``
is the time from the wake (the clock read after the scheduler's sleep) to the end of the publish stage,
and ``stats.stages`` splits it into read (driver polls, which also advance the simulated plant),
estimate, reference, control, safety, write and publish (metrics record, watchdog, status). The
figures come from the runtime's own 1 us histograms (runtime/loop/timing.py: each percentile is the upper
edge of its 1 us bin, so a stage under 1 us reads 1.0). The notifier is disabled explicitly (as it is
without NOTIFY_SOCKET), and the config's real-time settings are used as they are (gc frozen and off on
the hot path, a generation-0 collection at a safe point at most every 0.02 s,
``loop.realtime.gc_collect_interval_s``; no SCHED_FIFO).
An overrun is a tick whose work ended after the next deadline; missed ticks are deadlines skipped.

Targets at 1 kHz: tick p50 <= 100 us and p99 <= 300 us. Other rates are reported against the same
figures for information only. Output (bench/common.py): a table on stdout, or with ``--json`` one JSON
object on stdout and the verdict on stderr. Exit 0 when the 1 kHz targets are met, else 1.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import replace
from datetime import UTC, datetime
from typing import Any

from wmr.runtime.config.runtime_config import load_config
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.loop.sdnotify import SdNotifier
from wmr.runtime.loop.timing import STAGES
from wmr.runtime.ports import robot_ports

# The helpers every benchmark shares: an import list, not logic.
from bench.common import (
    emit_json,
    environment,
    environment_line,
    parse_rates,
    print_table,
    verdict,
)

TARGET_RATE_HZ = 1000.0
TARGET_P50_US = 100.0
TARGET_P99_US = 300.0


def measure(rate_hz: float, seconds: float) -> dict[str, Any]:
    """One run of the runtime at ``rate_hz`` for ``seconds``: tick and per-stage compute figures."""
    cfg = load_config()
    cfg = replace(cfg, loop=replace(cfg.loop, rate_hz=rate_hz))
    rt = Runtime(cfg, robot_ports(cfg, notifier=SdNotifier(None)))
    summary = rt.run(seconds)
    st = summary.stats
    tick = st.tick.summary()
    stages = {
        name: {
            "p50_us": st.stages[name].percentile_us(50),
            "p99_us": st.stages[name].percentile_us(99),
            "mean_us": round(st.stages[name].sum_ns / st.stages[name].count / 1000.0, 2)
            if st.stages[name].count
            else None,
            "max_us": round(st.stages[name].max_ns / 1000.0, 1),
        }
        for name in STAGES
    }
    return {
        "rate_hz": rate_hz,
        "seconds": seconds,
        "ticks": st.ticks,
        "tick": tick,
        "stages": stages,
        "overruns": st.overruns,
        "missed_ticks": st.missed_ticks,
        "max_overrun_streak": st.max_overrun_streak,
        "dt_clamped": st.dt_clamped,
        "wake_latency": st.wake.summary(),
        "stop_reason": summary.reason,
        "controller": cfg.controller.kind,
        "realtime": [list(r) for r in summary.realtime],
    }


def meets(run: dict[str, Any]) -> bool:
    tick = run["tick"]
    return bool(tick.get("count")) and tick["p50_us"] <= TARGET_P50_US and tick["p99_us"] <= TARGET_P99_US


def run_all(rates: Sequence[float], seconds: float) -> dict[str, Any]:
    runs = [measure(rate, seconds) for rate in rates]
    judged = [r for r in runs if r["rate_hz"] == TARGET_RATE_HZ]
    return {
        "runs": runs,
        "targets": {
            "rate_hz": TARGET_RATE_HZ,
            "tick_p50_us_max": TARGET_P50_US,
            "tick_p99_us_max": TARGET_P99_US,
        },
        "target_met": bool(judged) and all(meets(r) for r in judged),
        "config": "configs/sim.yaml (embedded)",
        **environment(),
        "date_utc": datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S"),
    }


def _print_report(res: dict[str, Any]) -> None:
    for r in res["runs"]:
        t = r["tick"]
        print(
            f"{r['rate_hz']:g} Hz, {r['seconds']:g} s, {r['ticks']} ticks, {r['controller']}: "
            f"overruns {r['overruns']}, missed ticks {r['missed_ticks']}, "
            f"wake p99 {r['wake_latency'].get('p99_us', float('nan')):.0f} us"
        )
        rows: list[tuple[object, ...]] = [
            ("tick (wake..publish)", t["p50_us"], t["p99_us"], t["p99_9_us"], t["max_us"], t["mean_us"])
        ]
        for name in STAGES:
            s = r["stages"][name]
            rows.append((f"  {name}", s["p50_us"], s["p99_us"], "", s["max_us"], s["mean_us"]))
        print_table(["stage", "p50_us", "p99_us", "p99.9_us", "max_us", "mean_us"], rows)
        print()
    print(environment_line(res))


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.tick_compute", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="duration of each run in s (default 20)")
    ap.add_argument("--rates", default="1000,500", help="comma-separated loop rates in Hz (default 1000,500)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = ap.parse_args(argv)
    rates = parse_rates(ap, args.rates)
    if TARGET_RATE_HZ not in rates:
        ap.error(f"--rates must include {TARGET_RATE_HZ:g} (the rate the targets are for)")
    if any(not 10.0 <= r <= 2000.0 for r in rates):
        ap.error("--rates must be between 10 and 2000 Hz (loop.rate_hz's range)")
    if not args.seconds >= 1.0:
        ap.error("--seconds must be >= 1")
    res = run_all(rates, args.seconds)
    if args.json:
        emit_json(res)
    else:
        _print_report(res)
    parts = []
    for r in res["runs"]:
        t = r["tick"]
        tag = "" if r["rate_hz"] == TARGET_RATE_HZ else " (info)"
        parts.append(
            f"{r['rate_hz']:g} Hz{tag} tick p50 {t['p50_us']:.0f} us, p99 {t['p99_us']:.0f} us, "
            f"{r['overruns']} overruns"
        )
    targets = f"targets at {TARGET_RATE_HZ:g} Hz: p50 <= {TARGET_P50_US:g} us, p99 <= {TARGET_P99_US:g} us"
    return verdict(res["target_met"], f"{'; '.join(parts)} ({targets})", json_mode=args.json)


if __name__ == "__main__":
    sys.exit(main())
