"""Helpers shared by the benchmarks: timing statistics, machine description, table and JSON output.

Output convention of every benchmark: without ``--json`` a readable table and a one-line verdict go to
stdout; with ``--json`` stdout carries exactly one JSON object and the verdict line goes to stderr.
The exit status is 0 when the target is met and 1 when it is not.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
from collections.abc import Sequence
from datetime import UTC, datetime
from typing import Any, TypedDict


class TimingStats(TypedDict):
    """Per-call latency in microseconds over ``steps`` timed calls."""

    median_us: float
    p90_us: float
    p99_us: float
    mean_us: float
    steps: int


def percentile(sorted_values: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100) of an ascending sequence, linear between closest ranks (numpy's default)."""
    n = len(sorted_values)
    if n == 0:
        raise ValueError("percentile of an empty sequence")
    if not 0.0 <= q <= 100.0:
        raise ValueError(f"q must be in [0, 100], got {q!r}")
    pos = (n - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, n - 1)
    frac = pos - lo
    return float(sorted_values[lo]) * (1.0 - frac) + float(sorted_values[hi]) * frac


def timing_stats(durations_ns: Sequence[int]) -> TimingStats:
    """Median, p90, p99 and mean (us) of per-call durations given in nanoseconds (any order)."""
    s = sorted(durations_ns)
    return TimingStats(
        median_us=percentile(s, 50.0) / 1e3,
        p90_us=percentile(s, 90.0) / 1e3,
        p99_us=percentile(s, 99.0) / 1e3,
        mean_us=sum(s) / len(s) / 1e3,
        steps=len(s),
    )


def cpu_model() -> str:
    """The CPU model name from /proc/cpuinfo (Linux), else what platform reports."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith(("model name", "Model", "Hardware")):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def python_description() -> str:
    """E.g. ``3.11.7 (CPython)``."""
    return f"{platform.python_version()} ({platform.python_implementation()})"


def machine_description() -> dict[str, Any]:
    """Where the figures were taken: OS, architecture, CPU model, logical CPU count, numpy version."""
    import numpy  # local: only the description needs it

    return {
        "platform": platform.platform(),
        "arch": platform.machine(),
        "cpu": cpu_model(),
        "nproc": os.cpu_count() or 0,
        "numpy": numpy.__version__,
    }


def environment() -> dict[str, Any]:
    """The ``python`` and ``machine`` entries of a benchmark's JSON result (unpack it in place)."""
    return {"python": python_description(), "machine": machine_description()}


def json_header(benchmark: str) -> dict[str, Any]:
    """The first entries of a recording or replay benchmark's JSON: its name, the date, environment()."""
    date = datetime.now(UTC).isoformat(timespec="seconds")
    return {
        "benchmark": benchmark,
        "date": date,
        "machine": machine_description(),
        "python": python_description(),
    }


def environment_line(res: dict[str, Any], *, numpy: bool = False, platform: bool = True) -> str:
    """The closing line of a report: python, [numpy,] CPU, nproc[, platform] of ``res``'s environment()."""
    mach = res["machine"]
    parts = [f"python {res['python']}", *([f"numpy {mach['numpy']}"] if numpy else [])]
    parts += [mach["cpu"], f"nproc {mach['nproc']}", *([mach["platform"]] if platform else [])]
    return ", ".join(parts)


def parse_rates(ap: argparse.ArgumentParser, text: str) -> list[float]:
    """``--rates``: loop rates in Hz separated by commas (an argparse error otherwise)."""
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--rates: expected numbers separated by commas, got {text!r}")


def print_table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> None:
    """Print a plain-text table to stdout: first column left-aligned, the others right-aligned."""
    cells = [[str(h) for h in headers], *[[_fmt(c) for c in row] for row in rows]]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]

    def line(r: list[str]) -> str:
        return "  ".join(
            c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True))
        )

    print(line(cells[0]))
    print("  ".join("-" * w for w in widths))
    for r in cells[1:]:
        print(line(r))


def _fmt(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.3f}" if abs(value) < 1e4 else f"{value:.4g}"
    return str(value)


def emit_json(obj: dict[str, Any]) -> None:
    """Print one JSON object on one line to stdout."""
    print(json.dumps(obj, sort_keys=False))


def verdict(met: bool, message: str, *, json_mode: bool) -> int:
    """Print the verdict (stdout, or stderr in JSON mode) and return the exit status (0 met, 1 missed)."""
    text = f"{'TARGET MET' if met else 'TARGET MISSED'}: {message}"
    print(text, file=sys.stderr if json_mode else sys.stdout)
    return 0 if met else 1
