"""Tick tail of the real ``wmr run`` process: per stage p50/p99/p99.9/max, overruns, CPU share (issue 15).

Usage: ``python -m bench.tick_tail [--duration S] [--rates 1000,500] [--slow FACTOR] [--slow-rate HZ]
[--slow-method competitor|cgroup] [--cpu N] [--tree PATH] [--base PATH] [--base-first] [--pairs N]
[--latency-seconds S] [--logs DIR] [--no-subscriber] [--fifo PRIO] [--json]``

What is measured: ``python -m wmr run --config C --duration S --json --no-status`` as its own process,
the checkout at ``--tree`` (default: this one) put on PYTHONPATH as the ``wmr`` package, where C is that
tree's embedded configs/sim.yaml (every driver a fake fed by the simulated world, zenoh on
127.0.0.1:7447 with scouting off) with ``loop.rate_hz`` set. Beside it, in another process of the same
tree, ``wmr telemetry --json --robot sim`` subscribes to the robot's telemetry, as an operator's viewer
would (``--no-subscriber``: none). The figures are the run's own (its ``--json`` summary: the runtime's
1 us histograms, each percentile the upper edge of its bin): the tick (wake to the end of publish) and
every stage, the simulated physics between ticks (``sim``, not a cost the robot pays), the wake latency,
overruns (a tick whose work ended after the next deadline) and missed ticks (deadlines skipped). CPU
share: utime + stime of the process (all its threads) and of its loop thread (the main thread) from
/proc/<pid>/stat and /proc/<pid>/task/<pid>/stat, over the wall time between two samples taken 3 s
after the start and 1 s before the end of the motion, in % of one core.

The slowed-down run (``--slow FACTOR``, default 3, at ``--slow-rate``, default 500 Hz; 0: none)
emulates a board FACTOR times slower. ``competitor`` (default): the loop thread is pinned to CPU
``--cpu`` (default the last one; ``loop.realtime.cpu_affinity``, applied to the loop thread only), and
a busy process pinned to the same CPU at SCHED_FIFO 90 takes 1 - 1/FACTOR of it in slices of about
0.1-0.3 ms (spin until its CPU time is that share of the elapsed time, sleep 100 us, again), so the loop
gets 1/FACTOR of the CPU in short slices; the other threads of the process run on the other CPUs.
``cgroup``: the whole process in a cgroup v1 cpu group with cfs_quota_us 1000 (the least the kernel
takes) per cfs_period_us 1000 x FACTOR (root; the group is removed after). docs/benchmarks.md says how close either is to a
slower CPU.

``--base PATH``: the same runs of a second tree (the tree at the start of the issue, a git worktree),
alternated pair by pair (A B, B A, ...; ``--base-first``: B A, A B, ...). ``--latency-seconds S`` (default 10; 0 skips it): the wake
latency of the bare scheduler at each rate, and cyclictest's when it is on PATH (bench/loop_latency.py),
for reference.

Targets (issue 15), for the tree under test: at 1 kHz tick p99 <= 2 x p50, p99.9 <= 3 x p50 and zero
overruns over the run; the slowed-down run at 500 Hz: zero overruns. Other rates are information.
Output (bench/common.py): tables on stdout, or with ``--json`` one JSON object on stdout and the
verdict on stderr. Exit 0 when the targets are met, else 1.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import yaml

# The helpers every benchmark shares: an import list, not logic.
from bench.common import emit_json, environment, environment_line, parse_rates, print_table, verdict

TARGET_RATE_HZ = 1000.0
P99_RATIO = 2.0
P99_9_RATIO = 3.0
STAGES = ("read", "estimate", "reference", "control", "safety", "write", "publish")
CGROUP_ROOT = Path("/sys/fs/cgroup/cpu")
COMPETITOR_PRIORITY = 90
COMPETITOR_GAP_S = 100e-6
CLK_TCK = os.sysconf("SC_CLK_TCK")
HERE = Path(__file__).resolve().parent.parent

# The busy competitor: SCHED_FIFO on one CPU, spinning until its CPU time is SHARE of the elapsed time.
COMPETITOR = """
import os, sys, time
share, gap, prio = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
clock, cpu = time.monotonic_ns, time.process_time_ns
t0, c0 = clock(), cpu()
while True:
    time.sleep(gap)
    while cpu() - c0 < share * (clock() - t0):
        pass
