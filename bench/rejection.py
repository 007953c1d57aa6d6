"""Skid and slip rejection in the loop: slip-asmc against ASMC, ESO-ASMC and PI (issue 11's targets).

Usage: ``python -m bench.rejection [--scenarios a,b,...] [--pure] [--json]``

What is run: each shipped skid/slip scenario (each on the reference and from rest) with every
controller through the runtime's tick pipeline in simulated time (``wmr sim --loop``: the fake
sensors' rates, delays and noise, the estimator, the body-motion observer), each with its twin
(the same run without slip, load and plant mismatch). Targets, per scenario, for slip-asmc:

- ``disturbance_rms_m`` at least 30 % lower than the best of asmc, eso-asmc and pi (met too where
  every controller stays below 5 mm);
- ``steady_state_error_m`` <= 0.02 m under the 0.3 m/s lateral skid;
- torque total variation at most 2x PI's, energy at most 1.2x the lowest;
- no divergence.

A simulation: the figures do not depend on the machine. Exit 0 when every target is met.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from wmr.runtime.sim.runs import run_one
from wmr.runtime.sim.scenario import load_scenario

from bench.common import emit_json, machine_description, print_table, verdict

SCENARIOS = (
    "icy-figure-eight",
    "sinusoid-slip-circle",
    "skid-line-0.1",
    "skid-line-0.3",
    "skid-square-csv",
    "fast-slip-line",
    "mismatch-load-line",
)
BASELINES = ("asmc", "eso-asmc", "pi")
NEW = "slip-asmc"
NOISE_FLOOR_M = 0.005


def measure(name: str, loop: bool) -> dict[str, Any]:
    scenario = load_scenario(name)
    runs = {kind: run_one(scenario, kind, loop=loop).as_json() for kind in (*BASELINES, NEW)}
    new = runs[NEW]
    best_kind = min(BASELINES, key=lambda k: runs[k]["disturbance_rms_m"])
    best = runs[best_kind]["disturbance_rms_m"]
    gain = 1.0 - new["disturbance_rms_m"] / best if best > 0.0 else 0.0
    under_noise = all(r["disturbance_rms_m"] < NOISE_FLOOR_M for r in runs.values())
    tv_ratio = new["torque_tv"] / runs["pi"]["torque_tv"]
    energy_ratio = new["energy_j"] / min(r["energy_j"] for r in runs.values())
    checks = {
        "disturbance": gain >= 0.30 or under_noise,
        "torque_tv": tv_ratio <= 2.0,
        "energy": energy_ratio <= 1.2,
        "diverged": not any(r["diverged"] for r in runs.values()),
    }
    if name.startswith("skid-line-0.3"):
        checks["steady_state"] = new["steady_state_error_m"] <= 0.02
    return {
        "scenario": name,
        "best_baseline": best_kind,
        "best_disturbance_rms_m": best,
        "new_disturbance_rms_m": new["disturbance_rms_m"],
        "gain": gain,
        "new_steady_state_error_m": new["steady_state_error_m"],
        "tv_ratio_to_pi": tv_ratio,
        "energy_ratio_to_lowest": energy_ratio,
        "checks": checks,
        "runs": runs,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenarios", default="", help="comma-separated names (default: the issue's 14)")
    ap.add_argument("--pure", action="store_true", help="the pure simulation instead of the loop")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    names = (
        args.scenarios.split(",")
        if args.scenarios
        else [n for base in SCENARIOS for n in (base, f"{base}-from-rest")]
    )
    rows = []
    for name in names:
        rows.append(measure(name, not args.pure))
        if not args.json:
            print(f"  {name} done", file=sys.stderr, flush=True)
    if args.json:
        emit_json(
            {
                "bench": "rejection",
                "mode": "pure" if args.pure else "loop",
                "machine": machine_description(),
                "results": rows,
            }
        )
    else:
        print_table(
            (
                "scenario",
                "best baseline",
                "its dist RMS",
                "slip-asmc",
                "gain",
                "steady",
                "TV/PI",
                "E/min",
                "fails",
            ),
            [
                (
                    r["scenario"],
                    r["best_baseline"],
                    f"{r['best_disturbance_rms_m']:.4f}",
                    f"{r['new_disturbance_rms_m']:.4f}",
                    f"{r['gain'] * 100:+.0f} %",
                    f"{r['new_steady_state_error_m']:.4f}",
                    f"{r['tv_ratio_to_pi']:.2f}",
                    f"{r['energy_ratio_to_lowest']:.2f}",
                    ", ".join(k for k, ok in r["checks"].items() if not ok) or "-",
                )
                for r in rows
            ],
        )
    failed = [f"{r['scenario']}: {k}" for r in rows for k, ok in r["checks"].items() if not ok]
    return verdict(
        not failed,
        "every target met" if not failed else f"{len(failed)} missed ({'; '.join(failed)})",
        json_mode=args.json,
    )


if __name__ == "__main__":
    sys.exit(main())
