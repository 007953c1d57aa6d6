"""Per-call latency of the ESO-ASMC controller step (kinematic law included), against a numpy formulation.

Usage: ``python -m bench.controller_step [--steps N] [--warmup N] [--seed N] [--json]``

What is timed: ``AsmcController(observers=(LinearEso(20.0), LinearEso(20.0))).update(m, ref, 0.001)``,
each call bracketed by ``time.perf_counter_ns`` (so the figures include one timer read, reported as
``timer_overhead_ns``), over ``--steps`` calls (default 200_000) after ``--warmup`` untimed calls and a
reset. The inputs are built before any timing: the measured pose and velocity of two closed-loop runs
(PAPER_LINE and PAPER_CIRCLE under PaperSlip, 10 s each at 1 kHz), cycled, each step with fresh
deterministic pseudo-random sensor noise, so that every call sees a different input and the sliding
surfaces change sign as they do in a real loop. After each call the controller is told the torque the
recorded run applied (``applied()``, untimed), as the runtime does, so the observers see a consistent
plant response. The garbage collector is off while timing (it is the compute time that is measured,
not the collector's pauses).

In the same run: ``NumpyEsoAsmc``, the same law written with numpy arrays (q_e by a 3x3 rotation,
zeta_c_dot by Jacobian products, both ESO channels stacked as Phi @ Z + Gamma @ U with Phi, Gamma from a
matrix exponential, the ASMC by M_bar, V_bar and T_bar^-1 products and np.sign); both must give the
same torques on the same inputs (np.allclose, rtol 1e-9, atol 1e-9 N m). ASMC alone and the PI
baseline are timed for reference.

Output (bench/common.py): a table on stdout, or with ``--json`` one JSON object on stdout and the
verdict on stderr. Exit 0 when the float ESO-ASMC median is <= 5 us and the torques agree, else 1.
"""

from __future__ import annotations

import argparse
import gc
import math
import random
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from wmr.control.asmc import AsmcController, AsmcGains
from wmr.control.controller import ZERO_STATUS, ControllerStatus, ControlStep, TrackingController
from wmr.control.eso import LinearEso
from wmr.control.model import reduced_inertia, reduced_input
from wmr.control.params import PAPER_ROBOT, KinematicGains, RobotParams
from wmr.control.pi import PiController
from wmr.control.simulation import SimSetup, simulate
from wmr.control.slip import PaperSlip
from wmr.control.slip_asmc import SlipAsmcController
from wmr.control.trajectories import PAPER_CIRCLE, PAPER_LINE
from wmr.control.types import ZERO_TORQUE_INVALID, Measurement, Reference, WheelTorques

# The helpers every benchmark shares: an import list, not logic.
from bench.common import (
    TimingStats,
    emit_json,
    environment,
    environment_line,
    print_table,
    timing_stats,
    verdict,
)

Array = NDArray[np.float64]
Inputs = list[tuple[Measurement, Reference, float, float]]

TARGET_US = 5.0
DT_S = 0.001
BANDWIDTH_RADPS = 20.0
RTOL = 1e-9
ATOL_NM = 1e-9
# Sensor noise (1 sigma) added to the recorded runs: pose of P, heading, encoder v and w.
NOISE = (0.5e-3, 0.5e-3, 1e-3, 2e-3, 1e-2)


