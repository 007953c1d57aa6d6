"""Wake latency of the loop's scheduler at 500 Hz and 1 kHz, beside cyclictest (rt-tests) on the same machine.

Usage: ``python -m bench.loop_latency [--seconds S] [--rates 500,1000] [--fifo] [--no-mlockall]
[--cpu N] [--cyclictest CMD] [--json]``

What is measured: ``FixedRateScheduler(period).wait()`` (absolute deadlines start + k * period on
CLOCK_MONOTONIC, slept to with clock_nanosleep(TIMER_ABSTIME), runtime/loop/clock.py), called in a loop
whose tick body is trivial (no drivers): each call's wake latency (the time from the deadline to the
clock read after the sleep, what ``wait()`` returns) goes into the runtime's 1 us histogram
(runtime/loop/timing.py), and skipped deadlines are counted as missed ticks. The garbage collector is
frozen and off during the run, as the runtime has it on its hot path (``gc_freeze``).

Beside it, in the same run and one after the other (never concurrently), at the same interval and
for the same duration: ``cyclictest -t1 -q -D S -i INTERVAL_US -h 20000 --histfile=TMP
--default-system`` (one thread, absolute clock_nanosleep on CLOCK_MONOTONIC, the same policy).
Its per-us histogram goes through the same percentile code as ours (upper edge of the 1 us bin).
``--default-system`` keeps cyclictest from writing /dev/cpu_dma_latency, which ours does not do either.
Both get mlockall when it is permitted (``-m`` for cyclictest) unless ``--no-mlockall``. Both run
SCHED_OTHER, or with ``--fifo`` SCHED_FIFO priority 80 (``-p 80``; ours via os.sched_setscheduler),
when permitted; otherwise both fall back to SCHED_OTHER and the output says so.

Target: at each rate, our p99 is within 1.5x of cyclictest's p99 (the ratio is reported).
Output (bench/common.py): a table on stdout, or with ``--json`` one JSON object on stdout and the
verdict on stderr. Exit 0 when the target is met at every rate, 1 when not; when cyclictest is not on
PATH, ours alone is reported, ``target_met`` is null ("not measured") and the exit status is 0.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import ctypes.util
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from wmr.runtime.loop.clock import HAVE_ABSOLUTE_SLEEP
from wmr.runtime.loop.realtime import freeze_heap, restore_gc
from wmr.runtime.loop.scheduler import FixedRateScheduler
from wmr.runtime.loop.timing import N_BINS, Histogram

# The helpers every benchmark shares: an import list, not logic.
from bench.common import (
    emit_json,
    environment,
    environment_line,
    parse_rates,
    print_table,
    verdict,
)

TARGET_RATIO = 1.5
FIFO_PRIORITY = 80
HIST_MAX_US = N_BINS  # cyclictest -h: track to 20 ms in 1 us bins, as wmr.runtime.loop.timing does
MCL_CURRENT, MCL_FUTURE = 1, 2


@dataclass(frozen=True, slots=True)
class Setup:
    """What both sides of a comparison run with."""

    policy: str  # "SCHED_OTHER" | "SCHED_FIFO"
    priority: int
    mlockall: bool
    cpu: int | None
    notes: tuple[str, ...]


def latency_figures(hist: Histogram, ticks: int, missed: int | None) -> dict[str, Any]:
    """p50 / p99 / p99.9 / max (us) of a wake-latency histogram, with the tick and missed-tick counts."""
    return {
        "p50_us": hist.percentile_us(50),
        "p99_us": hist.percentile_us(99),
        "p99_9_us": hist.percentile_us(99.9),
        "max_us": round(hist.max_ns / 1000.0, 1),
        "mean_us": round(hist.sum_ns / hist.count / 1000.0, 2) if hist.count else math.nan,
        "missed_ticks": missed,
        "ticks": ticks,
    }


# ---------------------------------------------------------------------------------------- ours


def measure_ours(rate_hz: float, seconds: float, setup: Setup) -> dict[str, Any]:
    """Run the scheduler with a trivial tick body for ``seconds``; the wake-latency figures."""
    period_ns = round(1e9 / rate_hz)
    n_deadlines = max(1, round(seconds * 1e9 / period_ns))
    hist = Histogram("wake_latency")
    record = hist.record
    sched = FixedRateScheduler(period_ns)
    wait = sched.wait
    missed = 0
    ticks = 0
    fifo = setup.policy == "SCHED_FIFO"
    if fifo:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(setup.priority))
    freeze_heap()
    try:
        sched.start()
        while sched.index < n_deadlines:
            _, wake_ns, skipped = wait()
            record(wake_ns)
            ticks += 1
            if skipped:
                missed += skipped
    finally:
        restore_gc()
        if fifo:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return latency_figures(hist, ticks, missed)


# ---------------------------------------------------------------------------------------- cyclictest


_SUMMARY = re.compile(r"C:\s*(\d+)\s+Min:\s*(\d+)\s+Act:\s*(\d+)\s+Avg:\s*(\d+)\s+Max:\s*(\d+)")
_TOTAL = re.compile(r"^# Total:\s*(\d+)")
_MAX = re.compile(r"^# Max Latencies:\s*(\d+)")
_OVERFLOWS = re.compile(r"^# Histogram Overflows:\s*(\d+)")


def parse_histfile(text: str) -> Histogram:
    """A cyclictest ``--histfile`` of one thread (lines ``USEC COUNT``, then ``# ...`` totals) as a Histogram.

    cyclictest truncates each latency to whole microseconds, so its bin i holds [i, i+1) us, as ours
    does; samples past ``-h`` are only counted as overflows, and are put in the overflow bin at the max.
    """
    hist = Histogram("cyclictest")
    total = overflows = max_us = 0
    weighted = 0
    for line in text.splitlines():
        line = line.strip()
        if not line:
            continue
        if line.startswith("#"):
            if m := _TOTAL.match(line):
                total = int(m.group(1))
            elif m := _MAX.match(line):
                max_us = int(m.group(1))
            elif m := _OVERFLOWS.match(line):
                overflows = int(m.group(1))
            continue
        fields = line.split()
        if len(fields) < 2:
            continue
        us, count = int(fields[0]), int(fields[1])
        if count:
            hist.bins[min(us, N_BINS)] += count
            hist.count += count
            weighted += us * count
            hist.min_ns = min(hist.min_ns, us * 1000)
    if total and total != hist.count:  # cyclictest's total counts the in-range samples only
        raise RuntimeError(f"cyclictest histfile: {hist.count} samples in the bins, but '# Total: {total}'")
    if overflows:
        hist.bins[N_BINS] += overflows
        hist.count += overflows
        weighted += max_us * overflows
    hist.max_ns = max_us * 1000
    hist.sum_ns = weighted * 1000
    return hist


def cyclictest_command(exe: str, rate_hz: float, seconds: int, setup: Setup, histfile: Path) -> list[str]:
    interval_us = round(1e6 / rate_hz)
    cmd = [
        exe,
        "-t1",
        "-q",
        "-D",
        str(seconds),
        "-i",
        str(interval_us),
        "-h",
        str(HIST_MAX_US),
        f"--histfile={histfile}",
        "--default-system",
    ]
    if setup.mlockall:
        cmd.append("-m")
    if setup.policy == "SCHED_FIFO":
        cmd += ["-p", str(setup.priority)]
    if setup.cpu is not None:
        cmd += ["-a", str(setup.cpu)]
    return cmd


def measure_cyclictest(exe: str, rate_hz: float, seconds: int, setup: Setup) -> dict[str, Any]:
    """Run cyclictest at the same interval and duration; the same figures from its histogram."""
    with tempfile.TemporaryDirectory(prefix="wmr-cyclictest-") as tmp:
        histfile = Path(tmp) / "hist.txt"
        cmd = cyclictest_command(exe, rate_hz, seconds, setup, histfile)
        proc = subprocess.run(
            cmd, capture_output=True, text=True, timeout=seconds + 60, check=False, stdin=subprocess.DEVNULL
        )
        text = histfile.read_text(encoding="utf-8") if histfile.exists() else ""
    if proc.returncode != 0 or not text:
        raise RuntimeError(
            f"cyclictest failed (exit {proc.returncode}): {' '.join(cmd)}\n{proc.stderr.strip()}"
        )
    hist = parse_histfile(text)
    # cyclictest skips missed periods without counting them, so there is no missed-tick figure.
    out = latency_figures(hist, hist.count, None)
    out["command"] = " ".join(["cyclictest", *cmd[1:]])
    if m := _SUMMARY.search(proc.stdout):
        out["summary_line"] = m.group(0)
    return out


def cyclictest_version(exe: str) -> str:
    try:
        proc = subprocess.run(
            [exe, "--help"], capture_output=True, text=True, timeout=10, check=False, stdin=subprocess.DEVNULL
        )
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    m = re.search(r"cyclictest V\s*([\w.]+)", proc.stdout + proc.stderr)
    return m.group(1) if m else "unknown"


# ---------------------------------------------------------------------------------------- set-up


def _try_mlockall() -> tuple[bool, str]:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            return False, f"mlockall not permitted ({os.strerror(ctypes.get_errno())}): off for both"
    except (OSError, AttributeError) as exc:
        return False, f"mlockall unavailable ({exc}): off for both"
    return True, "mlockall on for both (ours: MCL_CURRENT|MCL_FUTURE, cyclictest: -m)"


def _fifo_permitted(priority: int) -> tuple[bool, str]:
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        os.sched_setscheduler(0, before[0], before[1])
    except (OSError, AttributeError) as exc:
        detail = getattr(exc, "strerror", None) or str(exc)
        return False, f"SCHED_FIFO {priority} not permitted ({detail}): both run SCHED_OTHER"
    return True, f"SCHED_FIFO priority {priority} for both"


def prepare(fifo: bool, mlock: bool, cpu: int | None) -> Setup:
    notes: list[str] = []
    locked = False
    if mlock:
        locked, note = _try_mlockall()
        notes.append(note)
    else:
        notes.append("mlockall off for both (--no-mlockall)")
    policy, priority = "SCHED_OTHER", 0
    if fifo:
        ok, note = _fifo_permitted(FIFO_PRIORITY)
        notes.append(note)
        if ok:
            policy, priority = "SCHED_FIFO", FIFO_PRIORITY
    else:
        notes.append("SCHED_OTHER for both (default; --fifo for SCHED_FIFO 80)")
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
        notes.append(f"both pinned to CPU {cpu}")
    if not HAVE_ABSOLUTE_SLEEP:
        notes.append("no libc clock_nanosleep: ours falls back to time.sleep on the remaining interval")
    return Setup(policy, priority, locked, cpu, tuple(notes))


def _timer_slack_ns() -> int | None:
    try:
        return int(Path("/proc/self/timerslack_ns").read_text(encoding="ascii").strip())
    except (OSError, ValueError):
        return None


def _realtime_kernel() -> bool:
    with contextlib.suppress(OSError, ValueError):
        return Path("/sys/kernel/realtime").read_text(encoding="ascii").strip() == "1"
    return "PREEMPT_RT" in os.uname().version


# ---------------------------------------------------------------------------------------- run


def run(
    rates: Sequence[float], seconds: int, fifo: bool, mlock: bool, cpu: int | None, cyclictest: str
) -> dict[str, Any]:
    setup = prepare(fifo, mlock, cpu)
    exe = shutil.which(cyclictest)
    out_rates: list[dict[str, Any]] = []
    for rate in rates:
        ours = measure_ours(rate, seconds, setup)
        ct = measure_cyclictest(exe, rate, seconds, setup) if exe is not None else None
        ratio = None
        if ct is not None and ct["p99_us"] > 0:
            ratio = round(ours["p99_us"] / ct["p99_us"], 3)
        out_rates.append(
            {
                "rate_hz": rate,
                "interval_us": round(1e6 / rate),
                "seconds": seconds,
                "deadlines": max(1, round(seconds * rate)),
                "ours": ours,
                "cyclictest": ct,
                "ratio_p99": ratio,
            }
        )
    target_met: bool | None = None
    if exe is not None:
        target_met = all(r["ratio_p99"] is not None and r["ratio_p99"] <= TARGET_RATIO for r in out_rates)
    return {
        "rates": out_rates,
        "target": {
            "ratio_p99_max": TARGET_RATIO,
            "description": f"ours p99 / cyclictest p99 <= {TARGET_RATIO:g} at every rate",
        },
        "target_met": target_met,
        "cyclictest": {"path": exe, "version": cyclictest_version(exe)} if exe is not None else None,
        "policy": setup.policy,
        "priority": setup.priority,
        "mlockall": setup.mlockall,
        "cpu": setup.cpu,
        "timer_slack_ns": _timer_slack_ns(),
        "realtime_kernel": _realtime_kernel(),
        "kernel": f"{os.uname().release} {os.uname().version}",
        "absolute_sleep": HAVE_ABSOLUTE_SLEEP,
        "notes": list(setup.notes),
        **environment(),
        "date_utc": datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S"),
    }


def _print_report(res: dict[str, Any]) -> None:
    print(
        f"Loop wake latency, trivial tick body, {res['policy']}"
        + (f" priority {res['priority']}" if res["priority"] else "")
        + f", mlockall {'on' if res['mlockall'] else 'off'}, timer slack {res['timer_slack_ns']} ns, "
        f"{'PREEMPT_RT' if res['realtime_kernel'] else 'not a PREEMPT_RT'} kernel"
    )
    rows: list[tuple[object, ...]] = []
    for r in res["rates"]:
        label = f"{r['rate_hz']:g} Hz"
        for who in ("ours", "cyclictest"):
            f = r[who]
            if f is None:
                rows.append((f"{label} {who}", "-", "-", "-", "-", "-", "-", "not installed"))
                continue
            missed = "n/a" if f["missed_ticks"] is None else f["missed_ticks"]
            ratio = "" if who == "ours" or r["ratio_p99"] is None else f"{r['ratio_p99']:.2f}x"
            rows.append(
                (
                    f"{label} {who}",
                    f["p50_us"],
                    f["p99_us"],
                    f["p99_9_us"],
                    f["max_us"],
                    missed,
                    f["ticks"],
                    ratio,
                )
            )
    print_table(["run", "p50_us", "p99_us", "p99.9_us", "max_us", "missed", "ticks", "ours/ct p99"], rows)
    for note in res["notes"]:
        print(f"note: {note}")
    ct = res["cyclictest"]
    if ct is None:
        print("cyclictest (rt-tests) is not on PATH: not measured; `apt-get install rt-tests` to compare")
    else:
        print(f"cyclictest {ct['version']} ({ct['path']}); e.g. {res['rates'][0]['cyclictest']['command']}")
    print(environment_line(res))


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.loop_latency", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=int, default=30, help="duration of each run in s (default 30)")
    ap.add_argument("--rates", default="500,1000", help="comma-separated loop rates in Hz (default 500,1000)")
    ap.add_argument("--fifo", action="store_true", help=f"SCHED_FIFO priority {FIFO_PRIORITY} for both")
    ap.add_argument("--no-mlockall", action="store_true", help="no mlockall for either")
    ap.add_argument("--cpu", type=int, default=None, help="pin both to this CPU (default: not pinned)")
    ap.add_argument("--cyclictest", default="cyclictest", help="the cyclictest command (default: from PATH)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = ap.parse_args(argv)
    rates = parse_rates(ap, args.rates)
    if not rates or any(not 1.0 <= r <= 100_000.0 for r in rates):
        ap.error("--rates must be between 1 and 100000 Hz")
    if args.seconds < 1:
        ap.error("--seconds must be >= 1")
    try:
        res = run(rates, args.seconds, args.fifo, not args.no_mlockall, args.cpu, args.cyclictest)
    except (RuntimeError, OSError, subprocess.TimeoutExpired) as exc:
        print(f"bench.loop_latency: {exc}", file=sys.stderr)
        return 2
    if args.json:
        emit_json(res)
    else:
        _print_report(res)
    if res["target_met"] is None:
        worst = max(r["ours"]["p99_us"] for r in res["rates"])
        print(
            f"TARGET NOT MEASURED: cyclictest is not installed; ours alone, worst p99 {worst:.0f} us",
            file=sys.stderr if args.json else sys.stdout,
        )
        return 0
    parts = [
        f"{r['rate_hz']:g} Hz p99 {r['ours']['p99_us']:.0f} vs {r['cyclictest']['p99_us']:.0f} us "
        f"= {r['ratio_p99']:.2f}x"
        for r in res["rates"]
    ]
    return verdict(
        bool(res["target_met"]), f"{'; '.join(parts)} (target <= {TARGET_RATIO:g}x)", json_mode=args.json
    )


if __name__ == "__main__":
    sys.exit(main())
