"""What a run reports about itself (issue 14): rate-limited overrun lines with their counts, the loop
budget verdict, the steady-state tracking error, and records written whole beside a status line."""

from __future__ import annotations

import dataclasses
import fcntl
import io
import itertools
import os
import re
import struct
import termios
import threading
from typing import Any

import pytest
from wmr.runtime.cli.run import print_summary, summary_dict
from wmr.runtime.config.runtime_config import RuntimeConfig, load_config
from wmr.runtime.log import Log, end_status, log, show_status
from wmr.runtime.loop.clock import VirtualClock
from wmr.runtime.loop.runtime import RunSummary, Runtime
from wmr.runtime.loop.steady_state import SteadyError
from wmr.runtime.loop.timing import LoopStats, budget_verdict
from wmr.runtime.ports import virtual_time_ports

_PAIR = re.compile(r'([a-z_][a-z0-9_]*)=("(?:[^"\\]|\\.)*"|[^\s"]+)')


def parse_record(line: str) -> dict[str, str]:
    """A log line as its fields; AssertionError unless the whole line is ``key=value`` pairs."""
    pairs = _PAIR.findall(line)
    assert " ".join(f"{k}={v}" for k, v in pairs) == line, f"not one whole record: {line!r}"
    return dict(pairs)


def sim_config(**loop: Any) -> RuntimeConfig:
    cfg = load_config()
    cfg = dataclasses.replace(cfg, telemetry=dataclasses.replace(cfg.telemetry, enabled=False))
    return dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, **loop)) if loop else cfg


def virtual_run(cfg: RuntimeConfig, duration_s: float, hook: Any = None) -> tuple[RunSummary, list[str]]:
    """A run of ``cfg`` on a virtual clock (``hook(runtime, now_s, clock)`` each tick), and its log lines."""
    clock = VirtualClock()
    out = io.StringIO()
    rt = Runtime(cfg, virtual_time_ports(cfg, None, clock, log=Log(out)))
    if hook is not None:
        rt.hooks.append(lambda r, now_s: hook(r, now_s, clock))
    return rt.run(duration_s), out.getvalue().splitlines()


def test_overrun_lines_at_most_one_a_second_with_counts_totals_and_worst_lateness() -> None:
    """Every 10th tick from 0.5 s to 3.5 s of a 500 Hz loop takes 2.5 ms (the period is 2 ms): it ends
    0.5 ms after the next deadline, an overrun, 50 a second. The lines: the first at once, then at most
    one a second of loop time, each with the overruns since the previous one; none goes unreported."""
    stalls: list[float] = []

    def slow_tick(r: Runtime, now_s: float, clock: VirtualClock) -> None:
        if 0.5 <= now_s < 3.5 and r.stats.ticks % 10 == 0:
            stalls.append(now_s)
            clock.stall(0.0025)

    s, lines = virtual_run(sim_config(rate_hz=500.0, overrun_warn_interval_s=1.0), 5.0, slow_tick)
    overruns = [parse_record(line) for line in lines if "event=overrun" in line]
    assert s.stats.overruns == len(stalls) > 100
    assert s.stats.missed_ticks == 0
    assert 3 <= len(overruns) <= 5, overruns
    assert overruns[0]["count"] == "1", "the first overrun is reported at once"
    counts = [int(o["count"]) for o in overruns]
    assert sum(counts) == s.stats.overruns, "every overrun is counted in a line"
    totals = [int(o["total"]) for o in overruns]
    assert totals == [sum(counts[: i + 1]) for i in range(len(counts))]
    times = [float(o["t_s"]) for o in overruns]
    assert all(b - a >= 1.0 for a, b in itertools.pairwise(times)), times
    for o in overruns:
        assert o["level"] == "warn"
        assert int(o["worst_late_us"]) == 500  # ended 0.5 ms after the next deadline
        assert int(o["worst_compute_us"]) < 2500  # the hook ran before the timed stages
        assert o["missed"] == "0" and o["missed_total"] == "0"


def test_budget_within_on_a_fast_run_and_exceeded_with_a_stall(capsys: pytest.CaptureFixture[str]) -> None:
    cfg = sim_config(rate_hz=500.0)
    fast, _ = virtual_run(cfg, 4.0)
    verdict = budget_verdict(fast.stats, 500.0)
    assert verdict.within and verdict.failures == ()
    print_summary(cfg, fast)
    out = capsys.readouterr().out
    assert "loop budget 2000 us at 500 Hz: within budget (0 overruns, 0 missed ticks)" in out

    def stall(r: Runtime, now_s: float, clock: VirtualClock) -> None:
        if r.stats.ticks in (600, 1200):
            clock.stall(0.0288)  # a 28.8 ms hang: the wake after it is 26.8 ms late

    slow, _ = virtual_run(cfg, 4.0, stall)
    verdict = budget_verdict(slow.stats, 500.0)
    assert not verdict.within
    assert slow.stats.missed_ticks > 0
    print_summary(cfg, slow)
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if "loop budget" in x)
    assert line.strip().startswith("budget     loop budget 2000 us at 500 Hz: EXCEEDED: "), line
    assert "deadlines skipped" in line or "deadline skipped" in line
    assert f"({slow.stats.overruns} overruns, {slow.stats.missed_ticks} missed ticks)" in line
    assert summary_dict(cfg, slow)["budget"] == verdict.as_dict()


