"""The optimised simulator computes exactly what the straightforward one did (issue 15).

``_ReferencePlant`` and ``_reference_simulate`` are Plant.step / Plant.state and simulate() as they
were before the simulator was made faster: a generic derivative function called four times per RK4
step, three slip samples per step, a PlantState per step, the controller driven through its interface,
one row tuple per step. The optimised path must give the same arrays, bit for bit, and the same metrics,
for every controller under slip, load, ripple, rolling resistance and a torque limit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from wmr.control.asmc import AsmcController, AsmcGains, Switching
from wmr.control.controller import ControllerStatus, ControlStep, TrackingController
from wmr.control.eso import FalEso, LinearEso
from wmr.control.params import PAPER_PLANT, PAPER_ROBOT
from wmr.control.pi import PiController
from wmr.control.plant import Plant, PlantState
from wmr.control.simulation import BODY_MOTION_LAG_S, SIGNALS, SimResult, SimSetup, signal_metrics, simulate
from wmr.control.slip import PaperSlip, RandomSlip, StepSlip
from wmr.control.slip_asmc import SlipAsmcController
from wmr.control.trajectories import PAPER_CIRCLE, PAPER_LINE, FigureEight
from wmr.control.types import Measurement, Reference, SlipSample, WheelTorques


class _ReferencePlant(Plant):
    """Plant.step and Plant.state written plainly: the derivative as a function of a state tuple."""

    def _ref_deriv(
        self, s: tuple[float, ...], sl: SlipSample, tau_r: float, tau_l: float
    ) -> tuple[float, ...]:
        _, _, phi, _, _, v, w = s
        u, thr, thl, u_dot, thr_dot, thl_dot = sl
        r, b, d = self._r, self._b, self._d
        dv = r * (thr + thl) * 0.5
        dw = r * (thr - thl) / (2.0 * b)
        ddv = r * (thr_dot + thl_dot) * 0.5
        ddw = r * (thr_dot - thl_dot) / (2.0 * b)
        c, sn = math.cos(phi), math.sin(phi)
        vb = v - dv
        wb = w - dw
        x_dot = vb * c - (d * wb + u) * sn
        y_dot = vb * sn + (d * wb + u) * c
        v_dot = (
            ddv
            + ((tau_r + tau_l) / r + self._md * wb * wb - self._iw_r * (thr_dot + thl_dot) + self._m * wb * u)
            * self._inv_m11
        )
        w_dot = (
            ddw
            + (
                b * (tau_r - tau_l) / r
                - self._md * wb * vb
                - self._md * u_dot
                - self._iw_r * b * (thr_dot - thl_dot)
            )
            * self._inv_m22
        )
        return x_dot, y_dot, wb, (v + b * w) / r, (v - b * w) / r, v_dot, w_dot

    def step(self, tau_r_nm: float, tau_l_nm: float, dt_s: float) -> None:
        if not (math.isfinite(tau_r_nm) and math.isfinite(tau_l_nm) and math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(
                f"plant step needs finite torques and dt >= 0, got {tau_r_nm}, {tau_l_nm}, {dt_s}"
            )
        if dt_s == 0.0:
            return
        n = max(1, math.ceil(dt_s / self.max_substep_s - 1e-9))
        h = dt_s / n
        s = self._s
        t = self.t
        tr, tl = self.load_torque(t)
        tr += tau_r_nm
        tl += tau_l_nm
        if self._rr_nm > 0.0:
            v0, w0 = s[5], s[6]
            tr -= self._rr_nm * math.tanh((v0 + self._b * w0) / self._r / 0.05)
            tl -= self._rr_nm * math.tanh((v0 - self._b * w0) / self._r / 0.05)
        slip = self.slip.sample
        sl0 = slip(t)
        for _ in range(n):
            slm, sl1, hh = slip(t + 0.5 * h), slip(t + h), 0.5 * h
            k1 = self._ref_deriv(s, sl0, tr, tl)
            k2 = self._ref_deriv(tuple(q + hh * k for q, k in zip(s, k1, strict=True)), slm, tr, tl)
            k3 = self._ref_deriv(tuple(q + hh * k for q, k in zip(s, k2, strict=True)), slm, tr, tl)
            k4 = self._ref_deriv(tuple(q + h * k for q, k in zip(s, k3, strict=True)), sl1, tr, tl)
            h6 = h / 6.0
            s = tuple(
                q + h6 * (a + 2.0 * (bb + c) + e) for q, a, bb, c, e in zip(s, k1, k2, k3, k4, strict=True)
            )
            t += h
            sl0 = sl1
        self._s = s
        self.t = t

    def state(self) -> PlantState:
        x, y, phi, psr, psl, v, w = self._s
        r, b, d = self._r, self._b, self._d
        sl = self.slip.sample(self.t)
        dv = r * (sl.theta_r_radps + sl.theta_l_radps) * 0.5
        dw = r * (sl.theta_r_radps - sl.theta_l_radps) / (2.0 * b)
        c, sn = math.cos(phi), math.sin(phi)
        return PlantState(
            self.t, x, y, phi, psr, psl, v, w, (v + b * w) / r, (v - b * w) / r,
            x - d * c, y - d * sn, v - dv, sl.u_mps, w - dw,
        )  # fmt: skip


def _reference_simulate(setup: SimSetup, controller: TrackingController) -> SimResult:
    """simulate() as it was: one PlantState, one Measurement and one row tuple per step."""
    plant = _ReferencePlant(setup.plant_params, setup.slip, max_substep_s=setup.max_substep_s)
    plant.reset(*setup.initial_pose, *setup.initial_velocity)
    controller.reset(*setup.initial_velocity)
    n = round(setup.duration_s / setup.dt_s)
    dt, lim = setup.dt_s, setup.torque_limit_nm
    rows: list[tuple[float, ...]] = []
    invalid = nonfinite = 0
    lag = -math.expm1(-dt / BODY_MOTION_LAG_S)
    slip_v = skid_u = 0.0
    cut_short = ""
    for k in range(n + 1):
        st = plant.state()
        ref = setup.trajectory.sample(st.t_s)
        meas = Measurement(
            st.x_p_m, st.y_p_m, st.phi_rad, st.v_mps, st.w_radps, slip_v, skid_u, st.yaw_rate_radps
        )
        cmd, status = controller.update(meas, ref, dt)
        invalid += not cmd.valid
        nonfinite += not math.isfinite(cmd.right_nm + cmd.left_nm)
        tr = min(lim, max(-lim, cmd.right_nm))
        tl = min(lim, max(-lim, cmd.left_nm))
        controller.applied(tr, tl)
        rows.append((
            st.t_s, st.x_p_m, st.y_p_m, st.phi_rad, ref.x_m, ref.y_m, ref.phi_rad, st.v_mps, st.w_radps,
            ref.v_mps, ref.w_radps, status.v_c, status.w_c, st.forward_mps, st.yaw_rate_radps, tr, tl,
            st.psi_r_dot, st.psi_l_dot, status.d_hat_v, status.d_hat_w, status.mu_hat_v, status.mu_hat_w,
        ))  # fmt: skip
        if not math.isfinite(st.x_p_m + st.y_p_m + st.phi_rad + st.v_mps + st.w_radps):
            cut_short = f"state not finite at t = {st.t_s:.3f} s"
            break
        if k < n:
            slip_v += lag * (st.v_mps - st.forward_mps - slip_v)
            skid_u += lag * (st.lateral_mps - skid_u)
            try:
                plant.step(tr, tl, dt)
            except (ArithmeticError, ValueError) as exc:
                cut_short = f"plant failed at t = {st.t_s:.3f} s ({exc})"
                break
    data = np.array(rows, dtype=np.float64)
    signals = {name: data[:, i].copy() for i, name in enumerate(SIGNALS)}
    return SimResult(controller.name, dt, signals, signal_metrics(signals), invalid, nonfinite, cut_short)


def _eso_asmc() -> TrackingController:
    return AsmcController(observers=(LinearEso(20.0), LinearEso(20.0)))


def _tanh_fal() -> TrackingController:
    gains = AsmcGains(switching=Switching.TANH, leakage_per_s=0.5, anti_windup=True, integral_limit=0.5)
    return AsmcController(gains=gains, observers=(FalEso(20.0), FalEso(20.0)))


LOADED = PAPER_PLANT.__class__(
    robot=PAPER_ROBOT.scaled(1.2, 1.3),
    load_torque_nm=(0.8, -0.5),
    load_ripple_nm=(0.3, 0.2),
    load_ripple_hz=1.0,
    rolling_resistance=0.015,
)

CASES = {
    "paper-circle/eso-asmc": (SimSetup(PAPER_CIRCLE, PaperSlip(), duration_s=2.0), _eso_asmc),
    "paper-line/asmc": (SimSetup(PAPER_LINE, PaperSlip(), duration_s=2.0), AsmcController),
    "paper-line/pi": (SimSetup(PAPER_LINE, PaperSlip(), duration_s=2.0), PiController),
    "loaded-eight/tanh-fal, 20 N m, 2 ms with 0.5 ms substeps": (
        SimSetup(
            FigureEight(a_m=2.0, period_s=20.0),
            RandomSlip(seed=3, u_max=0.2, theta_max=1.5, bandwidth_hz=1.0),
            duration_s=2.0,
            dt_s=0.002,
            initial_pose=(0.05, -0.05, 0.1),
            initial_velocity=(0.4, 0.1),
            plant_params=LOADED,
            torque_limit_nm=20.0,
            max_substep_s=0.0005,
        ),
        _tanh_fal,
    ),
    "icy-line/slip-asmc, 5 N m": (
        SimSetup(PAPER_LINE, StepSlip(0.5, 1.0, 0.2, 2.0, 1.0), duration_s=2.0, torque_limit_nm=5.0),
        SlipAsmcController,
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_simulate_is_bit_identical_to_the_straightforward_loop(case: str) -> None:
    setup, make = CASES[case]
    fast, ref = simulate(setup, make()), _reference_simulate(setup, make())
    assert fast.signals.keys() == ref.signals.keys()
    for name in SIGNALS:
        assert np.array_equal(fast.signals[name], ref.signals[name]), name
    assert fast.metrics == ref.metrics
    assert (fast.invalid_steps, fast.nonfinite_torque_steps, fast.cut_short) == (
        ref.invalid_steps,
        ref.nonfinite_torque_steps,
        ref.cut_short,
    )


def test_the_plant_alone_is_bit_identical_to_the_straightforward_one() -> None:
    """Step by step, with torques, slip, load and substeps: the state after each step, to the bit."""
    slip = RandomSlip(seed=7, u_max=0.3, theta_max=2.0, bandwidth_hz=2.0)
    fast, ref = Plant(LOADED, slip, max_substep_s=0.0004), _ReferencePlant(LOADED, slip, max_substep_s=0.0004)
    for p in (fast, ref):
        p.reset(0.1, -0.2, 0.3, 0.5, -0.2)
    for k in range(300):
        tau = (5.0 * math.sin(0.01 * k), -3.0 + 0.02 * k)
        fast.step(*tau, 0.001)
        ref.step(*tau, 0.001)
        assert fast.state() == ref.state(), k


class _NanAt:
    """ESO-ASMC whose command turns NaN from step ``k`` on: the run is cut short by the plant."""

    def __init__(self, k: int) -> None:
        self.inner = _eso_asmc()
        self.name = "nan-at"
        self.k = k
        self.n = 0

    @property
    def status(self) -> ControllerStatus:
        return self.inner.status

    def reset(self, v_mps: float = 0.0, w_radps: float = 0.0) -> None:
        self.inner.reset(v_mps, w_radps)

    def applied(self, tau_r_nm: float, tau_l_nm: float) -> None:
        self.inner.applied(tau_r_nm, tau_l_nm)

    def update(self, m: Measurement, ref: Reference, dt_s: float) -> ControlStep:
        cmd, status = self.inner.update(m, ref, dt_s)
        self.n += 1
        return (WheelTorques(math.nan, cmd.left_nm, True), status) if self.n > self.k else (cmd, status)


@pytest.mark.parametrize("limit", [math.inf, 20.0])
def test_a_nan_command_gives_the_same_run_cut_short_or_clamped(limit: float) -> None:
    """No limit: NaN becomes -inf through the clamp and the plant refuses it (the run ends there);
    20 N m: it becomes -20 N m and the run goes on. Both paths as the straightforward loop has them."""
    setup = SimSetup(PAPER_CIRCLE, PaperSlip(), duration_s=0.5, torque_limit_nm=limit)
    fast, ref = simulate(setup, _NanAt(100)), _reference_simulate(setup, _NanAt(100))
    assert fast.cut_short == ref.cut_short and (fast.cut_short != "") == math.isinf(limit)
    assert fast.nonfinite_torque_steps == ref.nonfinite_torque_steps > 0
    for name in SIGNALS:
        assert np.array_equal(fast.signals[name], ref.signals[name], equal_nan=True), name


def test_a_load_set_on_a_running_plant_is_applied() -> None:
    """The step skips load_torque for a robot without load; setting one later must end that."""
    fast, ref = Plant(PAPER_PLANT, PaperSlip()), _ReferencePlant(PAPER_PLANT, PaperSlip())
    unloaded = Plant(PAPER_PLANT, PaperSlip())
    for k in range(200):
        unloaded.step(2.0, 1.0, 0.001)
        if k == 50:
            for p in (fast, ref):
                p.load_torque_nm = (1.5, -0.5)
        if k == 120:
            for p in (fast, ref):
                p.load_ripple_nm = (0.0, 0.4)
        fast.step(2.0, 1.0, 0.001)
        ref.step(2.0, 1.0, 0.001)
        assert fast.state() == ref.state(), k
    assert fast.state().v_mps != unloaded.state().v_mps
