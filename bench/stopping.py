"""Stopping distance and time of every safety reaction, at 0.5 and 1.0 m/s, on a dry and an icy floor.

Usage: ``python -m bench.stopping [--json]``

What is measured: the paper's robot (76 kg, the supervisor's 20 N m torque limit) on a straight line
at the speed, through the real loop in simulated time (``wmr sim --scenario`` with events: fake
drivers, estimator, supervisor, the drives' quick stop run by the simulated drives). Each reaction
is triggered at t = 3 s; the distance is the tracked point's path from the trigger to standstill
(< 0.01 m/s), with the heading change over it. "icy" sets ``plant.friction_mu: 0.1``, which bounds
the drives' quick stop at mu m g r / 2 per wheel (an ideal anti-lock stop); the plant has no traction
model of its own, so the controller-driven STOP ramps (1 m/s^2 by default, at the ice limit) are not
friction-limited in the simulation: those rows say so.

Target (issue 10): a touch at 0.5 m/s on a dry floor stands within 0.10 m and 0.5 s. Exit 0 when met.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from wmr.runtime.cli.sim import run_one
from wmr.runtime.config.tools import load_yaml_text
from wmr.runtime.sim.scenario import parse_scenario

from bench.common import emit_json, machine_description, print_table, verdict

G = 9.80665
TRIGGER_S = 3.0

#: reaction name -> (stop category, events YAML at TRIGGER_S)
REACTIONS: dict[str, tuple[str, str]] = {
    "touch": ("1 (drives' quick stop)", "{kind: touch, at_s: 3.0, duration_s: 0.3}"),
    "operator e-stop": ("1 (drives' quick stop)", "{kind: command, at_s: 3.0, command: estop}"),
    "drive fault (right EMCY)": ("1 (fault reaction + quick stop)", "{kind: emcy, at_s: 3.0, code: 0x2310}"),
    "drive heartbeat loss": ("1 (drives' quick stop)", "{kind: heartbeat_loss, at_s: 3.0}"),
    "operator stop": ("2 (controller ramp, drives on)", "{kind: command, at_s: 3.0, command: stop}"),
    "loop stall 0.2 s": ("2 (controller ramp, drives on)", "{kind: stall, at_s: 3.0, duration_s: 0.2}"),
}
FLOORS = {"dry": 0.0, "icy": 0.1}
SPEEDS = (0.5, 1.0)


def scenario_text(speed: float, mu: float, event: str) -> str:
    return (
        f"name: stop\nduration_s: 7.0\ndt_s: 0.002\n"
        f"trajectory: {{kind: line, vx_mps: {speed}, vy_mps: 0.0}}\nslip: {{kind: none}}\n"
        f"initial: reference\nplant: {{rolling_resistance: 0.015, friction_mu: {mu}}}\n"
        f"controller:\n  asmc: {{switching: tanh, boundary_layer: 0.05}}\nevents:\n  - {event}\n"
    )


def measure(speed: float, floor: str, reaction: str) -> dict[str, Any]:
    category, event = REACTIONS[reaction]
    text = scenario_text(speed, FLOORS[floor], event)
    scenario = parse_scenario(load_yaml_text(text, "bench.stopping"), Path("bench-stopping.yaml"))
    run = run_one(scenario, "eso-asmc")
    assert run.events is not None
    ev = run.events[0]
    mu = FLOORS[floor]
    return {
        "reaction": reaction,
        "speed_mps": speed,
        "floor": floor,
        "stop_category": category,
        "state": ev["state_entered"],
        "distance_m": ev["distance_until_standstill_m"],
        "time_s": ev["standstill_after_s"],
        "yaw_change_deg": ev["yaw_change_until_standstill_deg"],
        # the shortest stop friction allows (with the floor's rolling resistance 0.015)
        "friction_bound_m": round(speed**2 / (2.0 * (mu + 0.015) * G), 4) if mu > 0.0 else None,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rows = [measure(v, floor, r) for floor in FLOORS for v in SPEEDS for r in REACTIONS]
    if args.json:
        emit_json({"bench": "stopping", "machine": machine_description(), "results": rows})
    else:
        print_table(
            (
                "reaction",
                "category",
                "floor",
                "v (m/s)",
                "state",
                "distance (m)",
                "time (s)",
                "yaw (deg)",
                "bound (m)",
            ),
            [
                (
                    r["reaction"],
                    r["stop_category"],
                    r["floor"],
                    r["speed_mps"],
                    r["state"],
                    r["distance_m"],
                    r["time_s"],
                    r["yaw_change_deg"],
                    r["friction_bound_m"] if r["friction_bound_m"] is not None else "-",
                )
                for r in rows
            ],
        )
    touch = next(
        r for r in rows if r["reaction"] == "touch" and r["floor"] == "dry" and r["speed_mps"] == 0.5
    )
    met = touch["distance_m"] is not None and touch["distance_m"] <= 0.10 and touch["time_s"] <= 0.5
    msg = f"touch at 0.5 m/s, dry: {touch['distance_m']} m in {touch['time_s']} s (target <= 0.10 m, 0.5 s)"
    return verdict(met, msg, json_mode=args.json)


if __name__ == "__main__":
    sys.exit(main())
