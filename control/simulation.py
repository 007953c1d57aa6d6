"""Closed-loop simulation: a controller against the plant, on a trajectory under a slip profile.

Pure: no clock, no I/O. The controller sees the true pose of P and zeta from the plant (perfect
sensing, as in the paper's study); the runtime (runtime/) closes the same loop through drivers and the
estimator instead. An optional actuator torque limit clips the command; the controller is told the
torque really applied.

The body's motion (Measurement.v_slip_mps, u_skid_mps, yaw_rate_radps, for controllers that use it)
is given as an idealised estimator would: the yaw rate is the true one (an ideal gyro); the wheel slip
delta_v (encoder v minus the true forward velocity of P) and the lateral skid of P are the true ones
through a first-order low-pass of time constant BODY_MOTION_LAG_S, started at zero (the estimator
starts knowing no slip). The paper's controllers ignore them.

A state that goes non-finite ends the run early (``SimResult.cut_short`` says why); ``twin_setup``
gives the same run without slip, load and plant mismatch, for the disturbance metrics.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field, replace

import numpy as np
from wmr.control.controller import TrackingController
from wmr.control.metrics import Array, TrackingMetrics, compute_metrics
from wmr.control.params import PAPER_PLANT, PlantParams, RobotParams
from wmr.control.plant import Plant
from wmr.control.slip import NoSlip
from wmr.control.types import Measurement, SlipProfile, Trajectory

_new = tuple.__new__  # a NamedTuple without its generated __new__ (a Python frame): every field, in order

#: Time constant of the estimated slip and skid in the pure simulation: the EKF's tracking lag on its
#: slip states (docs/estimation.md), so a controller fed with them is not judged on an oracle.
BODY_MOTION_LAG_S = 0.2


@dataclass(frozen=True, slots=True)
class SimSetup:
    trajectory: Trajectory
    slip: SlipProfile
    duration_s: float = 10.0
    dt_s: float = 0.001
    initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)  # P: x, y, phi
    initial_velocity: tuple[float, float] = (0.0, 0.0)  # zeta: v, w
    plant_params: PlantParams = PAPER_PLANT  # friction_mu bounds the drives' quick stop in the loop only
    torque_limit_nm: float = math.inf
    max_substep_s: float = 0.001

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ValueError(f"duration_s must be > 0, got {self.duration_s!r}")
        if not (math.isfinite(self.dt_s) and 0.0 < self.dt_s <= 0.1):
            raise ValueError(f"dt_s must be in (0, 0.1], got {self.dt_s!r}")
        if not self.torque_limit_nm > 0.0:
            raise ValueError(f"torque_limit_nm must be > 0, got {self.torque_limit_nm!r}")

    def plant(self, *, wheel_angles: bool = True) -> Plant:
        """The simulated robot of this setup, placed at its initial pose and velocity (``wheel_angles``:
        Plant's, False when nothing reads the wheel angles)."""
        plant = Plant(
            self.plant_params, self.slip, max_substep_s=self.max_substep_s, wheel_angles=wheel_angles
        )
        plant.reset(*self.initial_pose, *self.initial_velocity)
        return plant


@dataclass(slots=True)
class SimResult:
    controller: str
    dt_s: float
    signals: dict[str, Array] = field(default_factory=dict)
    metrics: TrackingMetrics | None = None
    invalid_steps: int = 0
    nonfinite_torque_steps: int = 0  # steps whose commanded torque was NaN or infinite
    cut_short: str = ""  # why the run ended before duration_s ("" when it did not)

    @property
    def steps(self) -> int:
        return int(self.signals["t"].size) - 1


SIGNALS = (
    "t",
    "x",
    "y",
    "phi",
    "x_d",
    "y_d",
    "phi_d",
    "v",
    "w",
    "v_d",
    "w_d",
    "v_c",
    "w_c",
    "v_body",
    "w_body",
    "tau_r",
    "tau_l",
    "psi_r_dot",
    "psi_l_dot",
    "d_hat_v",
    "d_hat_w",
    "mu_v",
    "mu_w",
)
#: One recorded sample: SIGNALS as native doubles (exactly the floats, as np.float64 holds them).
_ROW = struct.Struct(f"{len(SIGNALS)}d")


def simulate(setup: SimSetup, controller: TrackingController) -> SimResult:
    """Run the closed loop for duration_s at dt_s; sample k holds the state at t_k and the torque over [t_k, t_k+1).

    Written for speed (issue 15, docs/benchmarks.md "Simulator speed"): the plant without its wheel
    angles (no signal is one), one unpack of the plant's state and of the reference, the Measurement
    built without its NamedTuple constructor, the clamp skipped when the torque is within the limit,
    the 23 signals packed as doubles into one buffer that becomes the arrays without a conversion.
    The result is that of the plain loop, to the bit (tests/control/test_sim_identity.py).
    """
    plant = setup.plant(wheel_angles=False)  # no signal is a wheel angle
    controller.reset(*setup.initial_velocity)
    n = round(setup.duration_s / setup.dt_s)
    dt = setup.dt_s
    lim = setup.torque_limit_nm
    nlim = -lim
    row = _ROW
    buf = bytearray(row.size * (n + 1))  # the signals, row by row, as doubles: no tuple per step
    record = row.pack_into
    size = row.size
    off = 0
    sample = setup.trajectory.sample
    state = plant.state_values  # plant.state() as a plain tuple
    step = plant.step
    update = controller.update
    applied = controller.applied
    invalid = 0
    lag = -math.expm1(-dt / BODY_MOTION_LAG_S)  # exact first-order step: 1 - e^(-dt / T)
    slip_v = skid_u = 0.0
    nonfinite_torque = 0
    cut_short = ""
    isfinite = math.isfinite
    for k in range(n + 1):
        t, _, _, phi, _, _, v, w, psr_dot, psl_dot, x, y, forward, lateral, yaw = state()
        ref = sample(t)
        cmd, status = update(_new(Measurement, (x, y, phi, v, w, slip_v, skid_u, yaw)), ref, dt)
        right, left, valid = cmd
        if not valid:
            invalid += 1
        if not isfinite(right + left):
            nonfinite_torque += 1
        # min(lim, max(-lim, tau)) is tau itself within the limit (NaN falls through to the clamp)
        tr = right if nlim <= right <= lim else min(lim, max(nlim, right))
        tl = left if nlim <= left <= lim else min(lim, max(nlim, left))
        applied(tr, tl)
        # The status of this step (PI reports zeros for the ESO and adaptive-gain signals).
        v_c, w_c, _, _, _, d_v, d_w, mu_v, mu_w = status
        x_d, y_d, phi_d, v_d, w_d, _, _, _ = ref
        record(
            buf, off, t, x, y, phi, x_d, y_d, phi_d, v, w, v_d, w_d, v_c, w_c, forward, yaw, tr, tl, psr_dot,
            psl_dot, d_v, d_w, mu_v, mu_w,
        )  # fmt: skip
        off += size
        if not isfinite(x + y + phi + v + w):
            cut_short = f"state not finite at t = {t:.3f} s"
            break
        if k < n:
            slip_v += lag * (v - forward - slip_v)
            skid_u += lag * (lateral - skid_u)
            try:
                step(tr, tl, dt)
            except (ArithmeticError, ValueError) as exc:  # math domain errors of a blown-up state
                cut_short = f"plant failed at t = {t:.3f} s ({exc})"
                break
    data = np.frombuffer(buf, np.float64, off // 8).reshape(-1, len(SIGNALS))
    signals = {name: data[:, i].copy() for i, name in enumerate(SIGNALS)}
    metrics = signal_metrics(signals)
    return SimResult(controller.name, dt, signals, metrics, invalid, nonfinite_torque, cut_short)


@np.errstate(over="ignore", invalid="ignore")  # a diverged run's metrics are inf/nan, not warnings
def signal_metrics(s: dict[str, Array]) -> TrackingMetrics:
    """compute_metrics of a run's SIGNALS (the velocity error against the commanded zeta_c)."""
    return compute_metrics(
        s["t"],
        s["x"],
        s["y"],
        s["x_d"],
        s["y_d"],
        s["v_c"] - s["v"],
        s["w_c"] - s["w"],
        s["tau_r"],
        s["tau_l"],
        s["psi_r_dot"],
        s["psi_l_dot"],
    )


def twin_setup(setup: SimSetup, model: RobotParams) -> SimSetup:
    """The run's twin: the same start, reference, period and torque limit, with no slip, no load (torque,
    ripple, rolling resistance) and the plant equal to the controller's ``model``."""
    return replace(setup, slip=NoSlip(), plant_params=setup.plant_params.unloaded(model))
