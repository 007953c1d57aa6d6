"""``wmr sim``: closed-loop simulation of scenarios, and the paper's study beside its Table 3."""

from __future__ import annotations

import argparse
import json
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from control.metrics import TrackingMetrics
from control.simulation import SimResult, simulate
from runtime.app import StartupError
from runtime.configtools import ConfigError
from runtime.controller_config import CONTROLLER_KINDS, build_controller
from runtime.log import log
from runtime.scenario import Scenario, list_scenarios, load_scenario, with_controller
from runtime.telemetry.config import DEFAULT_LISTEN

#: Table 3 of the paper (simulation): RMSE, max and min of e = sqrt(ex^2 + ey^2), metres.
PAPER_TABLE_3: dict[tuple[str, str], tuple[float, float, float]] = {
    ("paper-line", "asmc"): (0.1400, 0.4431, 0.0),
    ("paper-line", "eso-asmc"): (0.1267, 0.4197, 0.0),
    ("paper-circle", "asmc"): (0.2957, 1.0, 0.0),
    ("paper-circle", "eso-asmc"): (0.2819, 1.0, 0.0),
}


@dataclass(frozen=True, slots=True)
class Run:
    """One controller on one scenario: the pure simulation, or (with events) the loop in simulated time."""

    scenario: Scenario
    controller: str
    metrics: TrackingMetrics
    steps: int
    dt_s: float
    wall_s: float
    invalid_steps: int = 0
    result: SimResult | None = None  # the pure simulation's signals (for plots)
    events: list[dict[str, object]] | None = None
    final_state: str | None = None

    def as_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "scenario": self.scenario.name,
            "controller": self.controller,
            "duration_s": self.scenario.setup.duration_s,
            "dt_s": self.dt_s,
            **self.metrics.as_dict(),
            "steps": self.steps,
            "invalid_steps": self.invalid_steps,
            "wall_s": round(self.wall_s, 4),
            "realtime_factor": round(self.scenario.setup.duration_s / self.wall_s, 1)
            if self.wall_s > 0
            else None,
        }
        if self.events is not None:
            out["mode"] = "loop"
            out["final_state"] = self.final_state
            out["events"] = self.events
        return out


def run_one(scenario: Scenario, kind: str, telemetry: str = "") -> Run:
    """One run; an event scenario's loop publishes over zenoh on ``telemetry`` when given (else no port)."""
    s = with_controller(scenario, kind)
    if s.events:
        from runtime.scenario_loop import run_in_loop

        summary, outcomes, wall = run_in_loop(s, kind, telemetry)
        if summary.metrics is None:
            raise ConfigError(s.source, "the run ended before it could be measured")
        state = str(summary.safety["state"]) if summary.safety is not None else None
        return Run(
            s,
            kind,
            summary.metrics,
            summary.ticks,
            s.setup.dt_s,
            wall,
            summary.invalid_commands,
            events=[o.as_json() for o in outcomes],
            final_state=state,
        )
    controller = build_controller(s.controller, s.model)
    t0 = time.perf_counter()
    result = simulate(s.setup, controller)
    assert result.metrics is not None
    return Run(
        s,
        result.controller,
        result.metrics,
        result.steps,
        result.dt_s,
        time.perf_counter() - t0,
        result.invalid_steps,
        result,
    )


def _progress(msg: str) -> None:
    if sys.stderr.isatty():
        print(msg, file=sys.stderr, flush=True)


def _fmt(v: float | None, digits: int = 4) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def comparison_table(runs: list[Run], with_paper: bool) -> str:
    headers = [
        "scenario",
        "controller",
        "RMSE m",
        "max m",
        "min m",
        "final m",
        "vel RMSE",
        "tau RMS",
        "tau TV/s",
        "energy J",
    ]
    if with_paper:
        headers[2:2] = []
        headers = [
            "scenario",
            "controller",
            "RMSE",
            "paper",
            "max",
            "paper",
            "min",
            "paper",
            "final m",
            "vel RMSE",
            "tau RMS",
            "tau TV/s",
            "energy J",
        ]
    rows: list[list[str]] = []
    for r in runs:
        m = r.metrics
        tail = [
            _fmt(m.final_error_m),
            _fmt(m.velocity_rmse, 3),
            _fmt(m.torque_rms_nm, 2),
            _fmt(m.torque_tv, 0),
            _fmt(m.energy_j, 0),
        ]
        if with_paper:
            paper = PAPER_TABLE_3.get((r.scenario.name, r.controller))
            pv = paper if paper is not None else (None, None, None)
            rows.append(
                [
                    r.scenario.name,
                    r.controller,
                    _fmt(m.rmse_m),
                    _fmt(pv[0]),
                    _fmt(m.max_error_m),
                    _fmt(pv[1]),
                    _fmt(m.min_error_m),
                    _fmt(pv[2]),
                    *tail,
                ]
            )
        else:
            rows.append(
                [
                    r.scenario.name,
                    r.controller,
                    _fmt(m.rmse_m),
                    _fmt(m.max_error_m),
                    _fmt(m.min_error_m),
                    *tail,
                ]
            )
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(headers)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in rows]
    return "\n".join(lines)