class NumpyEsoAsmc:
    """The ESO-ASMC law of control/asmc.py (sign switching, no integral limit), written with numpy arrays."""

    name = "eso-asmc-numpy"
    # The TrackingController protocol's status (not used by the benchmark): always zeros.
    status: ControllerStatus = ZERO_STATUS

    def __init__(
        self,
        params: RobotParams = PAPER_ROBOT,
        kinematic: KinematicGains | None = None,
        gains: AsmcGains | None = None,
        bandwidth_radps: float = BANDWIDTH_RADPS,
    ) -> None:
        kin = kinematic if kinematic is not None else KinematicGains()
        g = gains if gains is not None else AsmcGains()
        self.k1, self.k2, self.k3 = kin.k1, kin.k2, kin.k3
        self.m_bar = reduced_inertia(params)
        self.m_bar_inv = np.linalg.inv(self.m_bar)
        t_bar = reduced_input(params)
        self.t_bar_inv = np.linalg.inv(t_bar)
        self.s2 = self.m_bar_inv @ t_bar
        self.md = params.mass_kg * params.centroid_offset_m
        self.skew = np.array([[0.0, -1.0], [1.0, 0.0]])
        self.lam = np.array([g.lambda_v, g.lambda_w])
        self.mu0 = np.array([g.mu_v, g.mu_w])
        self.eta, self.mu_min, self.mu_max = g.eta, g.mu_min, g.mu_max
        self.wo = bandwidth_radps
        self._dt = -1.0
        self.a_d = np.eye(2)
        self.gain = np.zeros(2)
        self.reset()

    def reset(self, v_mps: float = 0.0, w_radps: float = 0.0) -> None:
        # Z: rows (zeta estimate, D estimate), columns (channel v, channel w).
        self.z = np.array([[v_mps, w_radps], [0.0, 0.0]])
        self.integral = np.zeros(2)
        self.mu_hat = self.mu0.copy()
        self.f_prev = np.zeros(2)
        self.tau_prev = np.zeros(2)
        self.started = False

    def applied(self, tau_r_nm: float, tau_l_nm: float) -> None:
        if math.isfinite(tau_r_nm) and math.isfinite(tau_l_nm):
            self.tau_prev = np.array([tau_r_nm, tau_l_nm])

    def _discretise(self, dt: float) -> None:
        # Exact channel model x = (zeta, D): x[k+1] = A x[k] + B g[k]; current estimator gain L.
        p = np.exp(-self.wo * dt)
        self.a_d = np.array([[1.0, dt], [0.0, 1.0]])
        self.b_d = np.array([dt, 0.0])
        self.gain = np.array([1.0 - p * p, (1.0 - p) ** 2 / dt])
        self._dt = dt

    def update(self, m: Measurement, ref: Reference, dt_s: float) -> ControlStep:
        q = np.array([m.x_m, m.y_m, m.phi_rad])
        zeta = np.array([m.v_mps, m.w_radps])
        q_d = np.array([ref.x_m, ref.y_m, ref.phi_rad])
        zeta_d = np.array([ref.v_mps, ref.w_radps])
        zeta_d_dot = np.array([ref.v_dot, ref.w_dot])
        if not (
            dt_s > 0.0
            and math.isfinite(dt_s)
            and np.isfinite(q).all()
            and np.isfinite(zeta).all()
            and np.isfinite(q_d).all()
            and np.isfinite(zeta_d).all()
            and np.isfinite(zeta_d_dot).all()
        ):
            return ZERO_TORQUE_INVALID, ZERO_STATUS
        if dt_s != self._dt:
            self._discretise(dt_s)
        if self.started:
            g_in = self.f_prev + self.s2 @ self.tau_prev
            predicted = self.a_d @ self.z + np.outer(self.b_d, g_in)
            z = predicted + np.outer(self.gain, zeta - predicted[0])
        else:
            z = np.vstack((zeta, np.zeros(2)))
        d_hat = z[1]

        # Kinematic law (11)-(14).
        c, s = np.cos(q[2]), np.sin(q[2])
        rot = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        q_e = rot @ (q_d - q)
        q_e[2] = np.mod(q_e[2] + np.pi, 2.0 * np.pi) - np.pi
        xe, ye, pe = q_e
        vd, wd = zeta_d
        cpe, spe = np.cos(pe), np.sin(pe)
        lateral = self.k2 * ye + self.k3 * spe
        zeta_c = np.array([vd * cpe + self.k1 * xe, wd + vd * lateral])
        q_e_dot = np.array([vd * cpe, vd * spe, wd]) + np.array([[-1.0, ye], [0.0, -xe], [0.0, -1.0]]) @ zeta
        dzc_dqe = np.array([[self.k1, 0.0, -vd * spe], [0.0, vd * self.k2, vd * self.k3 * cpe]])
        dzc_dzd = np.array([[cpe, 0.0], [lateral, 1.0]])
        zeta_c_dot = dzc_dqe @ q_e_dot + dzc_dzd @ zeta_d_dot

        # Sliding surface, adaptation, torque (24)-(27) with the ESO compensation.
        e = zeta_c - zeta
        integral = self.integral + e * dt_s
        s_vec = e + self.lam * integral
        mu = np.clip(self.mu_hat + self.eta * np.abs(s_vec) * dt_s, self.mu_min, self.mu_max)
        v_bar = self.md * zeta[1] * self.skew
        f = -self.m_bar_inv @ v_bar @ zeta
        a = zeta_c_dot - f + self.lam * e + mu * np.sign(s_vec) - d_hat
        tau = self.t_bar_inv @ (self.m_bar @ a)
        if not np.isfinite(tau).all():
            return ZERO_TORQUE_INVALID, ZERO_STATUS
        self.z = z
        self.started = True
        self.integral, self.mu_hat, self.f_prev, self.tau_prev = integral, mu, f, tau
        return WheelTorques(float(tau[0]), float(tau[1]), True), ZERO_STATUS


