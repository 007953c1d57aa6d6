"""Rejection metrics (wmr.control.metrics), when slip ends (wmr.control.slip), the body's motion fed to the
controller and the twin in the pure simulation (wmr.control.simulation)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from wmr.control.controller import ZERO_STATUS, ControlStep
from wmr.control.metrics import (
    DIVERGENCE_MIN_M,
    divergence_bound_m,
    rejection_metrics,
    settling_time,
    steady_state_error,
)
from wmr.control.params import PAPER_PLANT, PAPER_ROBOT, PlantParams
from wmr.control.plant import Plant
from wmr.control.simulation import BODY_MOTION_LAG_S, SimSetup, simulate, twin_setup

# The slip profiles under test (as test_slip.py imports them): an import list.
from wmr.control.slip import (
    PAPER_SLIP_END_S,
    CsvSlip,
    NoSlip,
    PaperSlip,
    RandomSlip,
    ScaledSlip,
    SinusoidSlip,
    StepSlip,
    slip_active_until_s,
)
from wmr.control.types import Measurement, Reference, WheelTorques


def test_when_each_slip_profile_ends() -> None:
    assert NoSlip().active_until_s == 0.0
    assert StepSlip(4.0, 6.0, 0.2, 3.0, 2.0, ramp_s=0.2).active_until_s == pytest.approx(6.2)
    assert StepSlip(4.0, 6.0, 0.0, 0.0, 0.0).active_until_s == 0.0
    assert CsvSlip([0.0, 1.0, 2.5], [0, 0.1, 0], [0, 0, 0], [0, 0, 0]).active_until_s == 2.5
    assert SinusoidSlip(1.0, u_amp=0.1).active_until_s == math.inf
    assert SinusoidSlip(1.0).active_until_s == 0.0
    assert RandomSlip(1, 0.1, 1.0, 1.0).active_until_s == math.inf
    assert RandomSlip(1, 0.0, 0.0, 1.0).active_until_s == 0.0
    assert ScaledSlip(StepSlip(1.0, 2.0, 0.1, 0.0, 0.0), 3.0).active_until_s == pytest.approx(2.1)
    assert ScaledSlip(PaperSlip(), 0.0).active_until_s == 0.0
    # The paper's exponentials: over when e^-t is down to 1 %.
    assert PaperSlip().active_until_s == PAPER_SLIP_END_S == pytest.approx(math.log(100.0))
    s = PaperSlip().sample(PAPER_SLIP_END_S)
    assert s.u_mps == pytest.approx(0.01 * PaperSlip().sample(0.0).u_mps)


def test_a_profile_that_does_not_say_never_ends() -> None:
    class Opaque:
        name = "opaque"

        def sample(self, t_s: float) -> object:
            return None

    assert slip_active_until_s(Opaque()) == math.inf  # type: ignore[arg-type]


def test_settling_time() -> None:
    t = np.arange(0.0, 10.0 + 1e-9, 0.5)
    e = np.where(t < 6.0, 0.5, 0.01)
    assert settling_time(t, e, 2.0) == pytest.approx(4.0)  # outside up to 5.5, within from 6.0
    assert settling_time(t, e, 7.0) == 0.0  # already within when the slip ends
    assert settling_time(t, e, 0.0) == pytest.approx(6.0)
    assert settling_time(t, e, math.inf) is None  # the slip never ends
    assert settling_time(t, e, 11.0) is None  # ends after the run
    e_bad = e.copy()
    e_bad[-1] = 0.5
    assert settling_time(t, e_bad, 2.0) is None  # never settles
    e_nan = e.copy()
    e_nan[15] = math.nan
    assert settling_time(t, e_nan, 2.0) == pytest.approx(6.0)  # NaN (at 7.5 s) counts as outside


def test_steady_state_error_is_the_rms_over_the_last_fifth() -> None:
    t = np.linspace(0.0, 10.0, 1001)
    e = np.where(t >= 8.0, 0.03, 1.0)
    assert steady_state_error(t, e) == pytest.approx(0.03)
    assert steady_state_error(t, np.full(t.shape, math.inf)) is None


def test_divergence_bound() -> None:
    assert divergence_bound_m() == DIVERGENCE_MIN_M == 5.0
    assert divergence_bound_m(1.0) == DIVERGENCE_MIN_M
    assert divergence_bound_m(4.0) == 8.0  # a run that starts 4 m off is not diverged for that
    assert divergence_bound_m(math.nan) == DIVERGENCE_MIN_M


def _metrics(x: np.ndarray, **kw: object) -> object:
    t = np.linspace(0.0, 1.0, x.size)
    zero = np.zeros(x.size)
    args = {"twin": None, "slip_end_s": 0.0, **kw}
    return rejection_metrics(t, x, zero, zero, zero, zero + 1.0, zero - 2.0, **args)  # type: ignore[arg-type]


def test_divergence_reasons() -> None:
    ok = _metrics(np.linspace(0.0, 1.0, 11))
    assert not ok.diverged and ok.diverged_reason == "" and ok.torque_peak_nm == 2.0  # type: ignore[attr-defined]
    far = _metrics(np.linspace(0.0, 6.0, 11))
    assert far.diverged and "beyond the 5 m bound" in far.diverged_reason  # type: ignore[attr-defined]
    x = np.zeros(11)
    x[5] = math.nan
    assert _metrics(x).diverged_reason == "state not finite"  # type: ignore[attr-defined]
    cut = _metrics(np.zeros(11), failure="cut short: stopped")
    assert cut.diverged and cut.diverged_reason == "cut short: stopped"  # type: ignore[attr-defined]


def test_disturbance_against_the_twin() -> None:
    x = np.linspace(0.0, 1.0, 11)
    same = _metrics(x, twin=(x.copy(), np.zeros(11)))
    assert same.disturbance_rms_m == 0.0 and same.disturbance_max_m == 0.0  # type: ignore[attr-defined]
    off = _metrics(x, twin=(x + 0.1, np.zeros(11)))
    assert off.disturbance_rms_m == pytest.approx(0.1)  # type: ignore[attr-defined]
    assert _metrics(x).disturbance_rms_m is None  # type: ignore[attr-defined]


class _Line:
    name = "line"

    def sample(self, t_s: float) -> Reference:
        return Reference(t_s, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)


class _Recorder:
    """A controller that drives straight and records what it is shown."""

    name = "recorder"
    status = ZERO_STATUS

    def __init__(self, torque: float = 1.0) -> None:
        self.seen: list[Measurement] = []
        self.torque = torque

    def reset(self, v_mps: float = 0.0, w_radps: float = 0.0) -> None:
        self.seen.clear()

    def applied(self, tau_r_nm: float, tau_l_nm: float) -> None:
        pass

    def update(self, m: Measurement, ref: Reference, dt_s: float) -> ControlStep:
        self.seen.append(m)
        return WheelTorques(self.torque, self.torque * 0.9), ZERO_STATUS


def test_pure_simulation_feeds_the_body_motion_as_an_ideal_estimator() -> None:
    slip = StepSlip(0.0, 10.0, 0.2, 2.0, 1.0, ramp_s=0.01)
    setup = SimSetup(_Line(), slip, duration_s=2.0, dt_s=0.001, initial_velocity=(1.0, 0.0))
    ctl = _Recorder()
    simulate(setup, ctl)
    # Replay the same plant to know the truth at every step.
    plant = Plant(PlantParams(PAPER_ROBOT), slip)
    plant.reset(0.0, 0.0, 0.0, 1.0, 0.0)
    truths = []
    for _ in ctl.seen:
        truths.append(plant.state())
        plant.step(1.0, 0.9, 0.001)
    for m, st in zip(ctl.seen, truths, strict=True):
        assert m.yaw_rate_radps == st.yaw_rate_radps  # an ideal gyro
    # After many lags the filtered values sit on the (now steady) truth; early on they lag behind it.
    last, st = ctl.seen[-1], truths[-1]
    assert last.u_skid_mps == pytest.approx(st.lateral_mps, abs=0.01)
    assert last.v_slip_mps == pytest.approx(st.v_mps - st.forward_mps, abs=0.01)
    k = round(BODY_MOTION_LAG_S / 0.001)  # one time constant in: about 63 % of the way
    assert 0.4 < ctl.seen[k].u_skid_mps / truths[k].lateral_mps < 0.8
    assert ctl.seen[0].u_skid_mps == 0.0 and ctl.seen[0].v_slip_mps == 0.0


def test_twin_setup_strips_slip_load_and_mismatch() -> None:
    plant = PlantParams(PAPER_ROBOT.scaled(1.2, 1.3), (1.0, 2.0), (0.5, 0.5), 1.0, 0.01)
    setup = SimSetup(
        _Line(), PaperSlip(), plant_params=plant, torque_limit_nm=20.0, initial_pose=(0.1, 0.2, 0.3)
    )
    twin = twin_setup(setup, PAPER_ROBOT)
    assert isinstance(twin.slip, NoSlip) and twin.plant_params == PAPER_PLANT
    assert (twin.torque_limit_nm, twin.initial_pose, twin.dt_s) == (20.0, (0.1, 0.2, 0.3), setup.dt_s)


def test_a_blown_up_state_ends_the_run_early() -> None:
    slip = StepSlip(0.0, 10.0, 1e3, 1e5, -1e5)
    setup = SimSetup(_Line(), slip, duration_s=2.0, dt_s=0.001)
    result = simulate(setup, _Recorder(torque=0.0))
    assert result.cut_short
    assert result.steps < 2000
