"""Planning a 10 000-point path off the loop: the runtime's tick p99 with paths arriving, side by side with none.

Usage: ``python -m bench.paths [--seconds S] [--repeats N] [--points P] [--json]``

What is measured: the real loop, ``Runtime(cfg, robot_ports(cfg, notifier=SdNotifier(None))).run(S)``
(runtime/loop/runtime.py) in real time (not virtual), on the embedded configs/sim.yaml at 1 kHz with
its trajectory replaced by ``Hold()`` (the robot waits at the origin heading +x) and telemetry off, in
two arms, alternated (a b, b a, a b, ...) over ``--repeats`` pairs of runs:

* ``none``: nothing but the loop;
* ``paths``: a second thread, standing in for zenoh's command thread, which 1 s after the loop is
  enabled and then every 2 s builds a ``--points``-point path near the robot (a gentle sine
  ``(0.3 + 0.05 i, 0.2 sin(0.02 i))`` in the frame of the reference where the path takes over, i.e.
  starting 0.3 m ahead of it), calls ``runtime.paths.prepare(json_text)`` (the real parsing, checks and
  planning, off the loop) and puts the result into the loop's command box exactly as the zenoh handler
  does (``runtime.commands.put("path", args, source="bench", payload=plan)``), then waits for the
  loop's answer (``runtime.commands.wait``). Refusals (by ``prepare`` or by the loop) are counted and
  their reasons printed; none are expected. The time ``prepare`` takes is the planning time; building
  the JSON text (the sender's work, another process in real life) is timed apart.

The figures are the loop's own 1 us histograms (runtime/loop/timing.py), merged over an arm's runs:
the tick (wake to the end of publish) p50/p99/p99.9/max and each stage's p99, plus overruns, missed
ticks and the wake latency (the GIL a planning thread holds delays the loop's wake, which the tick
figures do not include).

Target ("within noise"): the ``paths`` arm's tick p99 <= the ``none`` arm's tick p99 x 1.10 + 20 us,
with every path sent accepted. Output (bench/common.py): a table on stdout, or with ``--json`` one JSON
object on stdout and the verdict on stderr. Exit 0 when the target is met, else 1.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from typing import Any

import numpy as np
from wmr.control.trajectories import Hold
from wmr.runtime.config.runtime_config import RuntimeConfig, load_config
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.loop.sdnotify import SdNotifier
from wmr.runtime.loop.timing import STAGES, Histogram
from wmr.runtime.ports import robot_ports
from wmr.runtime.telemetry.config import TelemetryConfig

# The helpers every benchmark shares: an import list, not logic.
from bench.common import emit_json, environment, environment_line, print_table, timing_stats, verdict

RATE_HZ = 1000.0
ARMS = ("none", "paths")
FIRST_PATH_S = 1.0  # after the loop is enabled
PATH_EVERY_S = 2.0
AHEAD_M = 0.3
STEP_M = 0.05
AMPLITUDE_M = 0.2
PHASE_PER_POINT = 0.02
ANSWER_TIMEOUT_S = 2.0
NOISE_FACTOR = 1.10
NOISE_US = 20.0


def bench_config() -> RuntimeConfig:
    """configs/sim.yaml at 1 kHz, holding at the origin, telemetry off."""
    cfg = load_config()
    return replace(
        cfg, loop=replace(cfg.loop, rate_hz=RATE_HZ), telemetry=TelemetryConfig(), trajectory=Hold()
    )


def local_points(n: int) -> np.ndarray:
    """The path in the frame of the reference where it takes over: a gentle sine from 0.3 m ahead."""
    i = np.arange(n, dtype=float)
    return np.column_stack((AHEAD_M + STEP_M * i, AMPLITUDE_M * np.sin(PHASE_PER_POINT * i)))


@dataclass
class PathSender:
    """The command thread: a path every PATH_EVERY_S, planned off the loop, put into its command box."""

    runtime: Runtime
    local: np.ndarray
    stop: threading.Event = field(default_factory=threading.Event)
    sent: int = 0
    accepted: int = 0
    unanswered: int = 0
    refusals: list[str] = field(default_factory=list)
    plan_ns: list[int] = field(default_factory=list)
    build_ns: list[int] = field(default_factory=list)

    def run(self) -> None:
        rt = self.runtime
        while rt.paths.view is None:  # set when the loop is enabled (after start-up)
            if self.stop.wait(0.01):
                return
        due = time.monotonic() + FIRST_PATH_S
        while not self.stop.wait(max(0.0, due - time.monotonic())):
            due += PATH_EVERY_S
            self.send_one()

    def path_text(self) -> str:
        """The path as a planner would send it, anchored where it will take over (splice_lead_s ahead)."""
        view = self.runtime.paths.view
        assert view is not None
        trajectory, tau = view()[:2]
        ref = trajectory.sample(tau + self.runtime.cfg.paths.splice_lead_s)
        c, s = math.cos(ref.phi_rad), math.sin(ref.phi_rad)
        pts = self.local @ np.array([[c, s], [-s, c]]) + np.array([ref.x_m, ref.y_m])
        msg = {"path_id": f"bench-{self.sent}", "frame": "map", "points": np.round(pts, 4).tolist()}
        return json.dumps(msg, separators=(",", ":"))

    def send_one(self) -> None:
        rt = self.runtime
        t0 = time.perf_counter_ns()
        text = self.path_text()
        t1 = time.perf_counter_ns()
        result = rt.paths.prepare(text)
        t2 = time.perf_counter_ns()
        self.build_ns.append(t1 - t0)
        self.plan_ns.append(t2 - t1)
        self.sent += 1
        if isinstance(result, str):
            self.refusals.append(f"prepare: {result}")
            return
        args, plan = result
        token = rt.commands.put("path", args, source="bench", payload=plan)
        if token == 0:
            self.refusals.append("command box full")
            return
        answer = rt.commands.wait(token, ANSWER_TIMEOUT_S)
        if answer is None:
            self.unanswered += 1
        elif answer.accepted:
            self.accepted += 1
        else:
            self.refusals.append(f"loop: {answer.reason}")


@dataclass
class Arm:
    """An arm's runs merged: the loop's histograms and counters, the sender's figures."""

    name: str
    tick: Histogram = field(default_factory=lambda: Histogram("tick_compute"))
    wake: Histogram = field(default_factory=lambda: Histogram("wake_latency"))
    stages: dict[str, Histogram] = field(default_factory=lambda: {n: Histogram(n) for n in STAGES})
    ticks: int = 0
    overruns: int = 0
    missed_ticks: int = 0
    runs: list[dict[str, Any]] = field(default_factory=list)
    sent: int = 0
    accepted: int = 0
    unanswered: int = 0
    refusals: list[str] = field(default_factory=list)
    plan_ns: list[int] = field(default_factory=list)
    build_ns: list[int] = field(default_factory=list)