def eso_asmc() -> AsmcController:
    return AsmcController(observers=(LinearEso(BANDWIDTH_RADPS), LinearEso(BANDWIDTH_RADPS)))


def build_inputs(steps: int, seed: int) -> Inputs:
    """(Measurement, Reference, applied tau_r, tau_l) from two recorded closed-loop runs, cycled.

    Each step gets fresh sensor noise. The recorded torque is what the replay tells the controller was
    applied (as the runtime does after each update), so the observer sees a consistent plant response.
    """
    base: list[tuple[float, float, float, float, float, Reference, float, float]] = []
    for traj in (PAPER_LINE, PAPER_CIRCLE):
        s = simulate(SimSetup(traj, PaperSlip(), duration_s=10.0, dt_s=DT_S), eso_asmc()).signals
        for k in range(s["t"].size):
            ref = traj.sample(float(s["t"][k]))
            base.append(
                (
                    float(s["x"][k]),
                    float(s["y"][k]),
                    float(s["phi"][k]),
                    float(s["v"][k]),
                    float(s["w"][k]),
                    ref,
                    float(s["tau_r"][k]),
                    float(s["tau_l"][k]),
                )
            )
    rng = random.Random(seed)
    gauss = rng.gauss
    nx, ny, nphi, nv, nw = NOISE
    n = len(base)
    out: Inputs = []
    for i in range(steps):
        x, y, phi, v, w, ref, tau_r, tau_l = base[i % n]
        m = Measurement(
            x + gauss(0.0, nx),
            y + gauss(0.0, ny),
            phi + gauss(0.0, nphi),
            v + gauss(0.0, nv),
            w + gauss(0.0, nw),
        )
        out.append((m, ref, tau_r, tau_l))
    return out


def time_controller(
    ctl: TrackingController, inputs: Inputs, warmup: int
) -> tuple[list[int], list[WheelTorques]]:
    """Warm up, reset, then time every update() call (applied() untimed); returns durations (ns), torques."""
    upd = ctl.update
    dt = DT_S
    told = ctl.applied
    for m, r, tr, tl in inputs[:warmup]:
        upd(m, r, dt)
        told(tr, tl)
    ctl.reset()
    n = len(inputs)
    durations = [0] * n
    torques = [ZERO_TORQUE_INVALID] * n
    pc = time.perf_counter_ns
    gc.collect()
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        for i, (m, r, tr, tl) in enumerate(inputs):
            t0 = pc()
            tq, _ = upd(m, r, dt)
            t1 = pc()
            told(tr, tl)
            durations[i] = t1 - t0
            torques[i] = tq
    finally:
        if was_enabled:
            gc.enable()
    return durations, torques


