"""Speed of the vectorised Monte Carlo against the scalar simulator, in the same run.

Usage: ``python -m bench.montecarlo [--runs N] [--duration S] [--jobs J] [--scalar-sample K] [--json]``

What is timed: ``wmr sim --monte-carlo N`` without printing: the draws (control/mc_draws.py) and
``wmr.runtime.cli.montecarlo.run`` (control/montecarlo.py, every controller asmc, eso-asmc, pi and
slip-asmc, each run with its twin, 1 kHz, RK4 plant with 1 ms substeps, sensor noise, the
body-motion estimate, metrics) in ``--jobs`` processes (default 2). Then, in the same process, the scalar simulator
``wmr.control.simulation.simulate(run_setup(draws, i), scalar_controller(kind))`` on the first
``--scalar-sample`` runs (default 3), for every controller and each run's twin: the same work per run
(without the sensor noise, which simulate has no input for), extrapolated to N runs. The CPU time of
the vectorised run (all its processes) and the 1-minute load average are reported beside the wall
time: on a shared machine the wall time depends on what else runs.

Target: the vectorised Monte Carlo of 1000 runs x 20 s at 1 kHz in <= 60 s of wall time.
Output (bench/common.py): a table on stdout, or with ``--json`` one JSON object on stdout and the
verdict on stderr. Exit 0 when the target is met.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from typing import Any

from wmr.control.mc_draws import draw_runs
from wmr.control.montecarlo import KINDS, run_setup, scalar_controller
from wmr.control.simulation import simulate
from wmr.runtime.cli.montecarlo import DT_S, run

from bench.common import (
    emit_json,
    environment,
    environment_line,
    print_table,
    verdict,
)

TARGET_WALL_S = 60.0


def bench(runs: int, duration_s: float, jobs: int, sample: int, seed: int) -> dict[str, Any]:
    t0, c0 = time.perf_counter(), os.times()
    draws = draw_runs(runs, seed, duration_s)
    result = run(draws, KINDS, jobs, report=False)
    vec_wall = time.perf_counter() - t0
    c1 = os.times()  # the worker processes have been joined: their CPU time is in children_*
    vec_cpu = sum(c1[j] - c0[j] for j in range(4))
    diverged = {k: int(result.diverged[c].sum()) for c, k in enumerate(KINDS)}
    sample = max(1, min(sample, runs))
    t1 = time.perf_counter()
    for i in range(sample):
        for kind in KINDS:
            for twin in (False, True):
                simulate(run_setup(draws, i, DT_S, twin), scalar_controller(kind))
    scalar_wall = time.perf_counter() - t1
    per_run = scalar_wall / sample
    scalar_extrapolated = per_run * runs
    return {
        "runs": runs,
        "duration_s": duration_s,
        "dt_s": DT_S,
        "controllers": list(KINDS),
        "jobs": jobs,
        "vectorised_wall_s": vec_wall,
        "vectorised_per_run_ms": 1e3 * vec_wall / runs,
        "vectorised_cpu_s": vec_cpu,
        "load_average_1min": os.getloadavg()[0],
        "scalar_sample_runs": sample,
        "scalar_per_run_s": per_run,
        "scalar_extrapolated_s": scalar_extrapolated,
        "speedup": scalar_extrapolated / vec_wall,
        "diverged": diverged,
        "target_wall_s": TARGET_WALL_S,
        "target_applies": runs == 1000 and duration_s == 20.0,
        "target_met": vec_wall <= TARGET_WALL_S * runs * duration_s / 20000.0,
        **environment(),
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.montecarlo", description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000, help="Monte Carlo runs (default 1000)")
    ap.add_argument("--duration", type=float, default=20.0, help="seconds per run (default 20)")
    ap.add_argument("--jobs", type=int, default=2, help="processes for the vectorised runs (default 2)")
    ap.add_argument("--scalar-sample", type=int, default=3, help="runs timed with the scalar simulator")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = ap.parse_args(argv)
    if not (args.runs >= 1 and args.duration > 0.0 and args.jobs >= 1 and args.scalar_sample >= 1):
        ap.error("--runs, --jobs, --scalar-sample must be >= 1 and --duration > 0")
    res = bench(args.runs, args.duration, args.jobs, args.scalar_sample, args.seed)
    if args.json:
        emit_json(res)
    else:
        print(
            f"Monte Carlo {res['runs']} runs x {res['duration_s']:g} s at 1 kHz, controllers "
            f"{', '.join(KINDS)}, each with its twin"
        )
        print_table(
            ["simulator", "wall_s", "per_run_ms", "note"],
            [
                (
                    "vectorised",
                    res["vectorised_wall_s"],
                    res["vectorised_per_run_ms"],
                    f"{res['jobs']} processes",
                ),
                (
                    "scalar",
                    res["scalar_extrapolated_s"],
                    1e3 * res["scalar_per_run_s"],
                    f"extrapolated from {res['scalar_sample_runs']} runs",
                ),
            ],
        )
        print(
            f"speed-up {res['speedup']:.1f}x; vectorised CPU time {res['vectorised_cpu_s']:.1f} s; "
            f"load average {res['load_average_1min']:.2f}; diverged runs {res['diverged']}"
        )
        print(environment_line(res, numpy=True, platform=False))
    limit = TARGET_WALL_S * args.runs * args.duration / 20000.0
    cmp = "<=" if res["target_met"] else ">"
    msg = f"vectorised {res['vectorised_wall_s']:.1f} s {cmp} {limit:.1f} s (60 s per 1000 runs x 20 s)"
    return verdict(res["target_met"], msg, json_mode=args.json)


if __name__ == "__main__":
    sys.exit(main())