def _plot(runs: list[Run], out_dir: Path) -> list[Path]:
    from runtime.plots import write_comparison_figures, write_disturbance_figure

    written: list[Path] = []
    by_scenario: dict[str, list[Run]] = {}
    for r in runs:
        by_scenario.setdefault(r.scenario.name, []).append(r)
    for name, group in by_scenario.items():
        results = [r.result for r in group if r.result is not None]
        if not results:
            continue
        written += write_comparison_figures(results, out_dir, name)
        for res in results:
            extra = write_disturbance_figure(res, out_dir, name)
            if extra is not None:
                written.append(extra)
    return written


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
    src.add_argument("--scenario", metavar="FILE|NAME", help="a scenario file or a shipped scenario name")
    src.add_argument("--list", action="store_true", help="list the shipped scenarios")
    p.add_argument(
        "--controller",
        default=None,
        choices=[*CONTROLLER_KINDS, "all"],
        help="controller to run (default: the scenario's; 'all' compares the three)",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--plot", metavar="DIR", type=Path, help="write Figure 3/4-style PNGs into DIR")
    p.add_argument(
        "--telemetry",
        nargs="?",
        const=DEFAULT_LISTEN[0],
        default="",
        metavar="ENDPOINT",
        help=f"publish an event scenario's loop over zenoh, listening on ENDPOINT (default {DEFAULT_LISTEN[0]}); "
        "without it a simulation opens no network port",
    )
    p.set_defaults(func=main_sim)


def _telemetry_endpoint(text: str) -> str:
    """The --telemetry endpoint, checked as telemetry.listen is in a configuration file."""
    from runtime.configtools import Section
    from runtime.telemetry.config import parse_telemetry

    parse_telemetry(Section({"enabled": True, "listen": [text]}, "--telemetry"))
    return text


def main_sim(args: argparse.Namespace) -> int:
    if args.list:
        for name in list_scenarios():
            print(name)
        return 0
    if args.paper:
        names = ["paper-line", "paper-circle"]
        kinds = list(CONTROLLER_KINDS) if args.controller in (None, "all") else [args.controller]
    elif args.scenario:
        names = [args.scenario]
        kinds = list(CONTROLLER_KINDS) if args.controller == "all" else [args.controller]
    else:
        print("wmr sim: give --paper, --scenario FILE|NAME or --list", file=sys.stderr)
        return 2
    runs: list[Run] = []
    try:
        telemetry = _telemetry_endpoint(args.telemetry) if args.telemetry else ""
        for name in names:
            scenario = load_scenario(name)
            if telemetry and not scenario.events:
                print(
                    f"wmr sim: {scenario.name} has no events: simulated without the loop, no telemetry",
                    file=sys.stderr,
                )
            for kind in kinds:
                kind = kind or scenario.controller.kind
                _progress(f"simulating {scenario.name} with {kind} ...")
                runs.append(run_one(scenario, kind, telemetry))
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
                print(
                    f"  event {ev['kind']:<14} at {ev['time_s']:6.2f} s -> {ev['state_entered'] or 'no reaction'}"
                    f" after {ev['ticks_until_reaction']} ticks; standstill after "
                    f"{ev['distance_until_standstill_m']} m; clearance {ev['min_obstacle_clearance_m']}"
                    f"  [{r.controller}] {'; '.join(str(x) for x in ev['reasons'])}"  # type: ignore[attr-defined]
                )
        if args.paper:
            print(
                "\npaper = Table 3 of Gao et al. 2019 (simulation); docs/model.md explains the differences."
            )
    if args.plot:
        try:
            for path in _plot(runs, args.plot):
                _progress(f"wrote {path}")
        except RuntimeError as exc:
            print(f"wmr sim: {exc}", file=sys.stderr)
            return 1
        if not args.json:
            print(f"figures written to {args.plot}/")
    return 0
