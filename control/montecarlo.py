"""Monte Carlo of the closed loop: N drawn runs x the controllers, each with its twin, vectorised.

Lanes have the shape (2, C, N): axis 0 is the run (0) and its twin (1), axis 1 the controller, axis 2
the draw (control/mc_draws.py). The twin has the run's start, reference, torque limit, controller and
sensor noise, but no slip, no load and the nominal plant (docs/model.md, "Monte Carlo"): the distance
between the two is the error the disturbances caused. One BatchPlant integrates all lanes; each
controller steps its (2, N) slice.

Sensing: the true pose of P plus noise, the wheel rates plus noise; for controllers that take the
body's motion (slip-asmc) the idealised estimator of control/simulation.py (the pure ``wmr sim``):
the true delta_v and the true skid u through a first-order low-pass of time constant
BODY_MOTION_LAG_S (exact discretisation, started at zero: the estimator starts knowing no slip; the
measurement at t_k sees the filter fed up to t_k-1), plus noise; the true yaw rate plus gyro noise.
The torque command is clipped to the torque limit and the controller told what was applied, as
wmr.control.simulation.simulate does.

Metrics per lane (the definitions of wmr.control.metrics where they exist): rmse_m, max_error_m,
steady_state_error_m (RMS over the samples t >= 0.8 T), disturbance_rms_m and disturbance_max_m
(distance to the twin), torque_tv (N m/s, both wheels), energy_j, and diverged (non-finite, or an
error above wmr.control.metrics.divergence_bound_m of the run's initial error, max(5 m, 2 e(0)), at any
sample: the rule of ``wmr sim``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from wmr.control.asmc import AsmcController, AsmcGains, Switching
from wmr.control.batch_controllers import (
    BatchAsmc,
    BatchController,
    BatchKinematic,
    BatchMeasurement,
    BatchPi,
    BatchReference,
    BatchSlipAsmc,
    kinematic_law,
)
from wmr.control.batch_plant import Array, BatchPlant
from wmr.control.controller import TrackingController
from wmr.control.eso import LinearEso
from wmr.control.mc_draws import BatchSlip, McDraws, noise_ticks, reference_table, run_noise
from wmr.control.metrics import DIVERGENCE_MIN_M
from wmr.control.params import PAPER_ROBOT, KinematicGains
from wmr.control.pi import PiController, PiGains
from wmr.control.simulation import BODY_MOTION_LAG_S, SimSetup
from wmr.control.slip_asmc import SlipAsmcController, SlipCompensation
from wmr.control.types import Measurement, Reference

#: The robot's torque limit (N m), applied to every controller.
TORQUE_LIMIT_NM = 20.0
OBSERVER_BANDWIDTH_RADPS = 20.0
#: slip-asmc's observer (wmr.runtime.config.controller.SlipConfig's default) and its compensation.
SLIP_OBSERVER_BANDWIDTH_RADPS = 100.0
SLIP_COMPENSATION = SlipCompensation()
#: SlipConfig's own boundary layer (wmr.runtime.config.controller), over ASMC_GAINS below.
SLIP_BOUNDARY_LAYER = 0.2
KINEMATIC = KinematicGains()
#: The sliding gains outside the paper study, wmr.runtime.config.controller.DEFAULT_ASMC (what ``wmr sim``
#: runs): tanh with boundary layer 0.05, the adaptive gain leaking back to mu at 0.5 /s, anti-windup.
ASMC_GAINS = AsmcGains(switching=Switching.TANH, boundary_layer=0.05, leakage_per_s=0.5, anti_windup=True)
SLIP_ASMC_GAINS = replace(ASMC_GAINS, boundary_layer=SLIP_BOUNDARY_LAYER)
#: PI from the model (w_n = 10 rad/s, damping 1), its anti-windup at the robot's torque limit.
PI_GAINS = PiGains.from_bandwidth(PAPER_ROBOT, torque_limit_nm=TORQUE_LIMIT_NM)
KINDS: tuple[str, ...] = ("asmc", "eso-asmc", "pi", "slip-asmc")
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
    if kind == "slip-asmc":
        return BatchSlipAsmc(
            shape, PAPER_ROBOT, KINEMATIC, SLIP_ASMC_GAINS, SLIP_OBSERVER_BANDWIDTH_RADPS, SLIP_COMPENSATION
        )
    raise ValueError(f"unknown controller kind {kind!r}; the Monte Carlo runs {', '.join(KINDS)}")


def scalar_controller(kind: str) -> TrackingController:
    """The scalar controller batch_controller(kind) vectorises (same gains; wmr.runtime.config.controller.
    build_controller's construction)."""
    if kind == "asmc":
        return AsmcController(PAPER_ROBOT, KINEMATIC, ASMC_GAINS)
    if kind == "eso-asmc":
        obs = (LinearEso(OBSERVER_BANDWIDTH_RADPS), LinearEso(OBSERVER_BANDWIDTH_RADPS))
        return AsmcController(PAPER_ROBOT, KINEMATIC, ASMC_GAINS, obs)
    if kind == "pi":
        return PiController(PAPER_ROBOT, KINEMATIC, PI_GAINS)
    if kind == "slip-asmc":
        bw = SLIP_OBSERVER_BANDWIDTH_RADPS
        return SlipAsmcController(
            PAPER_ROBOT, KINEMATIC, SLIP_ASMC_GAINS, (LinearEso(bw), LinearEso(bw)), SLIP_COMPENSATION
        )
    raise ValueError(f"unknown controller kind {kind!r}; the Monte Carlo runs {', '.join(KINDS)}")


def initial_state(draws: McDraws, dt_s: float) -> tuple[Array, Array, Array, Array, Array]:
    """Start of every run: (x_p, y_p, phi, v, w), each (N,): the reference's start plus the offset."""
    ref0 = reference_table(dt_s, dt_s)[0][:, draws.trajectory]  # (7, N) at t = 0
    off = draws.offset
    return ref0[0] + off[0], ref0[1] + off[1], ref0[2] + off[2], ref0[3].copy(), ref0[4].copy()


def run_setup(draws: McDraws, i: int, dt_s: float, twin: bool = False) -> SimSetup:
    """Run i (or its twin) as a wmr.control.simulation.SimSetup for the scalar simulator (no sensor noise)."""
    from wmr.control.mc_draws import TRAJECTORIES
    from wmr.control.slip import NoSlip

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
        draws.plant_params(i),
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


def _reference_rows(duration_s: float, dt_s: float) -> Array:
    """reference_table with the cosine and sine of phi_d appended: (n + 1, 9, len(TRAJECTORIES))."""
    table = reference_table(duration_s, dt_s)
    phi = table[:, 2:3]
    return np.ascontiguousarray(np.concatenate((table, np.cos(phi), np.sin(phi)), axis=1))


class _Sensing:
    """Every lane's measurement at t_k (module docstring), into arrays allocated once.

    Lanes (C, 2, N); the body-motion inputs are per run and twin, (2, N), shared by the controllers.
    The cosine and sine of the measured heading phi + n come from the plant's and the noise's."""

    def __init__(self, shape: tuple[int, int, int], dt_s: float) -> None:
        n_runs = shape[2]
        p = PAPER_ROBOT
        self._r, self._b, self._d = p.wheel_radius_m, p.half_track_m, p.centroid_offset_m
        self._lag = -math.expm1(-dt_s / BODY_MOTION_LAG_S)  # wmr.control.simulation's body-motion low-pass
        self.est_dv, self.est_u = np.zeros(n_runs), np.zeros(n_runs)  # started at zero
        self.dw = np.zeros((2, n_runs))  # the true delta_w of the run (the twin has none)
        self.v_slip, self.u_skid = np.zeros((2, n_runs)), np.zeros((2, n_runs))
        self.xp, self.yp = np.empty(shape), np.empty(shape)
        self.x, self.y, self.phi = np.empty(shape), np.empty(shape), np.empty(shape)
        self.v, self.w, self.yaw = np.empty(shape), np.empty(shape), np.empty(shape)
        self.cos, self.sin = np.empty(shape), np.empty(shape)
        self._tmp = np.empty(shape)

    def measure(self, plant: BatchPlant, nz: Array, sl: Array) -> None:
        """The true P into xp, yp; the measurements at t_k of the state, noise nz (8, N), slip sl (6, N)."""
        r, b, tmp = self._r, self._b, self._tmp
        c, s = plant.cos_phi, plant.sin_phi
        np.multiply(c, self._d, out=tmp)
        np.subtract(plant.s[0], tmp, out=self.xp)
        np.multiply(s, self._d, out=tmp)
        np.subtract(plant.s[1], tmp, out=self.yp)
        np.add(self.xp, nz[2], out=self.x)
        np.add(self.yp, nz[3], out=self.y)
        np.add(plant.phi, nz[4], out=self.phi)
        cn, sn = np.cos(nz[4]), np.sin(nz[4])
        np.multiply(c, cn, out=self.cos)  # cos(phi + n) = cos phi cos n - sin phi sin n
        np.multiply(s, sn, out=tmp)
        self.cos -= tmp
        np.multiply(s, cn, out=self.sin)
        np.multiply(c, sn, out=tmp)
        self.sin += tmp
        np.add(plant.v, (nz[0] + nz[1]) * (0.5 * r), out=self.v)
        np.add(plant.w, (nz[0] - nz[1]) * (r / (2.0 * b)), out=self.w)
        np.multiply(sl[1] - sl[2], r / (2.0 * b), out=self.dw[0])
        np.subtract(plant.w, self.dw, out=self.yaw)
        self.yaw += nz[7]
        np.add(self.est_dv, nz[5], out=self.v_slip[0])
        self.v_slip[1] = nz[5]
        np.add(self.est_u, nz[6], out=self.u_skid[0])
        self.u_skid[1] = nz[6]

    def lanes(self, lo: int, hi: int) -> BatchMeasurement:
        """The measurement of controllers lo .. hi - 1 (a view: valid until the next measure)."""
        sel = slice(lo, hi) if hi - lo > 1 else lo
        return BatchMeasurement(
            self.x[sel], self.y[sel], self.phi[sel], self.v[sel], self.w[sel],
            self.v_slip, self.u_skid, self.yaw[sel], self.cos[sel], self.sin[sel],
        )  # fmt: skip

    def feed(self, sl: Array) -> None:
        """The body-motion estimates take in the slip at t_k (after its measurement, as simulate)."""
        dv_true = (sl[1] + sl[2]) * (0.5 * self._r)
        self.est_dv += self._lag * (dv_true - self.est_dv)
        self.est_u += self._lag * (sl[0] - self.est_u)


class _Metrics:
    """The metrics' running sums over the samples (module docstring); lanes (C, 2, N)."""

    def __init__(self, shape: tuple[int, int, int], steps: int, dt_s: float) -> None:
        self.steps, self.dt_s = steps, dt_s
        self.k_ss = round(0.8 * steps)
        z = np.zeros(shape[::2])  # (C, N): the runs (index 1 of axis 1 is the twin)
        self.e2, self.e_max, self.e2_ss, self.d2, self.d_max = z, z.copy(), z.copy(), z.copy(), z.copy()
        self.tv, self.energy = z.copy(), z.copy()
        self.bound_sq = np.full(shape[::2], DIVERGENCE_MIN_M**2)
        self._e_sq, self._tmp = z.copy(), z.copy()

    def add(self, k: int, s: _Sensing, x_d: Array, y_d: Array, tau: tuple[Array, Array],
            prev: tuple[Array, Array], v: Array, w: Array) -> None:  # fmt: skip
        """Sample k: the tracking error of the runs, their distance to the twins, the torque's."""
        xp, yp = s.xp[:, 0], s.yp[:, 0]
        e_sq, tmp = self._e_sq, self._tmp
        np.subtract(x_d, xp, out=tmp)
        np.multiply(tmp, tmp, out=e_sq)
        np.subtract(y_d, yp, out=tmp)
        tmp *= tmp
        e_sq += tmp
        if k == 0:  # wmr.control.metrics.divergence_bound_m: max(5 m, 2 x the initial error)
            np.maximum(self.bound_sq, np.where(np.isfinite(e_sq), 4.0 * e_sq, 0.0), out=self.bound_sq)
        self.e2 += e_sq
        if k >= self.k_ss:
            self.e2_ss += e_sq
        np.fmax(self.e_max, e_sq, out=self.e_max)
        np.subtract(xp, s.xp[:, 1], out=tmp)
        np.multiply(tmp, tmp, out=e_sq)
        np.subtract(yp, s.yp[:, 1], out=tmp)
        tmp *= tmp
        e_sq += tmp
        self.d2 += e_sq
        np.fmax(self.d_max, e_sq, out=self.d_max)
        tr, tl = tau[0][:, 0], tau[1][:, 0]
        if k > 0:
            np.subtract(tr, prev[0][:, 0], out=tmp)
            self.tv += np.abs(tmp, out=tmp)
            np.subtract(tl, prev[1][:, 0], out=tmp)
            self.tv += np.abs(tmp, out=tmp)
        if k < self.steps:  # |tau_r psi_r_dot| + |tau_l psi_l_dot|, r and dt applied at the end
            v_0, bw_0 = v[:, 0], PAPER_ROBOT.half_track_m * w[:, 0]
            np.add(v_0, bw_0, out=tmp)
            tmp *= tr
            self.energy += np.abs(tmp, out=tmp)
            np.subtract(v_0, bw_0, out=tmp)
            tmp *= tl
            self.energy += np.abs(tmp, out=tmp)

    def result(self) -> tuple[dict[str, Array], np.ndarray[Any, np.dtype[np.bool_]]]:
        steps, dt = self.steps, self.dt_s
        n_samples = steps + 1
        metrics = {
            "rmse_m": np.sqrt(self.e2 / n_samples),
            "max_error_m": np.sqrt(self.e_max),
            "steady_state_error_m": np.sqrt(self.e2_ss / (steps + 1 - self.k_ss)),
            "disturbance_rms_m": np.sqrt(self.d2 / n_samples),
            "disturbance_max_m": np.sqrt(self.d_max),
            "torque_tv": self.tv / (steps * dt),
            "energy_j": self.energy * (dt / PAPER_ROBOT.wheel_radius_m),
        }
        beyond = ~(self.e_max <= self.bound_sq)
        return metrics, beyond | ~np.isfinite(metrics["rmse_m"]) | ~np.isfinite(metrics["energy_j"])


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
    shape = (n_ctl, 2, n_runs)  # controller x (run, twin) x draw: each controller's lanes contiguous
    steps = round(draws.duration_s / dt_s)
    p = PAPER_ROBOT

    def run_twin(run: Array, twin: float) -> Array:
        """(1, 2, N): the run's value, the twin's."""
        out: Array = np.empty((1, 2, n_runs))
        out[0, 0], out[0, 1] = run, twin
        return out

    batch_slip = BatchSlip(draws)

    def slip(t: float, out: Array) -> None:
        batch_slip.sample(t, out[:, 0, 0])  # the twin's half of the buffer stays zero

    plant = BatchPlant(
        shape,
        p,
        mass_kg=run_twin(p.mass_kg * draws.mass_scale, p.mass_kg),
        inertia_kgm2=run_twin(p.inertia_kgm2 * draws.inertia_scale, p.inertia_kgm2),
        slip=slip,
        slip_shape=(1, 2, n_runs),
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
    # One kinematic law for the block of controllers lo .. hi - 1 holding those that share it.
    shared = [c for c, ctl in enumerate(ctls) if ctl.standard_law]
    lo, hi = (shared[0], shared[-1] + 1) if shared else (0, 0)
    table = _reference_rows(draws.duration_s, dt_s)
    traj = draws.trajectory
    sensing = _Sensing(shape, dt_s)
    sums = _Metrics(shape, steps, dt_s)
    # Two torque buffers, swapped every step: the other one holds the previous step's torque.
    tau, tau_prev = (np.zeros(shape), np.zeros(shape)), (np.zeros(shape), np.zeros(shape))
    lim = torque_limit_nm
    rec: dict[str, list[Array]] = {k: [] for k in ("x", "y", "phi", "v", "w", "tau_r", "tau_l")}
    noise = noise_ticks(draws, steps + 1)
    with np.errstate(all="ignore"):
        for k in range(steps + 1):
            sl = plant.slip_sample()[:, 0, 0]  # the runs' slip at t_k (the twins have none)
            sensing.measure(plant, next(noise), sl)
            ref_k = table[k][:, traj]
            ref = BatchReference(*ref_k)  # _reference_rows: with the cos and sin of phi_d
            kin = kinematic_law(KINEMATIC, sensing.lanes(lo, hi), ref) if hi > lo else None
            tau_r, tau_l = tau
            for c, ctl in enumerate(ctls):
                kin_c = None
                if kin is not None and ctl.standard_law:
                    kin_c = kin if hi - lo == 1 else BatchKinematic(*(a[c - lo] for a in kin))
                tr, tl = ctl.update(sensing.lanes(c, c + 1), ref, dt_s, kin_c)
                np.minimum(np.maximum(tr, -lim), lim, out=tau_r[c])
                np.minimum(np.maximum(tl, -lim), lim, out=tau_l[c])
                ctl.applied(tau_r[c], tau_l[c])
            # Metrics of sample k (the torque of sample k is held over [t_k, t_k+1)).
            sums.add(k, sensing, ref_k[0], ref_k[1], tau, tau_prev, plant.v, plant.w)
            if record:
                for key, val in (("x", sensing.xp), ("y", sensing.yp), ("phi", plant.phi),
                                 ("v", plant.v), ("w", plant.w), ("tau_r", tau_r), ("tau_l", tau_l)):  # fmt: skip
                    rec[key].append(val.swapaxes(0, 1).copy())  # (2, C, N)
            if k < steps:
                sensing.feed(sl)
                plant.step(tau_r, tau_l, dt_s)
            tau, tau_prev = tau_prev, tau
            if progress is not None and (k % 1000 == 0 or k == steps):
                progress(k, steps)
        metrics, div = sums.result()
    signals = {key: np.array(vals) for key, vals in rec.items()} if record else {}
    return McResult(tuple(kinds), draws, dt_s, metrics, div, signals)


def scalar_run(
    draws: McDraws, i: int, kind: str, *, dt_s: float = 0.001, twin: bool = False
) -> dict[str, Array]:
    """Run i (or its twin) with the scalar classes (Plant and the controller of control/), the same
    sensing as run_monte_carlo: the reference the batch must reproduce. Signals (n + 1,): x, y, phi,
    v, w (true P and zeta), tau_r, tau_l (applied)."""
    setup = run_setup(draws, i, dt_s, twin)
    plant = setup.plant()
    ctl = scalar_controller(kind)
    ctl.reset(*setup.initial_velocity)
    steps = round(setup.duration_s / dt_s)
    nz = run_noise(draws, i, steps + 1) * draws.noise_sigma[:, i]
    r, b = PAPER_ROBOT.wheel_radius_m, PAPER_ROBOT.half_track_m
    lag = -math.expm1(-dt_s / BODY_MOTION_LAG_S)
    lim = TORQUE_LIMIT_NM
    est_dv = est_u = 0.0  # as wmr.control.simulation.simulate: from zero, fed after the measurement
    rows: list[tuple[float, ...]] = []
    for k in range(steps + 1):
        st = plant.state()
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
        cmd, _ = ctl.update(meas, ref, dt_s)
        tr = min(lim, max(-lim, cmd.right_nm))
        tl = min(lim, max(-lim, cmd.left_nm))
        ctl.applied(tr, tl)
        rows.append((st.x_p_m, st.y_p_m, st.phi_rad, st.v_mps, st.w_radps, tr, tl))
        if k < steps:
            est_dv += lag * (st.v_mps - st.forward_mps - est_dv)
            est_u += lag * (st.lateral_mps - est_u)
            plant.step(tr, tl, dt_s)
    data = np.array(rows)
    return {key: data[:, j].copy() for j, key in enumerate(("x", "y", "phi", "v", "w", "tau_r", "tau_l"))}