def timer_overhead_ns(n: int = 100_000) -> float:
    """Median of back-to-back perf_counter_ns reads: the floor included in every timed call."""
    pc = time.perf_counter_ns
    d = [0] * n
    for i in range(n):
        t0 = pc()
        t1 = pc()
        d[i] = t1 - t0
    d.sort()
    return float(d[n // 2])


def _array(torques: Sequence[WheelTorques]) -> Array:
    return np.array([(t.right_nm, t.left_nm) for t in torques], dtype=np.float64)


def run(steps: int, warmup: int, seed: int) -> dict[str, Any]:
    inputs = build_inputs(steps, seed)
    overhead = timer_overhead_ns()
    results: dict[str, TimingStats] = {}
    torques: dict[str, list[WheelTorques]] = {}
    controllers: dict[str, TrackingController] = {
        "asmc_float": AsmcController(),
        "pi_float": PiController(),
        "eso_asmc_float": eso_asmc(),
        "eso_asmc_numpy": NumpyEsoAsmc(),
    }
    for key, ctl in controllers.items():
        durations, tq = time_controller(ctl, inputs, warmup)
        results[key] = timing_stats(durations)
        torques[key] = tq
    # slip-asmc on the same inputs with the body's motion filled in (its full path: skid, slip, gyro).
    body: Inputs = [
        (m._replace(v_slip_mps=0.05, u_skid_mps=0.05, yaw_rate_radps=m.w_radps - 0.02), ref, tr, tl)
        for m, ref, tr, tl in inputs
    ]
    slip = SlipAsmcController(observers=(LinearEso(100.0), LinearEso(100.0)))
    durations, _ = time_controller(slip, body, warmup)
    results["slip_asmc_float"] = timing_stats(durations)
    ref_tq, np_tq = torques["eso_asmc_float"], torques["eso_asmc_numpy"]
    a, b = _array(ref_tq), _array(np_tq)
    invalid = sum(not t.valid for t in ref_tq) + sum(not t.valid for t in np_tq)
    match = bool(np.allclose(b, a, rtol=RTOL, atol=ATOL_NM)) and invalid == 0
    float_median = results["eso_asmc_float"]["median_us"]
    return {
        "target_us": TARGET_US,
        "eso_asmc_float": results["eso_asmc_float"],
        "eso_asmc_numpy": results["eso_asmc_numpy"],
        "asmc_float": results["asmc_float"],
        "pi_float": results["pi_float"],
        "slip_asmc_float": results["slip_asmc_float"],
        "speedup_vs_numpy": results["eso_asmc_numpy"]["median_us"] / float_median,
        "max_abs_torque_diff": float(np.max(np.abs(a - b))),
        "torques_match": match,
        "invalid_steps": invalid,
        "timer_overhead_ns": overhead,
        "warmup": warmup,
        "dt_s": DT_S,
        "seed": seed,
        **environment(),
        "target_met": float_median <= TARGET_US,
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.controller_step", description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200_000, help="timed calls per controller (default 200000)")
    ap.add_argument("--warmup", type=int, default=10_000, help="untimed calls first (default 10000)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the sensor noise (default 1)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = ap.parse_args(argv)
    if args.steps < 1000 or args.warmup < 0:
        ap.error("--steps must be >= 1000 and --warmup >= 0")
    res = run(args.steps, args.warmup, args.seed)
    if args.json:
        emit_json(res)
    else:
        print(
            f"Controller step, dt = {DT_S * 1e3:g} ms, {args.steps} timed calls each after {args.warmup} "
            "warm-up calls, gc off while timing"
        )
        rows = [
            (label, st["median_us"], st["p90_us"], st["p99_us"], st["mean_us"], st["steps"])
            for label, st in (
                ("eso-asmc (float)", res["eso_asmc_float"]),
                ("eso-asmc (numpy)", res["eso_asmc_numpy"]),
                ("asmc (float)", res["asmc_float"]),
                ("pi (float)", res["pi_float"]),
                ("slip-asmc (float)", res["slip_asmc_float"]),
            )
        ]
        print_table(["controller", "median_us", "p90_us", "p99_us", "mean_us", "steps"], rows)
        print(f"speed-up of float over numpy (median): {res['speedup_vs_numpy']:.1f}x")
        print(
            f"max |torque float - numpy|: {res['max_abs_torque_diff']:.3g} N m "
            f"(allclose rtol {RTOL:g}: {res['torques_match']}), invalid steps: {res['invalid_steps']}"
        )
        print(
            f"timer overhead (median of back-to-back reads, included above): {res['timer_overhead_ns']:.0f} ns"
        )
        print(environment_line(res, numpy=True))
    med = res["eso_asmc_float"]["median_us"]
    ok = res["target_met"] and res["torques_match"]
    parts = [f"ESO-ASMC float median {med:.2f} us {'<=' if res['target_met'] else '>'} {TARGET_US:g} us"]
    if not res["torques_match"]:
        parts.append(
            f"float and numpy torques DIFFER (max {res['max_abs_torque_diff']:.3g} N m, "
            f"{res['invalid_steps']} invalid steps)"
        )
    return verdict(ok, "; ".join(parts), json_mode=args.json)


if __name__ == "__main__":
    sys.exit(main())
