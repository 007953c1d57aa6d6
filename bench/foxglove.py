"""What the Foxglove channels (issue 14) add to a tick, piece by piece, on the loop's thread and off it.

Usage: ``python -m bench.foxglove [--calls N] [--json]``

What is measured (each call timed with ``time.perf_counter_ns``, the garbage collector off as on the
loop's hot path, ``--calls`` calls each, default 20 000), on the state of a real runtime: the embedded
configs/sim.yaml (fake drivers, ESO-ASMC on the paper's circle, telemetry off) run for 0.5 s, then
its objects reused:

1. ``wmr run --record``'s loop side (runtime/record/foxglove_channels.py ``FoxgloveTap.on_tick``): a tick
   that queues the samples' values (the tick's record, runtime/telemetry/tick_record.py), and a tick that
   does not (the countdown only: 9 of 10 at a 500 Hz loop and 50 Hz);
2. the telemetry stage's additions: the state sample's ``proximity`` block from the drivers
   (``drivers_proximity``, on each published tick) and the scene (``path_ahead`` + ``scene_sample``,
   once a second; the zenoh put not included);
3. off the loop: the recorder's writer thread building the samples of one queued item, mapping and
   encoding them into the Foxglove messages and writing them to an MCAP writer in memory (``FoxgloveWriter.handle``), and
   the live bridge's mapping of one received state sample (``FleetMapper.map``, JSON as received).

The per-tick figure spreads each cost over the ticks it happens on: (queueing tick + proximity) / 10 +
quiet tick x 9 / 10 + scene / 500, for a 500 Hz loop at the default 50 Hz telemetry rate, from the
medians (a shared machine's preemptions land in the p99 and the mean: both are reported). Target: at
most 5 us a tick on average, and a publishing tick's additions at most 30 us (median). Output (bench/common.py): a table on
stdout, or with ``--json`` one JSON object on stdout and the verdict on stderr. Exit 0 when met.
"""

from __future__ import annotations

import argparse
import gc
import io
import json
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

from wmr.runtime.config.runtime_config import load_config
from wmr.runtime.foxglove.messages import FleetMapper
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.ports import robot_ports
from wmr.runtime.record.foxglove_channels import FoxgloveTap, FoxgloveWriter
from wmr.runtime.telemetry.scene import cones, drivers_proximity, path_ahead, scene_sample
from wmr.runtime.telemetry.schema import dumps
from wmr.runtime.telemetry.tick_record import samples

from bench.common import (
    TimingStats,
    emit_json,
    environment_line,
    json_header,
    print_table,
    timing_stats,
    verdict,
)


def timed(fn: Callable[[], object], calls: int) -> TimingStats:
    out = []
    clock = time.perf_counter_ns
    for _ in range(calls):
        t0 = clock()
        fn()
        out.append(clock() - t0)
    return timing_stats(out)


def a_runtime() -> Runtime:
    cfg = load_config(None)
    cfg = replace(cfg, telemetry=replace(cfg.telemetry, enabled=False))
    rt = Runtime(cfg, robot_ports(cfg))
    rt.run(0.5)
    return rt


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.foxglove", description=__doc__.split("\n\n")[0])
    ap.add_argument("--calls", type=int, default=20_000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rt = a_runtime()
    cfg = rt.cfg
    ds = rt.drivers
    assert ds is not None and rt.safety is not None
    q: deque[tuple[Any, ...]] = deque()
    tap = FoxgloveTap(q, 1 << 30, cfg)
    tap.on_tick_start(rt, 1.0)
    tap._next_refresh = float("inf")  # the scene is timed on its own (below)
    k = 0

    def queueing_tick() -> None:
        nonlocal k
        k += 1
        tap._countdown = 1
        tap.on_tick(k, k * 0.002, 0.1, 0.2, "RUN")
        if len(q) > 1000:
            q.clear()

    def quiet_tick() -> None:
        tap._countdown = 5
        tap.on_tick(k, 0.0, 0.1, 0.2, "RUN")

    ring, det = cones(ds)
    model = cfg.model
    view = (rt.trajectory, rt.safety.scaler.tau)

    def scene() -> None:
        scene_sample(
            robot=cfg.robot_id,
            t_s=1.0,
            half_track_m=model.half_track_m,
            wheel_radius_m=model.wheel_radius_m,
            sensors=ring,
            detector=det,
            path=path_ahead(*view),
        )

    queueing_tick()
    item = q[-1]
    item_with_scene = (*item[:5], scene_sample(
        robot=cfg.robot_id, t_s=1.0, half_track_m=model.half_track_m, wheel_radius_m=model.wheel_radius_m,
        sensors=ring, detector=det, path=path_ahead(*view),
    ))  # fmt: skip
    from mcap.writer import Writer

    buf = io.BytesIO()
    w = Writer(buf)
    w.start()
    fw = FoxgloveWriter(w, cfg.robot_id)
    fw.handle(item_with_scene, 1)
    n = 0

    def write_item() -> None:
        nonlocal n
        n += 1
        fw.handle(item, n * 20_000_000)

    state_json = json.loads(dumps(samples(cfg.robot_id, item[4])[0])[0])
    fleet = FleetMapper()
    m = 0

    def bridge_map() -> None:
        nonlocal m
        m += 1
        fleet.map("state", "sim", state_json, m)

    gc.collect()
    gc.disable()
    try:
        calls = args.calls
        res = {
            "record_queueing_tick": timed(queueing_tick, calls),
            "record_quiet_tick": timed(quiet_tick, calls),
            "telemetry_proximity": timed(lambda: drivers_proximity(ds, 0.8), calls),
            "telemetry_scene": timed(scene, max(1, calls // 10)),
            "writer_item": timed(write_item, max(1, calls // 4)),
            "bridge_state": timed(bridge_map, max(1, calls // 4)),
        }
    finally:
        gc.enable()
    every = tap.every
    loop_hz = cfg.loop.rate_hz

    def spread(stat: str) -> float:
        r: dict[str, dict[str, float]] = {k: {s: float(v) for s, v in t.items()} for k, t in res.items()}  # type: ignore[arg-type]
        return (
            (r["record_queueing_tick"][stat] + r["telemetry_proximity"][stat]) / every
            + r["record_quiet_tick"][stat] * (every - 1) / every
            + r["telemetry_scene"][stat] / loop_hz
        )

    per_tick = spread("median_us")
    publishing = res["record_queueing_tick"]["median_us"] + res["telemetry_proximity"]["median_us"]
    met = per_tick <= 5.0 and publishing <= 30.0
    message = (
        f"{per_tick:.2f} us a tick on average (medians; every {every}th tick publishes at {loop_hz:g} Hz), "
        f"a publishing tick +{publishing:.1f} us (median; targets 5 us and 30 us)"
    )
    if args.json:
        out = {**json_header("foxglove"), "results": res, "per_tick_us": per_tick, "every": every}
        emit_json({**out, "per_tick_mean_us": spread("mean_us")})
    else:
        print_table(
            ["what", "median us", "p90 us", "p99 us", "mean us", "calls"],
            [
                [name, r["median_us"], r["p90_us"], r["p99_us"], r["mean_us"], r["steps"]]
                for name, r in res.items()
            ],
        )
        print(environment_line(json_header("foxglove")))
    return verdict(met, message, json_mode=args.json)


if __name__ == "__main__":
    sys.exit(main())
