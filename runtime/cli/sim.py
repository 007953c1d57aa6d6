"""``wmr sim``: closed-loop simulation of scenarios, and the paper's study beside its Table 3.

Every run has a twin (the same controller, start, reference, torque limit and sensor seeds, without
slip, load and plant mismatch), run in the same mode, for the disturbance metrics; a run that
diverges is reported and makes the command exit 1 (docs/scenarios.md, "Output").
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import traceback
from pathlib import Path

from wmr.runtime.cli.arguments import scenario as scenario_arg
from wmr.runtime.config.controller import CONTROLLER_KINDS
from wmr.runtime.config.tools import ConfigError
from wmr.runtime.log import log
from wmr.runtime.loop.runtime import StartupError
from wmr.runtime.sim.report import PAPER_TABLE_3, TABLE_LEGEND, Run, comparison_table
from wmr.runtime.sim.runs import run_one
from wmr.runtime.sim.scenario import list_scenarios, load_scenario
from wmr.runtime.telemetry.config import DEFAULT_LISTEN

__all__ = ["PAPER_KINDS", "PAPER_TABLE_3", "Run", "comparison_table", "main_sim", "run_one"]

#: The paper study's controllers (``--paper`` without ``--controller``): the paper's two and the PI.
PAPER_KINDS = ("asmc", "eso-asmc", "pi")


def _progress(msg: str) -> None:
    if sys.stderr.isatty():
        print(msg, file=sys.stderr, flush=True)


def _plot(runs: list[Run], out_dir: Path) -> list[Path]:
    """Every scenario's figures, pure and loop runs alike (runtime/sim/plot_data.py): the comparison
    figure and its panels, and the disturbance figure when a run has an ESO. DIR is made first; the
    files returned are those on disk."""
    from wmr.runtime.sim.plot_data import plot_result
    from wmr.runtime.sim.plots import write_comparison_figures, write_disturbance_figure

    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    by_scenario: dict[str, list[Run]] = {}
    for r in runs:
        by_scenario.setdefault(r.scenario.name, []).append(r)
    for name, group in by_scenario.items():
        results = [res for res in map(plot_result, group) if res is not None]
        if not results:
            continue
        written += write_comparison_figures(results, out_dir, name)
        extra = write_disturbance_figure(results, out_dir, name)
        if extra is not None:
            written.append(extra)
    return [p for p in written if p.is_file()]


def _print_plots(paths: list[Path], out_dir: Path, to_stderr: bool) -> None:
    """The figures written, one per line (on stderr beside --json, whose stdout is one JSON object)."""
    out = sys.stderr if to_stderr else sys.stdout
    if not paths:
        print(f"wmr sim: no figures written to {out_dir}/ (no run had samples to plot)", file=sys.stderr)
        return
    print(f"{len(paths)} figures written to {out_dir}/:", file=out)
    for path in paths:
        print(f"  {path.name}", file=out)


# argparse declarations: alike in shape to the other subcommands', not shared logic.
def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "sim",
        help="closed-loop simulation of scenarios (no real time, no drivers)",
        description="Simulate a scenario, or the paper's study with --paper.",
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--paper",
        action="store_true",
        help="both Table 2 trajectories with asmc, eso-asmc and pi, beside the paper's Table 3",
    )
    src.add_argument(
        "--scenario",
        type=scenario_arg,
        metavar="FILE|NAME",
        help="a scenario file or a shipped scenario name",
    )
    src.add_argument("--list", action="store_true", help="list the shipped scenarios")
    p.add_argument(
        "--controller",
        default=None,
        choices=[*CONTROLLER_KINDS, "all"],
        help="controller to run (default: the scenario's; with --paper the paper's three; "
        "'all' compares every kind)",
    )
    p.add_argument(
        "--loop",
        action="store_true",
        help="run through the runtime's tick pipeline in simulated time (fake sensors, estimator, "
        "supervisor), as scenarios with events or `loop: true` always do",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--plot", metavar="DIR", type=Path, help="write Figure 3/4-style PNGs into DIR")
    p.add_argument(
        "--telemetry",
        nargs="?",
        const=DEFAULT_LISTEN[0],
        default="",
        metavar="ENDPOINT",
        help=f"publish a loop run over zenoh, listening on ENDPOINT (default {DEFAULT_LISTEN[0]}); "
        "without it a simulation opens no network port",
    )
    p.add_argument("--monte-carlo", type=int, metavar="N", help="N drawn runs per controller (docs/model.md)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="--monte-carlo: seed of the draws (0)")
    p.add_argument("--duration", type=float, metavar="S", help="--monte-carlo: seconds per run (20)")
    p.add_argument("--jobs", type=int, metavar="J", help="--monte-carlo: processes (2 from 100 runs)")
    p.set_defaults(func=main_sim)


def _telemetry_endpoint(text: str) -> str:
    """The --telemetry endpoint, checked as telemetry.listen is in a configuration file."""
    from wmr.runtime.config.tools import Section
    from wmr.runtime.telemetry.config import parse_telemetry

    parse_telemetry(Section({"enabled": True, "listen": [text]}, "--telemetry"))
    return text


def main_sim(args: argparse.Namespace) -> int:
    if args.monte_carlo is not None:
        from wmr.runtime.cli.montecarlo import main_monte_carlo

        return main_monte_carlo(args)
    if args.list:
        for name in list_scenarios():
            print(name)
        return 0
    if args.paper:
        names = ["paper-line", "paper-circle"]
        kinds = list(PAPER_KINDS) if args.controller is None else _kinds(args.controller)
    elif args.scenario:
        names = [args.scenario]
        kinds = _kinds(args.controller)
    else:
        print("wmr sim: give --paper, --scenario FILE|NAME or --list", file=sys.stderr)
        return 2
    runs: list[Run] = []
    try:
        telemetry = _telemetry_endpoint(args.telemetry) if args.telemetry else ""
        for name in names:
            scenario = load_scenario(name)
            in_loop = args.loop or scenario.loop
            if telemetry and not in_loop:
                print(
                    f"wmr sim: {scenario.name} runs without the loop (no events, no --loop): no telemetry",
                    file=sys.stderr,
                )
            for kind in kinds:
                kind = kind or scenario.controller.kind
                _progress(f"simulating {scenario.name} with {kind}{' in the loop' if in_loop else ''} ...")
                runs.append(run_one(scenario, kind, telemetry, loop=args.loop))
    except ConfigError as exc:
        print(f"wmr sim: configuration error: {exc}", file=sys.stderr)
        return 2
    except StartupError as exc:
        print(f"wmr sim: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # a bug in a stage: the loop was shut down (zero torque) before this
        log("error", "sim_crashed", error=repr(exc), traceback=traceback.format_exc().replace("\n", " | "))
        print(f"wmr sim: internal error: {' '.join(repr(exc).split())[:300]}", file=sys.stderr)
        return 1
    if args.json:
        objs = [r.as_json() for r in runs]
        print(json.dumps(objs[0] if len(objs) == 1 else {"runs": objs}, indent=None))
    else:
        print(comparison_table(runs, with_paper=args.paper))
        for r in runs:
            for ev in r.events or []:
                print(_event_line(ev, r.controller))
        if args.paper:
            print(
                "\npaper = Table 3 of Gao et al. 2019 (simulation); docs/model.md explains the differences."
            )
        else:
            wall = sum(r.wall_s for r in runs)
            twins = sum(r.twin_wall_s for r in runs)
            print(
                f"\n{TABLE_LEGEND}\nwall time {wall + twins:.2f} s ({wall:.2f} s runs, {twins:.2f} s twins)"
            )
    if args.plot:
        try:
            paths = _plot(runs, args.plot)
        except (RuntimeError, OSError) as exc:
            print(f"wmr sim: --plot {args.plot}: {exc}", file=sys.stderr)
            return 1
        _print_plots(paths, args.plot, args.json)
    return _report_divergence(runs)


def _kinds(choice: str | None) -> list[str | None]:
    return list(CONTROLLER_KINDS) if choice == "all" else [choice]


def _report_divergence(runs: list[Run]) -> int:
    """One line on stderr per diverged run; exit 1 if any diverged."""
    code = 0
    for r in runs:
        if r.rejection is not None and r.rejection.diverged:
            print(
                f"wmr sim: {r.scenario.name} with {r.controller} ({r.mode}) diverged: {r.rejection.diverged_reason}",
                file=sys.stderr,
            )
            code = 1
    return code


def _event_line(ev: dict[str, object], controller: str) -> str:
    """One scripted event and what followed, for people: only what is known (no None)."""
    head = f"  event {ev['kind']!s:<14} at {ev['time_s']:6.2f} s ->"
    if ev.get("answer"):
        return f"{head} {ev.get('command') or ev['kind']} {ev['answer']}  [{controller}]"
    parts = [str(ev["state_entered"] or "no reaction")]
    if ev.get("ticks_until_reaction") is not None:
        parts[0] += f" after {ev['ticks_until_reaction']} ticks"
    if ev.get("distance_until_standstill_m") is not None:
        parts.append(f"standstill after {ev['distance_until_standstill_m']} m")
    clearance = ev.get("min_obstacle_clearance_m")
    if isinstance(clearance, int | float) and math.isfinite(clearance):
        parts.append(f"clearance {clearance} m")
    reasons = "; ".join(str(x) for x in ev.get("reasons") or [])  # type: ignore[attr-defined]
    return f"{head} {'; '.join(parts)}  [{controller}] {reasons}".rstrip()
