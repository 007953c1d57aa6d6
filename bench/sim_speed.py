"""Speed of the closed-loop simulation of the paper scenarios, as a real-time factor.

Usage: ``python -m bench.sim_speed [--duration S] [--repeats N] [--json]``

What is timed: ``wmr.control.simulation.simulate(SimSetup(trajectory, PaperSlip(), duration_s, dt_s=0.001),
controller)`` (1 kHz controller rate, RK4 plant with 1 ms substeps, signal recording and metrics
included) for PAPER_LINE and PAPER_CIRCLE with the asmc, eso-asmc (two LinearEso(20.0)) and pi
controllers. Each run is repeated ``--repeats`` times (default 3) with a fresh controller and the best
wall time (time.perf_counter) is kept; real-time factor = simulated seconds / wall seconds.

Output (bench/common.py): a table on stdout, or with ``--json`` one JSON object on stdout and the
verdict on stderr. Exit 0 when every run is at least 50x faster than real time, else 1.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

from wmr.control.asmc import AsmcController
from wmr.control.controller import TrackingController
from wmr.control.eso import LinearEso
from wmr.control.pi import PiController
from wmr.control.simulation import SimSetup, simulate
from wmr.control.slip import PaperSlip
from wmr.control.trajectories import PAPER_CIRCLE, PAPER_LINE
from wmr.control.types import Trajectory

from bench.common import (
    emit_json,
    environment,
    environment_line,
    print_table,
    verdict,
)

TARGET_REALTIME_FACTOR = 50.0
DT_S = 0.001

SCENARIOS: tuple[tuple[str, Trajectory], ...] = (("paper-line", PAPER_LINE), ("paper-circle", PAPER_CIRCLE))
CONTROLLERS: tuple[tuple[str, Callable[[], TrackingController]], ...] = (
    ("asmc", AsmcController),
    ("eso-asmc", lambda: AsmcController(observers=(LinearEso(20.0), LinearEso(20.0)))),
    ("pi", PiController),
)


def time_run(
    traj: Trajectory, make: Callable[[], TrackingController], duration_s: float, repeats: int
) -> tuple[float, int]:
    """Best wall time (s) of ``repeats`` closed-loop runs, and the number of controller steps per run."""
    setup = SimSetup(traj, PaperSlip(), duration_s=duration_s, dt_s=DT_S)
    best = float("inf")
    steps = 0
    for _ in range(repeats):
        ctl = make()
        t0 = time.perf_counter()
        res = simulate(setup, ctl)
        wall = time.perf_counter() - t0
        best = min(best, wall)
        steps = res.steps
        if res.invalid_steps:
            raise RuntimeError(f"{ctl.name} on {traj.name}: {res.invalid_steps} invalid controller steps")
    return best, steps


def run(duration_s: float, repeats: int) -> dict[str, Any]:
    runs: list[dict[str, Any]] = []
    for scen, traj in SCENARIOS:
        for name, make in CONTROLLERS:
            wall, steps = time_run(traj, make, duration_s, repeats)
            runs.append(
                {
                    "scenario": scen,
                    "controller": name,
                    "sim_s": duration_s,
                    "wall_s": wall,
                    "realtime_factor": duration_s / wall,
                    "steps": steps,
                }
            )
    min_rtf = min(r["realtime_factor"] for r in runs)
    return {
        "runs": runs,
        "min_realtime_factor": min_rtf,
        "target": TARGET_REALTIME_FACTOR,
        "target_met": min_rtf >= TARGET_REALTIME_FACTOR,
        "dt_s": DT_S,
        "repeats": repeats,
        **environment(),
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.sim_speed", description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run (default 10)")
    ap.add_argument("--repeats", type=int, default=3, help="runs per case, best kept (default 3)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = ap.parse_args(argv)
    if not (args.duration > 0.0 and args.repeats >= 1):
        ap.error("--duration must be > 0 and --repeats >= 1")
    res = run(args.duration, args.repeats)
    if args.json:
        emit_json(res)
    else:
        print(f"Closed-loop simulation under PaperSlip, dt = {DT_S * 1e3:g} ms, best of {args.repeats}")
        rows = [
            (r["scenario"], r["controller"], r["sim_s"], r["wall_s"], r["realtime_factor"], r["steps"])
            for r in res["runs"]
        ]
        print_table(["scenario", "controller", "sim_s", "wall_s", "realtime_factor", "steps"], rows)
        print(environment_line(res, numpy=True))
    worst = min(res["runs"], key=lambda r: float(r["realtime_factor"]))
    cmp = ">=" if res["target_met"] else "<"
    msg = (
        f"slowest run {worst['scenario']}/{worst['controller']} at {res['min_realtime_factor']:.1f}x "
        f"real time {cmp} {TARGET_REALTIME_FACTOR:g}x"
    )
    return verdict(res["target_met"], msg, json_mode=args.json)


if __name__ == "__main__":
    sys.exit(main())