def measure(arm: Arm, seconds: float, points: int) -> None:
    """One run of the loop for ``seconds``, with the path sender when the arm is ``paths``."""
    cfg = bench_config()
    rt = Runtime(cfg, robot_ports(cfg, notifier=SdNotifier(None)))
    sender = PathSender(rt, local_points(points)) if arm.name == "paths" else None
    thread = threading.Thread(target=sender.run, name="bench-paths", daemon=True) if sender else None
    if thread is not None:
        thread.start()
    try:
        summary = rt.run(seconds)
    finally:
        if sender is not None and thread is not None:
            sender.stop.set()
            thread.join()
    st = summary.stats
    arm.tick.merge(st.tick)
    arm.wake.merge(st.wake)
    for name in STAGES:
        arm.stages[name].merge(st.stages[name])
    arm.ticks += st.ticks
    arm.overruns += st.overruns
    arm.missed_ticks += st.missed_ticks
    run: dict[str, Any] = {
        "ticks": st.ticks,
        "tick": st.tick.summary(),
        "wake_latency": st.wake.summary(),
        "overruns": st.overruns,
        "missed_ticks": st.missed_ticks,
        "stop_reason": summary.reason,
    }
    if sender is not None:
        arm.sent += sender.sent
        arm.accepted += sender.accepted
        arm.unanswered += sender.unanswered
        arm.refusals += sender.refusals
        arm.plan_ns += sender.plan_ns
        arm.build_ns += sender.build_ns
        run.update(sent=sender.sent, accepted=sender.accepted, refusals=sender.refusals)
    arm.runs.append(run)


def _ms(durations_ns: Sequence[int]) -> dict[str, Any]:
    if not durations_ns:
        return {"count": 0}
    t = timing_stats(durations_ns)
    return {
        "count": t["steps"],
        "median_ms": round(t["median_us"] / 1e3, 2),
        "mean_ms": round(t["mean_us"] / 1e3, 2),
        "max_ms": round(max(durations_ns) / 1e6, 2),
    }


def arm_result(arm: Arm) -> dict[str, Any]:
    return {
        "arm": arm.name,
        "runs": arm.runs,
        "ticks": arm.ticks,
        "tick": arm.tick.summary(),
        "stages_p99_us": {n: arm.stages[n].percentile_us(99) for n in STAGES},
        "wake_latency": arm.wake.summary(),
        "overruns": arm.overruns,
        "missed_ticks": arm.missed_ticks,
        "paths_sent": arm.sent,
        "paths_accepted": arm.accepted,
        "paths_unanswered": arm.unanswered,
        "refusals": arm.refusals,
        "planning": _ms(arm.plan_ns),
        "building_json": _ms(arm.build_ns),
    }


