"""slip-asmc (control/slip_asmc.py) and the body-motion observer (control/body_motion.py).

The closed loops here feed the controller the plant's true slip, skid and yaw rate: they test the
control law. The loop with the estimator and the fake sensors is tested through `wmr sim --loop`
(tests/e2e) and measured in docs/model.md.
"""

from __future__ import annotations

import math

import pytest
from wmr.control.asmc import AsmcController
from wmr.control.body_motion import BodyMotionObserver
from wmr.control.eso import LinearEso
from wmr.control.params import PAPER_ROBOT
from wmr.control.plant import Plant
from wmr.control.slip import StepSlip
from wmr.control.slip_asmc import SlipAsmcController, SlipCompensation
from wmr.control.trajectories import Line
from wmr.control.types import Measurement, Reference
from wmr.runtime.config.controller import build_controller, parse_controller
from wmr.runtime.config.tools import ConfigError, Section

DT = 0.002


def _closed_loop(ctl: AsmcController, skid: float, seconds: float = 20.0, body: bool = True) -> list[float]:
    """The cross-track error of P over time on a 0.5 m/s line with a persistent skid from 2 s."""
    traj = Line(0.5, 0.0)
    plant = Plant(slip=StepSlip(2.0, 1e3, skid, 0.0, 0.0, ramp_s=0.5))
    plant.reset(0.0, 0.0, 0.0, 0.5, 0.0)
    ctl.reset(0.5, 0.0)
    errors = []
    for k in range(round(seconds / DT)):
        s = plant.state()
        ref = traj.sample(s.t_s)
        extra = (s.v_mps - s.forward_mps, s.lateral_mps, s.yaw_rate_radps) if body else (0.0, 0.0, math.nan)
        cmd, _ = ctl.update(Measurement(s.x_p_m, s.y_p_m, s.phi_rad, s.v_mps, s.w_radps, *extra), ref, DT)
        assert cmd.valid, k
        tr = min(20.0, max(-20.0, cmd.right_nm))
        tl = min(20.0, max(-20.0, cmd.left_nm))
        ctl.applied(tr, tl)
        plant.step(tr, tl, DT)
        errors.append(s.y_p_m - ref.y_m)
    return errors


def _slip_asmc(**comp: float) -> SlipAsmcController:
    return SlipAsmcController(
        observers=(LinearEso(100.0), LinearEso(100.0)), compensation=SlipCompensation(**comp)
    )


def test_a_persistent_skid_leaves_no_offset() -> None:
    """Issue 11: 0.3 m/s of skid at 0.5 m/s; ESO-ASMC crabs 0.89 m off, slip-asmc holds the line."""
    paper = _closed_loop(AsmcController(observers=(LinearEso(20.0), LinearEso(20.0))), 0.3)
    new = _closed_loop(_slip_asmc(), 0.3)
    assert abs(paper[-1]) > 0.5
    tail = new[-round(4.0 / DT) :]
    assert max(abs(e) for e in tail) < 0.02


def test_without_the_body_inputs_it_is_an_eso_asmc() -> None:
    """No slip, skid or gyro in the measurement: the skid is not compensated (nothing is invented)."""
    errors = _closed_loop(_slip_asmc(lateral_ki=0.0), 0.3, body=False)
    assert abs(errors[-1]) > 0.5


