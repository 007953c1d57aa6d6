"""Monte Carlo of the closed loop: N drawn runs x the controllers, each with its twin, vectorised.

Lanes have the shape (2, C, N): axis 0 is the run (0) and its twin (1), axis 1 the controller, axis 2
the draw (control/mc_draws.py). The twin has the run's start, reference, torque limit, controller and
sensor noise, but no slip, no load and the nominal plant (docs/model.md, "Monte Carlo"): the distance
between the two is the error the disturbances caused. One BatchPlant integrates all lanes; each
controller steps its (2, N) slice.

Sensing: the true pose of P plus noise, the wheel rates plus noise; for controllers that use the
body's motion an idealised estimator: the true delta_v and the true skid u, each through a
first-order low-pass (time constant ``ESTIMATE_TAU_S``, exact discretisation, started at the true
value), plus noise, and the true yaw rate plus gyro noise. The torque command is clipped to the
torque limit and the controller told what was applied, as control.simulation.simulate does.

Metrics per lane (the definitions of control.metrics where they exist): rmse_m, max_error_m,
steady_state_error_m (RMS over the samples t >= 0.8 T), disturbance_rms_m and disturbance_max_m
(distance to the twin), torque_tv (N m/s, both wheels), energy_j, and diverged (non-finite, or an
error above ``DIVERGED_ERROR_M`` at any sample).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from control.asmc import AsmcController, AsmcGains, Switching
from control.batch_controllers import (
    BatchAsmc,
    BatchController,
    BatchKinematic,
    BatchMeasurement,
    BatchPi,
    BatchReference,
    kinematic_law,
)
from control.batch_plant import Array, BatchPlant
from control.eso import LinearEso
from control.mc_draws import BatchSlip, McDraws, noise_chunks, reference_table, run_noise
from control.params import PAPER_ROBOT, KinematicGains
from control.pi import PiController, PiGains
from control.plant import Plant
from control.simulation import SimSetup, TrackingController
from control.types import Measurement, Reference

#: The robot's torque limit (N m), applied to every controller.
TORQUE_LIMIT_NM = 20.0
DIVERGED_ERROR_M = 5.0
ESTIMATE_TAU_S = 0.2
OBSERVER_BANDWIDTH_RADPS = 20.0
KINEMATIC = KinematicGains()
#: The sliding gains outside the paper study: tanh, boundary layer 0.05 (docs/model.md).
ASMC_GAINS = AsmcGains(switching=Switching.TANH, boundary_layer=0.05)
#: PI from the model (w_n = 10 rad/s, damping 1), its anti-windup at the robot's torque limit.
PI_GAINS = PiGains.from_bandwidth(PAPER_ROBOT, torque_limit_nm=TORQUE_LIMIT_NM)
KINDS: tuple[str, ...] = ("asmc", "eso-asmc", "pi")
METRICS = (
    "rmse_m",
    "max_error_m",
    "steady_state_error_m",
    "disturbance_rms_m",
    "disturbance_max_m",
    "torque_tv",
    "energy_j",
)


def batch_controller(kind: str, shape: tuple[int, ...]) -> BatchController:
    """The vectorised controller of ``kind`` on the nominal model (Table 1)."""
    if kind == "asmc":
        return BatchAsmc(shape, PAPER_ROBOT, KINEMATIC, ASMC_GAINS)
    if kind == "eso-asmc":
        return BatchAsmc(shape, PAPER_ROBOT, KINEMATIC, ASMC_GAINS, OBSERVER_BANDWIDTH_RADPS)
    if kind == "pi":
        return BatchPi(shape, PAPER_ROBOT, KINEMATIC, PI_GAINS)
    raise ValueError(f"unknown controller kind {kind!r}; the Monte Carlo runs {', '.join(KINDS)}")


def scalar_controller(kind: str) -> TrackingController:
    """The scalar controller batch_controller(kind) vectorises (same gains)."""
    if kind == "asmc":
        return AsmcController(PAPER_ROBOT, KINEMATIC, ASMC_GAINS)
    if kind == "eso-asmc":
        obs = (LinearEso(OBSERVER_BANDWIDTH_RADPS), LinearEso(OBSERVER_BANDWIDTH_RADPS))
        return AsmcController(PAPER_ROBOT, KINEMATIC, ASMC_GAINS, obs)
    if kind == "pi":
        return PiController(PAPER_ROBOT, KINEMATIC, PI_GAINS)
    raise ValueError(f"unknown controller kind {kind!r}; the Monte Carlo runs {', '.join(KINDS)}")


def initial_state(draws: McDraws, dt_s: float) -> tuple[Array, Array, Array, Array, Array]:
    """Start of every run: (x_p, y_p, phi, v, w), each (N,): the reference's start plus the offset."""
    ref0 = reference_table(dt_s, dt_s)[0][:, draws.trajectory]  # (7, N) at t = 0
    off = draws.offset
    return ref0[0] + off[0], ref0[1] + off[1], ref0[2] + off[2], ref0[3].copy(), ref0[4].copy()


