"""Speed of the closed-loop simulation of the paper scenarios, as a real-time factor.

Usage: ``python -m bench.sim_speed [--duration S] [--repeats N] [--json]``,
``python -m bench.sim_speed --vs-naive [--duration S] [--repeats N] [--json]``,
``python -m bench.sim_speed --profile``

What is timed: ``wmr.control.simulation.simulate(SimSetup(trajectory, PaperSlip(), duration_s, dt_s=0.001),
controller)`` (1 kHz controller rate, RK4 plant with 1 ms substeps, signal recording and metrics
included) for PAPER_LINE and PAPER_CIRCLE with the asmc, eso-asmc (two LinearEso(20.0)) and pi
controllers. Each run is repeated ``--repeats`` times (default 3) with a fresh controller and the best
wall time (time.perf_counter) is kept; real-time factor = simulated seconds / wall seconds.

Output (bench/common.py): a table on stdout, or with ``--json`` one JSON object on stdout and the
verdict on stderr. Exit 0 when every run is at least 50x faster than real time, else 1.

``--vs-naive`` (issue 15): the paper circle with eso-asmc through ``simulate`` against the plain
reference implementation of the same closed loop, bench/naive_sim.py, in the same process, alternating
(sim, naive, naive, sim, ...) over ``--repeats`` pairs (default 9). It prints the best wall time of each,
their real-time factors, the ratio naive wall / simulate wall (the simulator's speed relative to the
reference: above 1 it is faster) and the median of the pairs' ratios, and that both computed the same
run (Table 3 metrics within 1e-9). Target: ratio of the best times >= 1.0. ``--profile``: where the time
of that run goes, cProfile's functions by own time.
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

from bench import naive_sim
from bench.common import (
    emit_json,
    environment,
    environment_line,
    print_table,
    verdict,
)

TARGET_REALTIME_FACTOR = 50.0
#: --vs-naive: the simulator at least as fast as the plain reference implementation.
TARGET_VS_NAIVE = 1.0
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


def _eso_asmc() -> TrackingController:
    return AsmcController(observers=(LinearEso(20.0), LinearEso(20.0)))


def vs_naive(duration_s: float, repeats: int) -> dict[str, Any]:
    """``simulate`` of the paper circle with eso-asmc against bench/naive_sim.py, alternating."""
    setup = SimSetup(PAPER_CIRCLE, PaperSlip(), duration_s=duration_s, dt_s=DT_S)
    sim_walls: list[float] = []
    naive_walls: list[float] = []
    ours: dict[str, float] = {}
    theirs: dict[str, float] = {}

    def time_sim() -> None:
        nonlocal ours
        ctl = _eso_asmc()
        t0 = time.perf_counter()
        res = simulate(setup, ctl)
        sim_walls.append(time.perf_counter() - t0)
        assert res.metrics is not None
        ours = {key: float(getattr(res.metrics, key)) for key in theirs or naive_sim.naive_circle(0.01, DT_S)}

    def time_naive() -> None:
        nonlocal theirs
        t0 = time.perf_counter()
        theirs = naive_sim.naive_circle(duration_s, DT_S)
        naive_walls.append(time.perf_counter() - t0)

    for i in range(repeats):
        for timed in (time_sim, time_naive) if i % 2 == 0 else (time_naive, time_sim):
            timed()
    ratios = sorted(n / s for s, n in zip(sim_walls, naive_walls, strict=True))
    diff = max(abs(ours[key] - theirs[key]) for key in theirs)
    best_sim, best_naive = min(sim_walls), min(naive_walls)
    ratio = best_naive / best_sim
    return {
        "scenario": "paper-circle",
        "controller": "eso-asmc",
        "sim_s": duration_s,
        "dt_s": DT_S,
        "repeats": repeats,
        "simulate_wall_s": best_sim,
        "naive_wall_s": best_naive,
        "simulate_realtime_factor": duration_s / best_sim,
        "naive_realtime_factor": duration_s / best_naive,
        "ratio": ratio,
        "median_pair_ratio": ratios[len(ratios) // 2],
        "simulate_walls_s": sim_walls,
        "naive_walls_s": naive_walls,
        "metrics_simulate": ours,
        "metrics_naive": theirs,
        "metrics_max_abs_diff": diff,
        "same_run": diff < 1e-9,
        "target": TARGET_VS_NAIVE,
        "target_met": ratio >= TARGET_VS_NAIVE and diff < 1e-9,
        **environment(),
    }


def _main_vs_naive(duration_s: float, repeats: int, json_mode: bool) -> int:
    res = vs_naive(duration_s, repeats)
    if json_mode:
        emit_json(res)
    else:
        print(
            f"Paper circle, eso-asmc, {duration_s:g} s at {1 / DT_S:g} Hz: simulate() against bench/naive_sim.py"
        )
        print(f"alternating, {repeats} pairs, best of each")
        rows = [
            ("simulate()", res["simulate_wall_s"], res["simulate_realtime_factor"]),
            ("naive reference", res["naive_wall_s"], res["naive_realtime_factor"]),
        ]
        print_table(["implementation", "wall_s", "realtime_factor"], rows)
        print(
            f"ratio (naive wall / simulate wall): best {res['ratio']:.3f}, median of pairs {res['median_pair_ratio']:.3f}"
        )
        print(f"same run: Table 3 metrics within {res['metrics_max_abs_diff']:.1e} of each other")
        print(environment_line(res, numpy=True))
    cmp = ">=" if res["ratio"] >= TARGET_VS_NAIVE else "<"
    msg = (
        f"simulate() at {res['ratio']:.2f}x the naive reference's speed {cmp} {TARGET_VS_NAIVE:g}x "
        f"({res['simulate_realtime_factor']:.1f}x against {res['naive_realtime_factor']:.1f}x real time)"
    )
    if not res["same_run"]:
        msg += f"; the two runs differ by {res['metrics_max_abs_diff']:.1e}"
    return verdict(res["target_met"], msg, json_mode=json_mode)


def _profile(duration_s: float) -> int:
    """cProfile of one simulate() of the paper circle with eso-asmc: the functions by own time."""
    import cProfile
    import pstats

    setup = SimSetup(PAPER_CIRCLE, PaperSlip(), duration_s=duration_s, dt_s=DT_S)
    simulate(setup, _eso_asmc())  # warm
    prof = cProfile.Profile()
    ctl = _eso_asmc()
    prof.enable()
    simulate(setup, ctl)
    prof.disable()
    pstats.Stats(prof, stream=sys.stdout).strip_dirs().sort_stats("tottime").print_stats(15)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.sim_speed", description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run (default 10)")
    ap.add_argument("--repeats", type=int, help="runs per case, best kept (default 3; --vs-naive: pairs, 9)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--vs-naive", action="store_true", help="the paper circle against bench/naive_sim.py")
    mode.add_argument("--profile", action="store_true", help="cProfile of the paper circle with eso-asmc")
    args = ap.parse_args(argv)
    if args.repeats is None:
        args.repeats = 9 if args.vs_naive else 3
    if not (args.duration > 0.0 and args.repeats >= 1):
        ap.error("--duration must be > 0 and --repeats >= 1")
    if args.vs_naive:
        return _main_vs_naive(args.duration, args.repeats, args.json)
    if args.profile:
        return _profile(args.duration)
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