"""


def link_tree(tree: Path, into: Path) -> Path:
    """A directory whose ``wmr`` package is ``tree`` (its top-level folders, as pyproject.toml maps them)."""
    pkg = into / "wmr"
    pkg.mkdir(parents=True)
    for d in ("configs", "control", "drivers", "runtime"):
        (pkg / d).symlink_to(tree / d)
    for f in ("__init__.py", "__main__.py"):
        (pkg / f).symlink_to(tree / "wmr" / f)
    return into


def write_config(tree: Path, rate_hz: float, cpu: int | None, out: Path, fifo: int = 0) -> Path:
    """The tree's embedded sim config with loop.rate_hz (and the loop thread's CPU, and with ``fifo``
    the loop's SCHED_FIFO priority: the robot's deployment setting) set."""
    cfg = yaml.safe_load((tree / "configs" / "sim.yaml").read_text(encoding="utf-8"))
    cfg["loop"]["rate_hz"] = rate_hz
    if cpu is not None:
        cfg["loop"]["realtime"]["cpu_affinity"] = [cpu]
    if fifo:
        cfg["loop"]["realtime"]["sched_fifo_priority"] = fifo
    out.write_text(yaml.safe_dump(cfg), encoding="utf-8")
    return out


def cpu_ticks(pid: int) -> tuple[int, int] | None:
    """utime + stime (clock ticks) of the process and of its main thread, None once it is gone."""
    try:
        proc = Path(f"/proc/{pid}/stat").read_text()
        main = Path(f"/proc/{pid}/task/{pid}/stat").read_text()
    except OSError:
        return None

    def used(stat: str) -> int:
        fields = stat.rsplit(")", 1)[1].split()
        return int(fields[11]) + int(fields[12])  # utime, stime (fields 14 and 15)

    return used(proc), used(main)


@contextlib.contextmanager
def competitor(cpu: int, factor: float) -> Iterator[dict[str, Any]]:
    """A SCHED_FIFO busy process on ``cpu`` taking 1 - 1/factor of it (stopped after)."""
    share = 1.0 - 1.0 / factor
    p = subprocess.Popen(
        ["taskset", "-c", str(cpu), sys.executable, "-c", COMPETITOR, str(share), str(COMPETITOR_GAP_S),
         str(COMPETITOR_PRIORITY)],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    time.sleep(0.3)
    if p.poll() is not None:
        err = p.stderr.read().decode() if p.stderr else ""
        raise RuntimeError(
            f"the competitor did not start (SCHED_FIFO needs root or CAP_SYS_NICE): {err.strip()}"
        )
    t0, c0 = time.monotonic(), cpu_ticks(p.pid)
    info: dict[str, Any] = {"method": "competitor", "cpu": cpu, "share": round(share, 4)}
    try:
        yield info
    finally:
        c1, t1 = cpu_ticks(p.pid), time.monotonic()
        if c0 and c1:
            info["measured_share"] = round((c1[0] - c0[0]) / CLK_TCK / (t1 - t0), 3)
        p.send_signal(signal.SIGTERM)
        p.wait(5)


@contextlib.contextmanager
def cfs_quota(factor: float) -> Iterator[dict[str, Any]]:
    """A cgroup v1 cpu group, cfs_quota_us 1000 (the kernel's least) per cfs_period_us 1000 x factor."""
    group = CGROUP_ROOT / f"wmr-tick-tail-{os.getpid()}"
    quota = 1000
    period = round(quota * factor)
    group.mkdir()
    info: dict[str, Any] = {
        "method": "cgroup",
        "cfs_period_us": period,
        "cfs_quota_us": quota,
        "group": str(group),
    }
    try:
        (group / "cpu.cfs_period_us").write_text(str(period))
        (group / "cpu.cfs_quota_us").write_text(str(quota))
        yield info
    finally:
        for pid in (group / "cgroup.procs").read_text().split():  # left over: back to the root group
            with contextlib.suppress(OSError):
                (CGROUP_ROOT / "cgroup.procs").write_text(pid)
        stat = (group / "cpu.stat").read_text().split()
        info["cpu_stat"] = dict(zip(stat[::2], map(int, stat[1::2]), strict=True))
        group.rmdir()


def run_once(
    tree: Path,
    label: str,
    rate_hz: float,
    seconds: float,
    slow: dict[str, Any] | None,
    subscriber: bool,
    logs: Path | None = None,
    fifo: int = 0,
) -> dict[str, Any]:
    """One ``wmr run`` of ``tree`` at ``rate_hz`` for ``seconds``; its figures (``logs``: its stderr kept there)."""
    with tempfile.TemporaryDirectory(prefix="wmr-tick-tail-") as d:
        tmp = Path(d)
        env = {**os.environ, "PYTHONPATH": str(link_tree(tree, tmp / "path"))}
        env.pop("NOTIFY_SOCKET", None)
        cpu = slow["cpu"] if slow is not None and slow["method"] == "competitor" else None
        cfg = write_config(tree, rate_hz, cpu, tmp / "sim.yaml", fifo)
        wmr = [sys.executable, "-m", "wmr"]
        out, err = (tmp / "run.json").open("w"), (tmp / "run.err").open("w")
        run = subprocess.Popen(
            [*wmr, "run", "--config", str(cfg), "--duration", str(seconds), "--json", "--no-status"],
            cwd=tmp, env=env, stdin=subprocess.DEVNULL, stdout=out, stderr=err,
        )  # fmt: skip
        if slow is not None and slow["method"] == "cgroup":
            Path(slow["group"], "cgroup.procs").write_text(str(run.pid))
        sub = None
        sub_out = (tmp / "sub.out").open("w")
        if subscriber:
            sub = subprocess.Popen(
                [*wmr, "telemetry", "--json", "--robot", "sim", "--duration", str(seconds + 30)],
                cwd=tmp, env=env, stdin=subprocess.DEVNULL, stdout=sub_out, stderr=subprocess.DEVNULL,
            )  # fmt: skip
        share = _cpu_share(run, tmp / "run.err", seconds)
        rc = run.wait()
        if sub is not None:
            sub.send_signal(signal.SIGINT)
            try:
                sub.wait(10)
            except subprocess.TimeoutExpired:
                sub.kill()
                sub.wait()
        out.close()
        err.close()
        sub_out.close()
        text = (tmp / "run.json").read_text()
        if rc != 0 or not text.strip():
            raise RuntimeError(f"wmr run ({label}) exited {rc}: {(tmp / 'run.err').read_text()[-2000:]}")
        if logs is not None:
            logs.mkdir(parents=True, exist_ok=True)
            name = f"{label}-{rate_hz:g}hz{'-slow' if slow is not None else ''}-{time.strftime('%H%M%S')}.err"
            shutil.copy(tmp / "run.err", logs / name)
        summary = json.loads(text)
        samples = sum(
            1 for line in (tmp / "sub.out").read_text().splitlines() if '"wmr.telemetry.state/' in line
        )
        warnings = sum(
            1 for line in (tmp / "run.err").read_text().splitlines() if line.startswith("level=warn")
        )
    loop = summary["loop"]
    return {
        "tree": label,
        "rate_hz": rate_hz,
        "seconds": seconds,
        "slow": slow,
        "ticks": loop["ticks"],
        "tick": loop["tick_compute"],
        "stages": loop["stages"],
        "sim": loop["sim_plant"],
        "wake": loop["wake_latency"],
        "overruns": loop["overruns"],
        "missed_ticks": loop["missed_ticks"],
        "max_overrun_streak": loop["max_overrun_streak"],
        "cpu": share,
        "subscriber_samples": samples if subscriber else None,
        "warnings": warnings,
        "reason": summary["reason"],
        "budget": summary["budget"],
        "safety_state": (summary.get("safety") or {}).get("state"),
    }


def _cpu_share(run: subprocess.Popen[bytes], err: Path, seconds: float) -> dict[str, float | None]:
    """% of one core used by the process and by its loop thread, from 3 s into the motion to 1 s before its end."""
    deadline = time.monotonic() + 60.0
    while "event=safety state=RUN" not in err.read_text() and run.poll() is None:
        if time.monotonic() > deadline:
            break
        time.sleep(0.05)
    start = min(3.0, seconds / 4)
    time.sleep(start)
    t0, c0 = time.monotonic(), cpu_ticks(run.pid)
    time.sleep(max(0.5, seconds - start - 1.0))
    t1, c1 = time.monotonic(), cpu_ticks(run.pid)
    if c0 is None or c1 is None or run.poll() is not None:
        return {"process_pct": None, "loop_thread_pct": None, "window_s": None}
    wall = t1 - t0
    return {
        "process_pct": round(100.0 * (c1[0] - c0[0]) / CLK_TCK / wall, 1),
        "loop_thread_pct": round(100.0 * (c1[1] - c0[1]) / CLK_TCK / wall, 1),
        "window_s": round(wall, 2),
    }


def judge(run: dict[str, Any]) -> tuple[bool | None, list[str]]:
    """The issue's targets for one run: None when the run has none (information)."""
    t = run["tick"]
    fails = []
    if run["slow"] is not None:
        if run["overruns"]:
            fails.append(f"{run['overruns']} overruns")
        return not fails, fails
    if run["rate_hz"] != TARGET_RATE_HZ:
        return None, []
    if t["p99_us"] > P99_RATIO * t["p50_us"]:
        fails.append(f"p99 {t['p99_us']:.0f} > {P99_RATIO:g} x p50 {t['p50_us']:.0f} us")
    if t["p99_9_us"] > P99_9_RATIO * t["p50_us"]:
        fails.append(f"p99.9 {t['p99_9_us']:.0f} > {P99_9_RATIO:g} x p50 {t['p50_us']:.0f} us")
    if run["overruns"]:
        fails.append(f"{run['overruns']} overruns")
    return not fails, fails


def latency_reference(rates: Sequence[float], seconds: int) -> list[dict[str, Any]]:
    """The bare scheduler's wake latency (and cyclictest's, when on PATH) at each rate."""
    from bench.loop_latency import measure_cyclictest, measure_ours, prepare

    setup = prepare(False, True, None)
    exe = shutil.which("cyclictest")
    out = []
    for rate in rates:
        row: dict[str, Any] = {
            "rate_hz": rate,
            "seconds": seconds,
            "ours": measure_ours(rate, seconds, setup),
        }
        row["cyclictest"] = measure_cyclictest(exe, rate, seconds, setup) if exe else None
        out.append(row)
    return out


def plan(args: argparse.Namespace, rates: Sequence[float]) -> list[tuple[float, bool]]:
    """(rate, slowed) of every configuration to run."""
    configs = [(r, False) for r in rates]
    if args.slow:
        configs.append((args.slow_rate, True))
    return configs


def run_all(args: argparse.Namespace, rates: Sequence[float]) -> dict[str, Any]:
    trees = [("tree", Path(args.tree).resolve())]
    if args.base:
        trees.append(("base", Path(args.base).resolve()))
    runs = []
    logs = Path(args.logs) if args.logs else None
    for rate, slowed in plan(args, rates):
        for i in range(args.pairs):
            order = trees if (i + args.base_first) % 2 == 0 else trees[::-1]
            for label, path in order:
                if not slowed:
                    runs.append(
                        run_once(
                            path, label, rate, args.duration, None, not args.no_subscriber, logs, args.fifo
                        )
                    )
                    continue
                ctx = (
                    competitor(args.cpu, args.slow)
                    if args.slow_method == "competitor"
                    else cfs_quota(args.slow)
                )
                with ctx as slow:
                    slow["factor"] = args.slow
                    run = run_once(
                        path, label, rate, args.duration, slow, not args.no_subscriber, logs, args.fifo
                    )
                run["slow"] = dict(slow)
                runs.append(run)
    for r in runs:
        r["target_met"], r["failures"] = judge(r)
    judged = [r["target_met"] for r in runs if r["tree"] == "tree" and r["target_met"] is not None]
    latency = latency_reference(sorted({r for r, _ in plan(args, rates)}), args.latency_seconds) if (
        args.latency_seconds > 0) else []  # fmt: skip
    return {
        "benchmark": "tick_tail",
        "trees": {label: str(path) for label, path in trees},
        "duration_s": args.duration,
        "subscriber": not args.no_subscriber,
        "runs": runs,
        "latency_reference": latency,
        "targets": {"rate_hz": TARGET_RATE_HZ, "tick_p99_over_p50_max": P99_RATIO,
                    "tick_p99_9_over_p50_max": P99_9_RATIO, "overruns_max": 0, "slowed_overruns_max": 0},
        "target_met": bool(judged) and all(judged),
        "load_before": os.getloadavg(),
        **environment(),
        "date_utc": datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S"),
    }  # fmt: skip


def _name(r: dict[str, Any]) -> str:
    slow = f", {r['slow']['factor']:g}x slower ({r['slow']['method']})" if r["slow"] else ""
    return f"{r['tree']} {r['rate_hz']:g} Hz{slow}"


def print_report(res: dict[str, Any]) -> None:
    for label, path in res["trees"].items():
        print(f"{label}: {path}")
    print()
    for r in res["runs"]:
        cpu = r["cpu"]
        print(
            f"{_name(r)}: {r['ticks']} ticks in {r['seconds']:g} s, overruns {r['overruns']}, missed ticks "
            f"{r['missed_ticks']}, CPU {cpu['process_pct']} % of a core (loop thread {cpu['loop_thread_pct']} %), "
            f"telemetry samples received {r['subscriber_samples']}, stop: {r['reason']}"
        )
        rows: list[tuple[object, ...]] = []
        for name, h in [("tick", r["tick"]), *((f"  {s}", r["stages"][s]) for s in STAGES), ("sim (apart)", r["sim"]),
                        ("wake latency", r["wake"])]:  # fmt: skip
            rows.append(
                (name, h.get("p50_us"), h.get("p99_us"), h.get("p99_9_us"), h.get("max_us"), h.get("mean_us"))
            )
        print_table(["us", "p50", "p99", "p99.9", "max", "mean"], rows)
        print()
    rows = []
    for r in res["runs"]:
        t = r["tick"]
        met = {True: "MET", False: "MISSED", None: "info"}[r["target_met"]]
        rows.append(
            (_name(r), t["p50_us"], t["p99_us"], t["p99_9_us"], t["max_us"],
             round(t["p99_us"] / t["p50_us"], 2), round(t["p99_9_us"] / t["p50_us"], 2), r["overruns"],
             r["missed_ticks"], r["wake"]["p99_us"], r["cpu"]["process_pct"], r["cpu"]["loop_thread_pct"], met)
        )  # fmt: skip
    print_table(
        ["run", "p50", "p99", "p99.9", "max", "p99/p50", "p99.9/p50", "overruns", "missed", "wake p99", "cpu %",
         "loop %", "target"],
        rows,
    )  # fmt: skip
    for row in res["latency_reference"]:
        o, c = row["ours"], row["cyclictest"]
        ct = f"; cyclictest p50 {c['p50_us']:.0f}, p99 {c['p99_us']:.0f}, p99.9 {c['p99_9_us']:.0f} us" if c else (
            "; cyclictest not on PATH")  # fmt: skip
        print(
            f"bare scheduler wake latency at {row['rate_hz']:g} Hz ({row['seconds']} s): p50 {o['p50_us']:.0f}, "
            f"p99 {o['p99_us']:.0f}, p99.9 {o['p99_9_us']:.0f} us{ct}"
        )
    print(f"load average before: {' '.join(f'{x:.2f}' for x in res['load_before'])}; {environment_line(res)}")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.tick_tail", description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of motion per run (default 60)")
    ap.add_argument("--rates", default="1000,500", help="comma-separated loop rates in Hz (default 1000,500)")
    ap.add_argument("--slow", type=float, default=3.0, help="slowed-down run: FACTOR times slower (0: none)")
    ap.add_argument(
        "--slow-rate", type=float, default=500.0, help="rate of the slowed-down run (default 500)"
    )
    ap.add_argument("--slow-method", choices=("competitor", "cgroup"), default="competitor")
    ap.add_argument(
        "--cpu", type=int, default=(os.cpu_count() or 1) - 1, help="CPU of the slowed loop thread"
    )
    ap.add_argument("--tree", default=str(HERE), help="checkout to run (default: this one)")
    ap.add_argument("--base", default=None, help="a second checkout run alternately (before/after)")
    ap.add_argument(
        "--base-first", action="store_true", help="each pair starts with --base (A/B order swapped)"
    )
    ap.add_argument("--pairs", type=int, default=1, help="runs of each tree per configuration (default 1)")
    ap.add_argument("--latency-seconds", type=int, default=10, help="bare wake-latency reference (0: skip)")
    ap.add_argument(
        "--logs", default=None, metavar="DIR", help="keep each run's stderr (its log lines) in DIR"
    )
    ap.add_argument("--no-subscriber", action="store_true", help="no telemetry subscriber process")
    ap.add_argument(
        "--fifo", type=int, default=0, metavar="PRIO",
        help="run the loop under SCHED_FIFO at PRIO (loop.realtime.sched_fifo_priority, as on the robot; root)",
    )  # fmt: skip
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the tables")
    args = ap.parse_args(argv)
    rates = parse_rates(ap, args.rates)
    if any(not 10.0 <= r <= 2000.0 for r in [*rates, args.slow_rate]):
        ap.error("rates must be between 10 and 2000 Hz (loop.rate_hz's range)")
    if not args.duration >= 2.0:
        ap.error("--duration must be >= 2")
    if args.slow and args.slow <= 1.0:
        ap.error("--slow must be > 1 (or 0: no slowed-down run)")
    if args.pairs < 1:
        ap.error("--pairs must be >= 1")
    for t in [args.tree, *([args.base] if args.base else [])]:
        if not (Path(t) / "runtime" / "loop" / "runtime.py").is_file():
            ap.error(f"{t}: not a wmr-runtime checkout")
    res = run_all(args, rates)
    if args.json:
        emit_json(res)
    else:
        print_report(res)
    parts = []
    for r in res["runs"]:
        if r["tree"] == "tree" and r["target_met"] is not None:
            parts.append(f"{_name(r)}: {'met' if r['target_met'] else '; '.join(r['failures'])}")
    targets = (f"targets: at {TARGET_RATE_HZ:g} Hz p99 <= {P99_RATIO:g}x p50, p99.9 <= {P99_9_RATIO:g}x p50, "
               "0 overruns; slowed-down: 0 overruns")  # fmt: skip
    return verdict(res["target_met"], f"{'; '.join(parts)} ({targets})", json_mode=args.json)


if __name__ == "__main__":
    sys.exit(main())