def run_setup(draws: McDraws, i: int, dt_s: float, twin: bool = False) -> SimSetup:
    """Run i (or its twin) as a control.simulation.SimSetup for the scalar simulator (no sensor noise)."""
    from control.mc_draws import TRAJECTORIES
    from control.slip import NoSlip

    x0, y0, p0, v0, w0 = (float(a[i]) for a in initial_state(draws, dt_s))
    if twin:
        return SimSetup(
            TRAJECTORIES[int(draws.trajectory[i])], NoSlip(), draws.duration_s, dt_s, (x0, y0, p0), (v0, w0),
            torque_limit_nm=TORQUE_LIMIT_NM,
        )  # fmt: skip
    return SimSetup(
        TRAJECTORIES[int(draws.trajectory[i])],
        draws.run_slip(i),
        draws.duration_s,
        dt_s,
        (x0, y0, p0),
        (v0, w0),
        PAPER_ROBOT.scaled(float(draws.mass_scale[i]), float(draws.inertia_scale[i])),
        (float(draws.load_r[i]), float(draws.load_l[i])),
        (float(draws.ripple_nm[i]), float(draws.ripple_nm[i])),
        float(draws.ripple_hz[i]),
        float(draws.rolling[i]),
        torque_limit_nm=TORQUE_LIMIT_NM,
    )


@dataclass(slots=True)
class McResult:
    """Per-controller metrics of the runs: metrics[name] is (C, N); diverged is (C, N)."""

    kinds: tuple[str, ...]
    draws: McDraws
    dt_s: float
    metrics: dict[str, Array]
    diverged: np.ndarray[Any, np.dtype[np.bool_]]
    signals: dict[str, Array] = field(default_factory=dict)  # with record: (n + 1, 2, C, N)

    def summary(self) -> dict[str, Any]:
        """p50 / p95 / max of every metric per controller, over the runs that did not diverge."""
        out: dict[str, Any] = {}
        for c, kind in enumerate(self.kinds):
            ok = ~self.diverged[c]
            entry: dict[str, Any] = {"runs": int(self.draws.n), "diverged": int((~ok).sum())}
            for name in METRICS:
                vals = self.metrics[name][c][ok]
                if vals.size == 0:
                    entry[name] = {"p50": None, "p95": None, "max": None}
                    continue
                p50, p95 = np.percentile(vals, [50.0, 95.0])
                entry[name] = {"p50": float(p50), "p95": float(p95), "max": float(vals.max())}
            out[kind] = entry
        return out


def merge_results(parts: Sequence[McResult], draws: McDraws) -> McResult:
    """One result from the results of consecutive shards of ``draws`` (same kinds and dt)."""
    first = parts[0]
    metrics = {k: np.concatenate([p.metrics[k] for p in parts], axis=-1) for k in first.metrics}
    diverged = np.concatenate([p.diverged for p in parts], axis=-1)
    return McResult(first.kinds, draws, first.dt_s, metrics, diverged)


