"""The estimator's output smoothing: torque steps at StarGazer fixes, estimation error, tracking, lag.

Usage: ``python -m bench.estimator_smoothing [--json] [--seeds N] [--duration S] [--taus 0,0.1,...]``

What is measured: the embedded simulation (configs/sim.yaml: the paper's robot, circle and slip,
ESO-ASMC, fake drivers with the StarGazer at 10 Hz and 50 ms late, 1 cm / 0.01 rad noise, the IMU at
200 Hz) run through the real loop in simulated time (``wmr.runtime.sim.scenario_loop``'s virtual clock) for
each ``estimator.output_smoothing_s``, with the sensors' seeds 1..N (StarGazer seed k, IMU seed
k + 1). Per run, from a tick observer:

- ``fix_step_all_nm``: max over the fix ticks (a fix's or a re-localisation's correction reached the
  current estimate on that tick: docs/estimation.md, "Delay handling") of the torque step max(|d tau_r|, |d tau_l|) from the tick before, whole run;
  ``fix_step_nm``, ``fix_step_mean_nm``: the same from 1.1 s on; ``other_step_nm``,
  ``other_step_p99_nm``: max and p99 of the step over all other ticks from 1.1 s on (the start-up
  speed ramp ends at 1.0 s with a step of the reference's acceleration: 3.3 N m, not the estimator's).
- ``est_rms_m``: RMS distance of the pose the controller sees (``pose()``) from the simulated truth;
  ``filter_rms_m``: the same for the filter's own state; both over the whole run and after 2 s.
- ``track_rms_m``: RMS distance of the TRUE tracked point from the reference (the controller's view
  of its error is not the measure here).
- ``torque_tv_nmps``: total variation of the two wheel torques per second (as ``wmr sim``'s torque_tv).
- ``offset_rms_m``, ``offset_max_m``: the output's distance from the filter state (what the
  smoothing holds back); the lag of a correction is the time constant itself (63 % passed on after
  tau, 95 % after 3 tau).

Target, with the default: no torque step at a fix from 1.1 s on larger than 0.1 N m (unsmoothed: up
to ~1.6), no step on the other ticks larger than without smoothing (the decay makes none of its own),
and est_rms_m after 2 s no more than 5 % above the unsmoothed one. (From 1.1 s: since issue 15 a
correction reaches the current estimate two ticks after its fix arrives, and one of them lands on
the very tick of the reference's 3.3 N m step, 1.004 s after the motion started, which the whole-run
figure therefore holds.) Exit 0 when met. A simulation: the figures do not depend on the machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from typing import Any

import numpy as np
from wmr.control.estimator import EstimatorSettings
from wmr.runtime.config.runtime_config import RuntimeConfig, load_config
from wmr.runtime.loop.clock import VirtualClock
from wmr.runtime.loop.realtime import RealtimeConfig
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.ports import sim_host, virtual_time_ports

from bench.common import emit_json, machine_description, print_table, verdict

DEFAULT_TAUS = (0.0, 0.05, 0.1, 0.15, 0.2, 0.3)
SETTLE_S = 2.0  # the start-up skid (u(0) = 0.5 m/s) is over: "after 2 s" figures
# From here on: the start-up speed ramp has ended (at 1.0 s its reference acceleration steps to 0,
# a 3.3 N m torque step that is the reference's, not the estimator's).
QUIET_S = 1.1


def config(tau_s: float, seed: int) -> RuntimeConfig:
    base = load_config()
    drivers = dict(base.drivers)
    drivers["position"] = dataclasses.replace(drivers["position"], seed=seed)
    drivers["imu"] = dataclasses.replace(drivers["imu"], seed=seed + 1)
    return dataclasses.replace(
        base,
        telemetry=dataclasses.replace(base.telemetry, enabled=False),
        loop=dataclasses.replace(base.loop, realtime=RealtimeConfig(gc_freeze=False)),
        estimator=dataclasses.replace(base.estimator, output_smoothing_s=tau_s),
        drivers=drivers,
    )


def run(tau_s: float, seed: int, duration_s: float) -> dict[str, float]:
    cfg = config(tau_s, seed)
    clock = VirtualClock()
    host = sim_host(cfg)
    assert host is not None
    world = host.world
    rows: list[tuple[float, ...]] = []
    accepted = [0]

    def observe(tick: int, now_s: float, tau_r: float, tau_l: float, state: str) -> None:
        est = rt.estimator
        # a fix's (or a re-localisation's) correction reached the current estimate on this tick
        fixed = est.corrections_landed != accepted[0]
        accepted[0] = est.corrections_landed
        s = est.state()
        x, y, _ = est.pose()
        truth = world.state()
        ref = rt.path_sample  # this tick's reference: the trajectory at the supervisor's path time
        assert ref is not None
        rows.append(
            (now_s - rt.motion_start_s, tau_r, tau_l, float(fixed), x, y, s[0], s[1],
             truth.x_p_m, truth.y_p_m, ref.x_m, ref.y_m)
        )  # fmt: skip

    rt = Runtime(cfg, virtual_time_ports(cfg, host, clock, tick_observers=[observe]))
    rt.run(duration_s)
    a = np.array(rows)
    t, tr, tl, fixed, x, y, fx, fy, tx, ty, rx, ry = a.T
    step = np.maximum(np.abs(np.diff(tr)), np.abs(np.diff(tl)))
    at_fix = fixed[1:] > 0.5
    quiet = t[1:] >= QUIET_S
    fix_steps = step[at_fix & quiet]
    fix_steps_all = step[at_fix]
    other_steps = step[~at_fix & quiet]
    late = t >= SETTLE_S
    est_e = np.hypot(x - tx, y - ty)
    fil_e = np.hypot(fx - tx, fy - ty)
    off = np.hypot(fx - x, fy - y)
    trk = np.hypot(rx - tx, ry - ty)

    def rms(v: np.ndarray) -> float:
        return float(math.sqrt(float(np.mean(v * v))))

    return {
        "fix_step_all_nm": float(fix_steps_all.max()),
        "fix_step_nm": float(fix_steps.max()),
        "fix_step_mean_nm": float(fix_steps.mean()),
        "other_step_nm": float(other_steps.max()),
        "other_step_p99_nm": float(np.percentile(other_steps, 99)),
        "other_step_mean_nm": float(other_steps.mean()),
        "est_rms_m": rms(est_e),
        "est_rms_late_m": rms(est_e[late]),
        "filter_rms_m": rms(fil_e),
        "filter_rms_late_m": rms(fil_e[late]),
        "track_rms_m": rms(trk),
        "track_rms_late_m": rms(trk[late]),
        "torque_tv_nmps": float((np.abs(np.diff(tr)).sum() + np.abs(np.diff(tl)).sum()) / (t[-1] - t[0])),
        "offset_rms_m": rms(off),
        "offset_max_m": float(off.max()),
        "fixes": int(fixed.sum()),
    }


def aggregate(runs: list[dict[str, float]]) -> dict[str, float]:
    """Mean over seeds; the step maxima are also given as the worst seed."""
    out = {k: float(np.mean([r[k] for r in runs])) for k in runs[0]}
    out["fix_step_worst_nm"] = max(r["fix_step_nm"] for r in runs)
    out["fix_step_all_worst_nm"] = max(r["fix_step_all_nm"] for r in runs)
    out["other_step_worst_nm"] = max(r["other_step_nm"] for r in runs)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--taus", default=",".join(str(v) for v in DEFAULT_TAUS))
    args = ap.parse_args(argv)
    taus = [float(v) for v in args.taus.split(",")]
    default_tau = EstimatorSettings().output_smoothing_s
    if default_tau not in taus:
        taus.append(default_tau)
    results: dict[float, dict[str, float]] = {}
    for tau in taus:
        results[tau] = aggregate([run(tau, seed, args.duration) for seed in range(1, args.seeds + 1)])
    headers = [
        "tau s",
        "fix step, whole run: max (worst)",
        "fix step from 1.1 s: max (worst) / mean",
        "other ticks from 1.1 s: p99 / max (worst)",
        "est RMS cm",
        "after 2 s",
        "filter after 2 s",
        "track RMS cm",
        "after 2 s",
        "torque TV N m/s",
        "offset RMS / max cm",
    ]
    rows: list[list[object]] = []
    for tau in taus:
        r = results[tau]
        rows.append(
            [
                f"{tau:g}" + (" (default)" if tau == default_tau else ""),
                f"{r['fix_step_all_nm']:.3f} ({r['fix_step_all_worst_nm']:.3f})",
                f"{r['fix_step_nm']:.3f} ({r['fix_step_worst_nm']:.3f}) / {r['fix_step_mean_nm']:.3f}",
                f"{r['other_step_p99_nm']:.3f} / {r['other_step_nm']:.3f} ({r['other_step_worst_nm']:.3f})",
                f"{100 * r['est_rms_m']:.3f}",
                f"{100 * r['est_rms_late_m']:.3f}",
                f"{100 * r['filter_rms_late_m']:.3f}",
                f"{100 * r['track_rms_m']:.3f}",
                f"{100 * r['track_rms_late_m']:.3f}",
                f"{r['torque_tv_nmps']:.2f}",
                f"{100 * r['offset_rms_m']:.3f} / {100 * r['offset_max_m']:.3f}",
            ]
        )
    d = results[default_tau]
    base = results.get(0.0)
    met = d["fix_step_worst_nm"] <= 0.1 and (
        base is None
        or (
            d["other_step_worst_nm"] <= base["other_step_worst_nm"]
            and d["est_rms_late_m"] <= 1.05 * base["est_rms_late_m"]
        )
    )
    message = (
        f"output_smoothing_s={default_tau:g}: worst torque step at a fix from 1.1 s "
        f"{d['fix_step_worst_nm']:.3f} N m, "
        f"elsewhere {d['other_step_worst_nm']:.3f} N m"
        + (
            f" (unsmoothed {base['fix_step_worst_nm']:.3f} and {base['other_step_worst_nm']:.3f}); est RMS after 2 s "
            f"{100 * d['est_rms_late_m']:.3f} cm (unsmoothed {100 * base['est_rms_late_m']:.3f})"
            if base is not None
            else ""
        )
    )
    if args.json:
        out: dict[str, Any] = {
            "benchmark": "estimator_smoothing",
            "machine": machine_description(),
            "seeds": args.seeds,
            "duration_s": args.duration,
            "default_output_smoothing_s": default_tau,
            "results": {f"{tau:g}": results[tau] for tau in taus},
        }
        emit_json(out)
    else:
        print_table(headers, rows)
    return verdict(met, message, json_mode=args.json)


if __name__ == "__main__":
    sys.exit(main())