def test_the_lateral_error_is_removed_where_the_reference_stops() -> None:
    """A reference that stands still with the robot 0.2 m beside it: the goal is regulated."""
    ctl = _slip_asmc()
    plant = Plant()
    plant.reset(0.0, 0.2, 0.0, 0.0, 0.0)
    ctl.reset(0.0, 0.0)
    goal = Reference(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for _ in range(round(20.0 / DT)):
        s = plant.state()
        m = Measurement(s.x_p_m, s.y_p_m, s.phi_rad, s.v_mps, s.w_radps, 0.0, 0.0, s.yaw_rate_radps)
        cmd, _ = ctl.update(m, goal, DT)
        tr, tl = (min(20.0, max(-20.0, t)) for t in (cmd.right_nm, cmd.left_nm))
        ctl.applied(tr, tl)
        plant.step(tr, tl, DT)
    s = plant.state()
    assert ctl.parking
    assert math.hypot(s.x_p_m - 1.0, s.y_p_m) < 0.02
    assert abs(math.remainder(s.phi_rad, 2 * math.pi)) < 0.1
    assert abs(s.v_mps) < 0.01


def test_a_reference_stopped_by_the_supervisor_is_not_parked_on() -> None:
    ctl = _slip_asmc()
    held = Reference(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, speed_scale=0.0)
    m = Measurement(0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for _ in range(round(2.0 / DT)):
        ctl.update(m, held, DT)
    assert not ctl.parking


def test_invalid_inputs_give_an_invalid_zero_command_and_nan_body_inputs_are_ignored() -> None:
    ctl = _slip_asmc()
    ref = Reference(0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0)
    bad, _ = ctl.update(Measurement(math.nan, 0.0, 0.0, 0.0, 0.0), ref, DT)
    assert not bad.valid and (bad.right_nm, bad.left_nm) == (0.0, 0.0)
    ok, _ = ctl.update(Measurement(0.0, 0.0, 0.0, 0.5, 0.0, math.nan, math.inf, math.nan), ref, DT)
    assert ok.valid and math.isfinite(ok.right_nm) and ctl.skid_u == 0.0


def test_slip_compensation_settings_are_validated() -> None:
    with pytest.raises(ValueError, match="max_skid_ratio"):
        SlipCompensation(max_skid_ratio=1.0)
    with pytest.raises(ValueError, match="skid_filter_s"):
        SlipCompensation(skid_filter_s=-1.0)


def test_the_config_builds_slip_asmc_and_names_a_bad_key() -> None:
    cfg = parse_controller(Section({"kind": "slip-asmc", "slip": {"skid_filter_s": 0.3}}, "controller"))
    ctl = build_controller(cfg, PAPER_ROBOT)
    assert isinstance(ctl, SlipAsmcController) and ctl.compensation.skid_filter_s == 0.3
    with pytest.raises(ConfigError, match=r"controller\.slip"):
        parse_controller(Section({"kind": "slip-asmc", "slip": {"max_skid_ratio": 2.0}}, "controller"))


# --------------------------------------------------------------------------- body-motion observer


def _drive(obs: BodyMotionObserver, seconds: float, v_of_t: object, bias: float = 0.0) -> list[float]:
    """P moves straight along x at v(t); the observer gets the true position and a biased accel."""
    fn = v_of_t  # (t) -> (v, a)
    x = 0.0
    errs = []
    for k in range(round(seconds / DT)):
        t = k * DT
        v, a = fn(t)  # type: ignore[operator]
        obs.update(DT, v, x, 0.0, 0.0, 0.0, 0.0, 0.0, a + bias, bias)
        errs.append(obs.v_x - v)
        x += v * DT
    return errs


def test_an_accelerometer_bias_leaves_a_small_bounded_velocity_error() -> None:
    """2 b / w0, as the module says: 0.02 m/s^2 at 2 rad/s is 2 cm/s, and it does not grow."""
    obs = BodyMotionObserver(2.0)
    errs = _drive(obs, 20.0, lambda t: (0.5, 0.0), bias=0.02)
    assert errs[-1] == pytest.approx(0.02, abs=1e-3)
    assert abs(errs[-1] - errs[-2000]) < 1e-4
    assert abs(obs.v_y - 0.02) < 1e-3


def test_the_observer_follows_a_fast_velocity_change_through_the_accelerometer() -> None:
    """A 2 Hz velocity oscillation: the accelerometer carries it; the position alone lags."""
    w = 2 * math.pi * 2.0
    fast = BodyMotionObserver(2.0)
    errs = _drive(fast, 10.0, lambda t: (0.5 + 0.1 * math.sin(w * t), 0.1 * w * math.cos(w * t)))
    tail = errs[len(errs) // 2 :]
    assert max(abs(e) for e in tail) < 0.01
    blind = BodyMotionObserver(2.0)
    errs = []
    x = 0.0
    for k in range(round(10.0 / DT)):
        v = 0.5 + 0.1 * math.sin(w * k * DT)
        blind.update(DT, v, x, 0.0, 0.0, 0.0, 0.0, 0.0, math.nan, math.nan)  # no accelerometer
        errs.append(blind.v_x - v)
        x += v * DT
    assert max(abs(e) for e in errs[len(errs) // 2 :]) > 0.05


def test_the_observer_restarts_from_the_estimate_after_a_non_finite_input() -> None:
    obs = BodyMotionObserver()
    obs.update(DT, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    obs.update(DT, 0.5, math.inf, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert not obs.initialised
    obs.update(DT, 0.5, 1.0, 0.0, 0.0, 0.1, 0.02, 0.0, 0.0, 0.0)
    assert obs.initialised and obs.v_x == pytest.approx(0.4) and obs.u_skid == pytest.approx(0.02)
    with pytest.raises(ValueError):
        BodyMotionObserver(0.0)
