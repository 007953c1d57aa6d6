"""The estimator's bounded catch-up (issue 15): work per tick and estimation error, before and after.

Usage: ``python -m bench.estimator_catchup [--json] [--scenarios a,b] [--rates 500,1000] [--seeds N]
[--duration S] [--k K]``

What is measured: shipped scenarios (configs/scenarios) through the real loop in simulated time
(``wmr.runtime.sim.scenario_loop.loop_config``, the scenario's robot, slip, trajectory and controller;
fake drivers: StarGazer 10 Hz, 50 ms late, 1 cm / 0.01 rad; IMU 200 Hz), the loop rate set to each of
``--rates``, the sensors' seeds 1..N, each run twice side by side: "before" with
``estimator.catchup_steps_per_tick: 0`` (no bound: a delayed fix re-propagated through the whole delay
inside the tick it arrives, the scheme before issue 15: its estimates equal the estimator before the
change to 1e-14 m) and "after" with K (default: the setting's default). Per run:

- ``pos_rms_m``, ``yaw_rms_rad``: RMS error of the pose the controller sees (``pose()``, smoothed)
  against the simulated truth of P, over every tick; ``filter_pos_rms_m``: the filter's own state.
- the estimator's own CPU time per tick: the loop's calls (``predict``, ``update_imu_yaw``,
  ``update_fix``) are recorded per tick and replayed ``--repeats`` times on a fresh estimator (the
  replay is checked to end in the loop's state, bit for bit), each tick timed with perf_counter_ns,
  garbage collector off; per tick the fastest repeat, which takes out the shared VM's noise (a
  one-off stall of milliseconds) but not the cost of the work. p50 / p99 / max over all ticks, and
  per fix the worst tick from its arrival until its correction has landed (median and max over the
  fixes).
- ``max_steps_per_tick``: the most entries one tick re-propagated (deterministic: no timing in it);
  ``land_ticks``: ticks from a fix's arrival until its correction reached the current estimate.

Target (exit 0): every "after" RMS (position and yaw, each scenario, rate and seed mean) within 10 % of
"before", and no tick re-propagating more than K entries. The CPU times depend on the machine and its
load; the step counts and the RMS do not.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import math
import statistics
import sys
import time
from typing import Any

import numpy as np
from wmr.control.estimator import EstimatorSettings, PoseEstimator, wrap_angle
from wmr.runtime.loop.clock import VirtualClock
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.ports import sim_host, virtual_time_ports
from wmr.runtime.sim.scenario import load_scenario
from wmr.runtime.sim.scenario_loop import loop_config

from bench.common import emit_json, machine_description, parse_rates, print_table, verdict

DEFAULT_SCENARIOS = ("paper-circle", "sinusoid-slip-circle", "icy-figure-eight", "skid-line-0.3")
RMS_TOLERANCE = 0.10


Call = tuple[int, tuple[float, ...]]  # 0 predict, 1 update_imu_yaw, 2 update_fix; its arguments


class RecordingEstimator(PoseEstimator):
    """The estimator, with the calls of the current tick kept (``calls``: taken by the tick observer)."""

    def __init__(self, settings: EstimatorSettings | None = None) -> None:
        super().__init__(settings)
        self.calls: list[Call] = []

    def predict(self, t_s: float, v_enc: float, w_enc: float, gyro_z: float | None = None) -> None:
        self.calls.append((0, (t_s, v_enc, w_enc, math.nan if gyro_z is None else gyro_z)))
        super().predict(t_s, v_enc, w_enc, gyro_z)

    def update_imu_yaw(self, t_s: float, yaw: float) -> bool | None:
        self.calls.append((1, (t_s, yaw)))
        return super().update_imu_yaw(t_s, yaw)

    def update_fix(self, t_meas_s: float, x: float, y: float, yaw: float) -> bool | None:
        self.calls.append((2, (t_meas_s, x, y, yaw)))
        return super().update_fix(t_meas_s, x, y, yaw)


#: The class the recorded calls are timed on (a comparison may put another estimator here).
REPLAY_CLASS: type[Any] = PoseEstimator


def time_ticks(settings: EstimatorSettings, ticks: list[list[Call]], repeats: int) -> tuple[np.ndarray, Any]:
    """CPU time of each tick's estimator calls, replayed ``repeats`` times on a fresh estimator with the
    garbage collector off: per tick the fastest repeat (what the work costs, without the VM's noise)."""
    best = np.full(len(ticks), np.inf)
    est: Any = None
    clock = time.perf_counter_ns
    for _ in range(repeats):
        est = REPLAY_CLASS(settings)
        fns = (est.predict, est.update_imu_yaw, est.update_fix)
        gc.collect()
        gc.disable()
        try:
            for i, calls in enumerate(ticks):
                t0 = clock()
                for kind, args in calls:
                    if kind == 0:
                        fns[0](args[0], args[1], args[2], None if args[3] != args[3] else args[3])
                    else:
                        fns[kind](*args)
                dt = clock() - t0
                if dt < best[i]:
                    best[i] = dt
        finally:
            gc.enable()
    return best / 1000.0, est


def run(
    scenario: str, rate_hz: float, seed: int, k: int, duration_s: float | None, repeats: int
) -> dict[str, Any]:
    sc = load_scenario(scenario)
    base = loop_config(sc, sc.controller.kind)
    drivers = dict(base.drivers)
    drivers["position"] = dataclasses.replace(drivers["position"], seed=seed)
    drivers["imu"] = dataclasses.replace(drivers["imu"], seed=seed + 1)
    cfg = dataclasses.replace(
        base,
        loop=dataclasses.replace(base.loop, rate_hz=rate_hz),
        estimator=dataclasses.replace(base.estimator, catchup_steps_per_tick=k),
        drivers=drivers,
    )
    clock = VirtualClock()
    host = sim_host(cfg)
    assert host is not None
    world = host.world
    pos_e: list[float] = []
    fil_e: list[float] = []
    yaw_e: list[float] = []
    ticks: list[list[Call]] = []
    steps: list[int] = []
    windows: list[tuple[int, int]] = []  # per fix: the ticks from its arrival to its landing
    open_at = [-1]
    last = [0, 0, 0]  # catchup_steps, fix calls, corrections_landed

    def observe(tick: int, now_s: float, tau_r: float, tau_l: float, state: str) -> None:
        est = rt.estimator
        assert isinstance(est, RecordingEstimator)
        i = len(ticks)
        fixed = any(kind == 2 for kind, _ in est.calls)
        ticks.append(est.calls)
        est.calls = []
        steps.append(est.catchup_steps - last[0])
        landed = est.corrections_landed != last[2]
        last[0], last[2] = est.catchup_steps, est.corrections_landed
        if fixed and est.initialised:
            if open_at[0] >= 0:  # a new fix before the last one landed: it counts from here on
                windows.append((open_at[0], i))
            open_at[0] = i
        if open_at[0] >= 0 and (landed or not est.catching_up):
            windows.append((open_at[0], i + 1))
            open_at[0] = -1
        if not est.initialised:
            return
        truth = world.state()
        x, y, yaw = est.pose()
        s = est.state()
        pos_e.append(math.hypot(x - truth.x_p_m, y - truth.y_p_m))
        fil_e.append(math.hypot(s[0] - truth.x_p_m, s[1] - truth.y_p_m))
        yaw_e.append(wrap_angle(yaw - truth.phi_rad))

    ports = virtual_time_ports(cfg, host, clock, tick_observers=[observe])
    rt = Runtime(cfg, ports)
    rt.estimator = RecordingEstimator(cfg.estimator)
    rt.run(duration_s if duration_s is not None else sc.setup.duration_s)
    t, replayed = time_ticks(cfg.estimator, ticks, repeats)
    if REPLAY_CLASS is PoseEstimator:  # the replay is the loop's estimator again, bit for bit
        assert replayed.state() == rt.estimator.state() and replayed.covariance() == rt.estimator.covariance()
    fix_worst = [float(t[a:b].max()) for a, b in windows if b > a]
    land = [b - a - 1 for a, b in windows]

    def rms(v: list[float]) -> float:
        a = np.asarray(v)
        return float(math.sqrt(float(np.mean(a * a))))

    return {
        "pos_rms_m": rms(pos_e),
        "filter_pos_rms_m": rms(fil_e),
        "yaw_rms_rad": rms(yaw_e),
        "tick_p50_us": float(np.percentile(t, 50)),
        "tick_p99_us": float(np.percentile(t, 99)),
        "tick_max_us": float(t.max()),
        "fix_worst_median_us": statistics.median(fix_worst) if fix_worst else math.nan,
        "fix_worst_max_us": max(fix_worst) if fix_worst else math.nan,
        "max_steps_per_tick": max(steps),
        "land_ticks_mean": statistics.fmean(land) if land else math.nan,
        "land_ticks_max": max(land) if land else 0,
        "fixes": len(fix_worst),
        "ticks": len(ticks),
    }


def aggregate(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Means over seeds; the maxima as the worst seed."""
    out: dict[str, Any] = {key: float(np.mean([r[key] for r in runs])) for key in runs[0]}
    for key in ("tick_max_us", "fix_worst_max_us", "max_steps_per_tick", "land_ticks_max"):
        out[key] = max(r[key] for r in runs)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.estimator_catchup", description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--scenarios", default=",".join(DEFAULT_SCENARIOS))
    ap.add_argument("--rates", default="500,1000", help="loop rates in Hz (default 500,1000)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=None, help="s (default: each scenario's own)")
    ap.add_argument("--repeats", type=int, default=5, help="timed replays of each run (default 5)")
    ap.add_argument("--k", type=int, default=EstimatorSettings().catchup_steps_per_tick, help="K after")
    args = ap.parse_args(argv)
    rates = parse_rates(ap, args.rates)
    scenarios = [s for s in args.scenarios.split(",") if s]
    results: list[dict[str, Any]] = []
    for name in scenarios:
        for rate in rates:
            pair = {}
            for label, k in (("before", 0), ("after", args.k)):
                runs = [
                    run(name, rate, seed, k, args.duration, args.repeats) for seed in range(1, args.seeds + 1)
                ]
                pair[label] = aggregate(runs)
            results.append({"scenario": name, "rate_hz": rate, **pair})
    ok = True
    rows: list[list[object]] = []
    for r in results:
        b, a = r["before"], r["after"]
        for key in ("pos_rms_m", "yaw_rms_rad"):
            if not abs(a[key] - b[key]) <= RMS_TOLERANCE * b[key]:
                ok = False
        if a["max_steps_per_tick"] > args.k:
            ok = False
        for label, d in (("before", b), ("after", a)):
            rows.append(
                [
                    r["scenario"],
                    f"{r['rate_hz']:g}",
                    label,
                    f"{100 * d['pos_rms_m']:.3f}",
                    f"{1000 * d['yaw_rms_rad']:.2f}",
                    f"{100 * d['filter_pos_rms_m']:.3f}",
                    f"{d['tick_p50_us']:.1f} / {d['tick_p99_us']:.1f} / {d['tick_max_us']:.0f}",
                    f"{d['fix_worst_median_us']:.0f} / {d['fix_worst_max_us']:.0f}",
                    f"{d['max_steps_per_tick']:.0f}",
                    f"{d['land_ticks_mean']:.1f} / {d['land_ticks_max']:.0f}",
                ]
            )
    headers = [
        "scenario",
        "Hz",
        "",
        "pos RMS cm",
        "yaw RMS mrad",
        "filter pos RMS cm",
        "tick p50 / p99 / max us",
        "fix worst tick median / max us",
        "max steps/tick",
        "land ticks mean / max",
    ]
    worst = max(
        abs(r["after"][key] / r["before"][key] - 1.0) for r in results for key in ("pos_rms_m", "yaw_rms_rad")
    )
    message = (
        f"K = {args.k}: RMS after within {100 * worst:.1f} % of before (limit {100 * RMS_TOLERANCE:g} %), "
        f"at most {max(r['after']['max_steps_per_tick'] for r in results):.0f} steps a tick "
        f"(before {max(r['before']['max_steps_per_tick'] for r in results):.0f})"
    )
    if args.json:
        emit_json(
            {
                "benchmark": "estimator_catchup",
                "machine": machine_description(),
                "seeds": args.seeds,
                "k": args.k,
                "results": results,
            }
        )
    else:
        print_table(headers, rows)
    return verdict(ok, message, json_mode=args.json)


if __name__ == "__main__":
    sys.exit(main())