def run_all(seconds: float, repeats: int, points: int) -> dict[str, Any]:
    arms = {name: Arm(name) for name in ARMS}
    for r in range(repeats):
        for name in ARMS if r % 2 == 0 else ARMS[::-1]:
            measure(arms[name], seconds, points)
    none, paths = (arm_result(arms[n]) for n in ARMS)
    limit = none["tick"]["p99_us"] * NOISE_FACTOR + NOISE_US
    met = (
        paths["tick"]["p99_us"] <= limit
        and paths["paths_sent"] > 0
        and paths["paths_accepted"] == paths["paths_sent"]
    )
    return {
        "arms": [none, paths],
        "seconds": seconds,
        "repeats": repeats,
        "points": points,
        "rate_hz": RATE_HZ,
        "target": {
            "rule": f"paths tick p99 <= none tick p99 x {NOISE_FACTOR:g} + {NOISE_US:g} us, every path accepted",
            "tick_p99_us_max": round(limit, 1),
        },
        "target_met": met,
        "config": "configs/sim.yaml (embedded), trajectory hold, telemetry off",
        **environment(),
        "date_utc": datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S"),
    }


def _print_report(res: dict[str, Any]) -> None:
    none, paths = res["arms"]
    print(
        f"{res['rate_hz']:g} Hz, {res['repeats']} x {res['seconds']:g} s per arm (alternated), "
        f"{res['points']}-point paths every {PATH_EVERY_S:g} s from {FIRST_PATH_S:g} s in the paths arm"
    )
    rows: list[tuple[object, ...]] = []
    for label, key in (("tick p50_us", "p50_us"), ("tick p99_us", "p99_us"), ("tick p99.9_us", "p99_9_us")):
        rows.append((label, none["tick"][key], paths["tick"][key]))
    rows.append(("tick max_us", none["tick"]["max_us"], paths["tick"]["max_us"]))
    rows.append(("tick mean_us", none["tick"]["mean_us"], paths["tick"]["mean_us"]))
    for name in STAGES:
        rows.append((f"  {name} p99_us", none["stages_p99_us"][name], paths["stages_p99_us"][name]))
    rows.append(("wake p99_us", none["wake_latency"]["p99_us"], paths["wake_latency"]["p99_us"]))
    rows.append(("wake max_us", none["wake_latency"]["max_us"], paths["wake_latency"]["max_us"]))
    rows.append(("ticks", none["ticks"], paths["ticks"]))
    rows.append(("overruns", none["overruns"], paths["overruns"]))
    rows.append(("missed ticks", none["missed_ticks"], paths["missed_ticks"]))
    rows.append(("per-run tick p99_us", _per_run_p99(none), _per_run_p99(paths)))
    print_table(["", "none", "paths"], rows)
    print()
    plan, build = paths["planning"], paths["building_json"]
    print(
        f"paths: {paths['paths_sent']} sent, {paths['paths_accepted']} accepted, "
        f"{len(paths['refusals'])} refused, {paths['paths_unanswered']} unanswered"
    )
    if plan.get("count"):
        print(
            f"planning (prepare, in the thread): median {plan['median_ms']:.1f} ms, "
            f"mean {plan['mean_ms']:.1f} ms, max {plan['max_ms']:.1f} ms; "
            f"building the JSON (sender's side): median {build['median_ms']:.1f} ms"
        )
    for reason in paths["refusals"]:
        print(f"  refused: {reason}")
    print(environment_line(res))


def _per_run_p99(arm: dict[str, Any]) -> str:
    return " ".join(f"{r['tick']['p99_us']:g}" for r in arm["runs"])


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.paths", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="duration of each run in s (default 10)")
    ap.add_argument("--repeats", type=int, default=3, help="runs per arm, alternated (default 3)")
    ap.add_argument("--points", type=int, default=10_000, help="points per path (default 10000)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = ap.parse_args(argv)
    if not args.seconds >= FIRST_PATH_S + 1.0:
        ap.error(f"--seconds must be >= {FIRST_PATH_S + 1.0:g} (the first path comes {FIRST_PATH_S:g} s in)")
    if args.repeats < 1:
        ap.error("--repeats must be >= 1")
    max_points = load_config().paths.max_points
    if not 2 <= args.points <= max_points:
        ap.error(f"--points must be between 2 and paths.max_points = {max_points}")
    res = run_all(args.seconds, args.repeats, args.points)
    if args.json:
        emit_json(res)
    else:
        _print_report(res)
    none, paths = res["arms"]
    msg = (
        f"tick p99 {paths['tick']['p99_us']:g} us with paths vs {none['tick']['p99_us']:g} us without "
        f"(limit {res['target']['tick_p99_us_max']:g} us = x {NOISE_FACTOR:g} + {NOISE_US:g} us); "
        f"{paths['paths_accepted']}/{paths['paths_sent']} paths accepted, "
        f"planning median {paths['planning'].get('median_ms', math.nan):g} ms; "
        f"overruns {none['overruns']} vs {paths['overruns']}"
    )
    return verdict(res["target_met"], msg, json_mode=args.json)


if __name__ == "__main__":
    sys.exit(main())