def run_monte_carlo(
    draws: McDraws,
    kinds: Sequence[str] = KINDS,
    *,
    dt_s: float = 0.001,
    torque_limit_nm: float = TORQUE_LIMIT_NM,
    record: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> McResult:
    """Every run of ``draws`` with every controller of ``kinds`` and its twin, all lanes at once."""
    if not (math.isfinite(dt_s) and 0.0 < dt_s <= 0.1):
        raise ValueError(f"dt_s must be in (0, 0.1], got {dt_s!r}")
    n_runs, n_ctl = draws.n, len(kinds)
    shape = (2, n_ctl, n_runs)
    steps = round(draws.duration_s / dt_s)
    p = PAPER_ROBOT
    r, b = p.wheel_radius_m, p.half_track_m

    def run_twin(run: Array, twin: float) -> Array:
        """(2, 1, N): the run's value, the twin's."""
        out: Array = np.empty((2, 1, n_runs))
        out[0, 0], out[1, 0] = run, twin
        return out

    batch_slip = BatchSlip(draws)

    def slip(t: float, out: Array) -> None:
        out[:, 0, 0] = batch_slip.sample(t)  # the twin's half of the buffer stays zero

    plant = BatchPlant(
        shape,
        p,
        mass_kg=run_twin(p.mass_kg * draws.mass_scale, p.mass_kg),
        inertia_kgm2=run_twin(p.inertia_kgm2 * draws.inertia_scale, p.inertia_kgm2),
        slip=slip,
        slip_shape=(2, 1, n_runs),
        load_torque_nm=(run_twin(draws.load_r, 0.0), run_twin(draws.load_l, 0.0)),
        load_ripple_nm=(run_twin(draws.ripple_nm, 0.0), run_twin(draws.ripple_nm, 0.0)),
        load_ripple_hz=run_twin(draws.ripple_hz, 0.0),
        rolling_resistance=run_twin(draws.rolling, 0.0),
    )
    x0, y0, phi0, v0, w0 = initial_state(draws, dt_s)
    plant.reset(x0, y0, phi0, v0, w0)
    ctls = [batch_controller(k, (2, n_runs)) for k in kinds]
    for ctl in ctls:
        ctl.reset(np.broadcast_to(v0, (2, n_runs)), np.broadcast_to(w0, (2, n_runs)))
    shared_law = any(ctl.standard_law for ctl in ctls)
    table = reference_table(draws.duration_s, dt_s)
    traj = draws.trajectory
    sigma = draws.noise_sigma
    alpha = 1.0 - math.exp(-dt_s / ESTIMATE_TAU_S)
    k_ss = round(0.8 * steps)

    z = np.zeros(shape)
    e2, e_max, e2_ss = z.copy(), z.copy(), z.copy()
    d2, d_max = np.zeros(shape[1:]), np.zeros(shape[1:])
    tv, energy = np.zeros(shape[1:]), np.zeros(shape[1:])
    diverged = np.zeros(shape, dtype=np.bool_)
    tau_r, tau_l = np.zeros(shape), np.zeros(shape)
    prev_r, prev_l = np.zeros(shape[1:]), np.zeros(shape[1:])
    rec: dict[str, list[Array]] = {k: [] for k in ("x", "y", "phi", "v", "w", "tau_r", "tau_l")}
    est_dv = est_u = np.zeros(n_runs)
    noise_iter = noise_chunks(draws, steps + 1)
    chunk: Array = np.empty((0, 8, n_runs))
    row = 0
    with np.errstate(all="ignore"):
        for k in range(steps + 1):
            if row == chunk.shape[0]:
                chunk, row = next(noise_iter) * sigma, 0
            nz = chunk[row]
            row += 1
            sl = plant.slip_sample()[:, 0, 0]  # the runs' slip at t_k (the twins have none)
            dv_true = r * (sl[1] + sl[2]) * 0.5
            dw_true = r * (sl[1] - sl[2]) / (2.0 * b)
            if k == 0:
                est_dv, est_u = dv_true.copy(), sl[0].copy()
            else:
                est_dv = est_dv + alpha * (dv_true - est_dv)
                est_u = est_u + alpha * (sl[0] - est_u)
            xp, yp, phi, v, w = plant.x_p, plant.y_p, plant.phi, plant.v, plant.w
            ref_k = table[k][:, traj]
            ref = BatchReference(*ref_k)
            meas = BatchMeasurement(
                xp + nz[2],
                yp + nz[3],
                phi + nz[4],
                v + r * (nz[0] + nz[1]) * 0.5,
                w + r * (nz[0] - nz[1]) / (2.0 * b),
                run_twin(est_dv, 0.0) + nz[5],
                run_twin(est_u, 0.0) + nz[6],
                w - run_twin(dw_true, 0.0) + nz[7],
            )
            # One kinematic law for every lane of the controllers that share it (the gains are one).
            kin = kinematic_law(KINEMATIC, meas, ref) if shared_law else None
            for c, ctl in enumerate(ctls):
                m_c = BatchMeasurement(*(a[:, min(c, a.shape[1] - 1)] for a in meas))
                kin_c = (
                    BatchKinematic(*(a[:, c] for a in kin)) if kin is not None and ctl.standard_law else None
                )
                tr, tl = ctl.update(m_c, ref, dt_s, kin_c)
                tr = np.clip(tr, -torque_limit_nm, torque_limit_nm)
                tl = np.clip(tl, -torque_limit_nm, torque_limit_nm)
                ctl.applied(tr, tl)
                tau_r[:, c] = tr
                tau_l[:, c] = tl
            # Metrics of sample k (the torque of sample k is held over [t_k, t_k+1)).
            ex, ey = ref_k[0] - xp, ref_k[1] - yp
            e_sq = ex * ex + ey * ey
            e2 += e_sq
            if k >= k_ss:
                e2_ss += e_sq
            np.fmax(e_max, e_sq, out=e_max)
            diverged |= ~(e_sq <= DIVERGED_ERROR_M**2)
            dx, dy = xp[0] - xp[1], yp[0] - yp[1]
            dd = dx * dx + dy * dy
            d2 += dd
            np.fmax(d_max, dd, out=d_max)
            tr0, tl0 = tau_r[0], tau_l[0]
            if k > 0:
                tv += np.abs(tr0 - prev_r) + np.abs(tl0 - prev_l)
            prev_r, prev_l = tr0.copy(), tl0.copy()
            if k < steps:
                v_0, w_0 = v[0], w[0]
                energy += (np.abs(tr0 * (v_0 + b * w_0) / r) + np.abs(tl0 * (v_0 - b * w_0) / r)) * dt_s
            if record:
                for key, val in (("x", xp), ("y", yp), ("phi", phi), ("v", v), ("w", w)):
                    rec[key].append(val.copy())
                rec["tau_r"].append(tau_r.copy())
                rec["tau_l"].append(tau_l.copy())
            if k < steps:
                plant.step(tau_r, tau_l, dt_s)
            if progress is not None and (k % 1000 == 0 or k == steps):
                progress(k, steps)
        n_samples = steps + 1
        metrics = {
            "rmse_m": np.sqrt(e2[0] / n_samples),
            "max_error_m": np.sqrt(e_max[0]),
            "steady_state_error_m": np.sqrt(e2_ss[0] / (steps + 1 - k_ss)),
            "disturbance_rms_m": np.sqrt(d2 / n_samples),
            "disturbance_max_m": np.sqrt(d_max),
            "torque_tv": tv / (steps * dt_s),
            "energy_j": energy,
        }
        div = diverged[0] | ~np.isfinite(metrics["rmse_m"]) | ~np.isfinite(metrics["energy_j"])
    signals = {key: np.array(vals) for key, vals in rec.items()} if record else {}
    return McResult(tuple(kinds), draws, dt_s, metrics, div, signals)


def scalar_run(
    draws: McDraws, i: int, kind: str, *, dt_s: float = 0.001, twin: bool = False
) -> dict[str, Array]:
    """Run i (or its twin) with the scalar classes (Plant and the controller of control/), the same
    sensing as run_monte_carlo: the reference the batch must reproduce. Signals (n + 1,): x, y, phi,
    v, w (true P and zeta), tau_r, tau_l (applied)."""
    setup = run_setup(draws, i, dt_s, twin)
    plant = Plant(
        setup.plant_params,
        setup.slip,
        load_torque_nm=setup.load_torque_nm,
        load_ripple_nm=setup.load_ripple_nm,
        load_ripple_hz=setup.load_ripple_hz,
        rolling_resistance=setup.rolling_resistance,
    )
    plant.reset(*setup.initial_pose, *setup.initial_velocity)
    ctl = scalar_controller(kind)
    ctl.reset(*setup.initial_velocity)
    steps = round(setup.duration_s / dt_s)
    nz = run_noise(draws, i, steps + 1) * draws.noise_sigma[:, i]
    r, b = PAPER_ROBOT.wheel_radius_m, PAPER_ROBOT.half_track_m
    alpha = 1.0 - math.exp(-dt_s / ESTIMATE_TAU_S)
    lim = TORQUE_LIMIT_NM
    est_dv = est_u = 0.0
    rows: list[tuple[float, ...]] = []
    for k in range(steps + 1):
        st = plant.state()
        sl = setup.slip.sample(st.t_s)
        dv = r * (sl.theta_r_radps + sl.theta_l_radps) * 0.5
        if k == 0:
            est_dv, est_u = dv, sl.u_mps
        else:
            est_dv += alpha * (dv - est_dv)
            est_u += alpha * (sl.u_mps - est_u)
        n = nz[k]
        ref: Reference = setup.trajectory.sample(k * dt_s)
        meas = Measurement(
            st.x_p_m + n[2],
            st.y_p_m + n[3],
            st.phi_rad + n[4],
            st.v_mps + r * (n[0] + n[1]) * 0.5,
            st.w_radps + r * (n[0] - n[1]) / (2.0 * b),
            est_dv + n[5],
            est_u + n[6],
            st.yaw_rate_radps + n[7],
        )
        cmd = ctl.update(meas, ref, dt_s)
        tr = min(lim, max(-lim, cmd.right_nm))
        tl = min(lim, max(-lim, cmd.left_nm))
        ctl.applied(tr, tl)
        rows.append((st.x_p_m, st.y_p_m, st.phi_rad, st.v_mps, st.w_radps, tr, tl))
        if k < steps:
            plant.step(tr, tl, dt_s)
    data = np.array(rows)
    return {key: data[:, j].copy() for j, key in enumerate(("x", "y", "phi", "v", "w", "tau_r", "tau_l"))}
