"""Replay speed: how much faster than real time ``wmr replay`` runs a recording of the emulated robot.

Usage: ``python -m bench.replay [--seconds S] [--repeats N] [--json]``

What is measured: the kept recording tests/data/emulated-2s.mcap, and a fresh recording of the
emulated robot (configs/sim.yaml with ``sim.devices: emulated``: the real CiA 402, StarGazer,
WitMotion and sensor-board drivers against device emulators; telemetry off) of ``--seconds`` of
motion (default 10), each replayed ``--repeats`` times (default 3) by ``wmr.runtime.record.replay.Replayer``
as fast as possible, with every output compared. Reading the file and building the configuration
are timed apart. Two figures per replay, best of the repeats:

- loop: recorded seconds / wall seconds of the loop's ticks (tick 0 to the last tick, comparisons
  of the outputs included); what the factor tends to for long recordings;
- end to end: recorded seconds / wall seconds of the whole replay (the runtime built, drivers
  opened with their start-up conversation served, the loop, shutdown, the stream comparisons).

Target: loop >= 20x real time for both recordings, and every replay identical. Output
(bench/common.py): a table on stdout, or with ``--json`` one JSON object on stdout and the verdict on
stderr. Exit 0 when the target is met, else 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from wmr.runtime.record.reader import read_recording
from wmr.runtime.record.replay import Replayer
from wmr.runtime.record.replay_config import replay_config

from bench.common import emit_json, json_header, print_table, verdict

TARGET_SPEED = 20.0
KEPT = Path(__file__).resolve().parents[1] / "tests" / "data" / "emulated-2s.mcap"


def record_emulated(path: Path, seconds: float) -> dict[str, Any]:
    """A fresh recording of the emulated robot (what ``python -m wmr.runtime.cli.replay --make-test-data`` does)."""
    from wmr.runtime.config.runtime_config import emulated_devices, load_config
    from wmr.runtime.loop.runtime import Runtime
    from wmr.runtime.loop.sdnotify import SdNotifier
    from wmr.runtime.record.recorder import start_recording
    from wmr.runtime.telemetry.config import TelemetryConfig

    cfg = load_config()
    assert cfg.sim is not None
    cfg = dataclasses.replace(emulated_devices(cfg), telemetry=TelemetryConfig())
    rec = start_recording(path, cfg)
    Runtime(cfg, rec.ports(notifier=SdNotifier(None))).run(seconds)
    return dataclasses.asdict(rec.close())


def measure(path: Path, repeats: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    rec = read_recording(path)
    t1 = time.perf_counter()
    cfg = replay_config(rec)
    t2 = time.perf_counter()
    runs = []
    for _ in range(repeats):
        r = Replayer(rec, cfg).run()
        runs.append(
            {
                "identical": r.identical,
                "recorded_s": r.recorded_s,
                "loop_s": r.loop_wall_s,
                "total_s": r.wall_s,
                "loop_speed": r.recorded_s / r.loop_wall_s,
                "total_speed": r.recorded_s / r.wall_s,
            }
        )
    return {
        "file": str(path),
        "bytes": path.stat().st_size,
        "ticks": len(rec.ticks),
        "messages": rec.messages,
        "read_s": round(t1 - t0, 4),
        "config_s": round(t2 - t1, 4),
        "runs": runs,
        "identical": all(x["identical"] for x in runs),
        "best_loop_speed": max(x["loop_speed"] for x in runs),
        "best_total_speed": max(x["total_speed"] for x in runs),
        "median_loop_speed": sorted(x["loop_speed"] for x in runs)[len(runs) // 2],
    }


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.replay", description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=10.0, help="seconds of motion of the fresh recording")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    results = []
    if KEPT.is_file():
        results.append(measure(KEPT, args.repeats))
    with tempfile.TemporaryDirectory() as d:
        fresh = Path(d) / "fresh.mcap"
        rec_summary = record_emulated(fresh, args.seconds)
        results.append(measure(fresh, args.repeats))
    met = all(r["identical"] and r["best_loop_speed"] >= TARGET_SPEED for r in results)
    worst = min(r["best_loop_speed"] for r in results)
    if args.json:
        emit_json(
            {
                **json_header("replay"),
                "target_speed": TARGET_SPEED,
                "fresh_recording": rec_summary,
                "results": results,
                "target_met": met,
            }
        )
    else:
        rows = []
        for r in results:
            rows.append(
                [
                    Path(r["file"]).name,
                    r["ticks"],
                    r["bytes"],
                    r["read_s"],
                    r["config_s"],
                    f"{r['best_loop_speed']:.1f}x",
                    f"{r['median_loop_speed']:.1f}x",
                    f"{r['best_total_speed']:.1f}x",
                    r["identical"],
                ]
            )
        print_table(
            [
                "recording",
                "ticks",
                "bytes",
                "read (s)",
                "config (s)",
                "loop best",
                "loop median",
                "end to end best",
                "identical",
            ],
            rows,
        )
    msg = f"slowest recording replays at {worst:.1f}x real time (loop, best of {args.repeats})"
    return verdict(met, msg, json_mode=args.json)


if __name__ == "__main__":
    sys.exit(main())