def test_budget_rule_on_the_numbers() -> None:
    """p99 wake + p99 compute within the period, p99.9 wake within it, no missed tick."""
    st = LoopStats()
    for _ in range(1000):
        st.wake.record(300_000)
        st.tick.record(1_500_000)
    assert budget_verdict(st, 500.0).within  # 0.3 + 1.5 ms <= 2 ms
    for _ in range(20):
        st.tick.record(1_900_000)  # p99 compute now 1.9 ms: with the wake, 2.2 ms
    v = budget_verdict(st, 500.0)
    assert not v.within and v.failures == ("wake p99 300 us + compute p99 1.9 ms > 2.0 ms",)
    st2 = LoopStats()
    for i in range(1000):
        st2.wake.record(28_800_000 if i < 2 else 100_000)  # two wakes of 28.8 ms in 1000
        st2.tick.record(100_000)
    v2 = budget_verdict(st2, 500.0)
    assert v2.failures == ("wake p99.9 28.8 ms > 2.0 ms",)
    st2.missed_ticks = 14
    assert budget_verdict(st2, 500.0).failures[-1] == "14 deadlines skipped"


def test_steady_state_is_the_last_half_of_the_run() -> None:
    e = SteadyError()
    for k in range(1001):  # 10 s at 100 Hz: error 1.0 for the first 5 s, then 0.1 (0.2 at the very end)
        t = k / 100
        e.add(t, 1.0 if t < 5.0 else (0.2 if k == 1000 else 0.1))
    r = e.result()
    assert r is not None
    assert r.from_s == pytest.approx(5.0) and r.to_s == pytest.approx(10.0)
    assert r.max_m == pytest.approx(0.2)
    assert r.rms_m == pytest.approx(((500 * 0.01 + 0.04) / 501) ** 0.5)
    long = SteadyError()
    for k in range(200_001):  # 2000 s at 100 Hz: buckets merged, the window still the last half
        long.add(k / 100, 1.0 if k < 100_000 else 0.5)
    lr = long.result()
    assert lr is not None and lr.from_s >= 1000.0 and lr.max_m == 0.5 and lr.rms_m == pytest.approx(0.5)
    assert SteadyError().result() is None


def test_the_summary_states_the_steady_state_error(capsys: pytest.CaptureFixture[str]) -> None:
    cfg = sim_config(rate_hz=500.0)
    s, _ = virtual_run(cfg, 6.0)
    assert s.steady is not None and s.metrics is not None
    assert s.steady.from_s == pytest.approx(3.0, abs=0.3)
    assert s.steady.rms_m < s.metrics.rmse_m  # the start-up transient left out
    print_summary(cfg, s)
    out = capsys.readouterr().out
    assert re.search(
        r"steady     position error over the last half of the run \(t >= 3\.\d\d s of 6\.\d\d s of motion\): "
        r"RMS \d\.\d{4} m, max \d\.\d{4} m",
        out,
    ), out
    assert summary_dict(cfg, s)["steady_state"] == s.steady.as_dict()


class _Chunks(io.StringIO):
    """A terminal stand-in that keeps each write call apart."""

    def __init__(self) -> None:
        super().__init__()
        self.writes: list[str] = []
        self.lock = threading.Lock()

    def write(self, s: str) -> int:
        with self.lock:
            self.writes.append(s)
        return len(s)


def test_records_from_many_threads_are_whole_lines_around_the_status_line() -> None:
    term = _Chunks()
    show_status(term, "t=   0.00s RUN status")
    barrier = threading.Barrier(4)

    def writer(n: int) -> None:
        barrier.wait()
        for i in range(200):
            log("warn", "command", term, name="gains", thread=n, i=i, reason="k1 must be > 0; got -1")

    def status_writer() -> None:
        barrier.wait()
        for i in range(200):
            show_status(term, f"t={i:7.2f}s RUN status")

    threads = [threading.Thread(target=writer, args=(n,)) for n in range(3)]
    threads.append(threading.Thread(target=status_writer))
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    end_status(term)
    records = [w for w in term.writes if "level=" in w]
    assert len(records) == 600
    for w in records:  # one write: clear the status, the whole record, then the status redrawn
        assert w.startswith("\r\x1b[2Klevel=warn event=command ")
        record, _, redrawn = w[len("\r\x1b[2K") :].partition("\n")
        parse_record(record)
        assert redrawn.startswith("t=") and "\n" not in redrawn
    assert term.writes[-1] == "\n"
    log("info", "after", term)
    assert term.writes[-1] == "level=info event=after\n", "no status up: a plain line"


def test_the_status_line_is_cut_to_the_terminal_width_never_wrapped() -> None:
    """A wrapped status line could not be cleared by the next record: it is cut to the width."""
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 40, 0, 0))
    with os.fdopen(slave, "w", closefd=True) as term:
        assert show_status(term, "t=   1.00s RUN   " + "x" * 100)
        end_status(term)
    got = os.read(master, 4096).decode()
    os.close(master)
    assert got == "\r\x1b[2Kt=   1.00s RUN   " + "x" * 22 + "\r\n"  # 39 columns, then the newline
