"""The safety supervisor: each input reaches its safe state within its budget, latching and resets,
the torque gate, the direction-dependent obstacle clearance, the speed scaler, and random inputs."""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from wmr.control.types import Reference
from wmr.drivers.interfaces import ObstacleState, RangeReading, RangeSensorGeometry, TouchState, WheelState
from wmr.drivers.ultrasonic_ring import DEFAULT_RING
from wmr.runtime.safety import (
    CAUSE_KINDS,
    SafetyConfig,
    SafetyInputs,
    SafetyOutput,
    SafetyState,
    SafetySupervisor,
    SensorLayout,
    SpeedScaler,
)

RUN, SLOW, STOP, ESTOP, FAULT = (
    SafetyState.RUN,
    SafetyState.SLOW,
    SafetyState.STOP,
    SafetyState.ESTOP,
    SafetyState.FAULT,
)
RING = tuple(RangeSensorGeometry(*row) for row in DEFAULT_RING)  # 8 sensors, 45 deg apart, 30 deg FOV
DETECTOR = RangeSensorGeometry(0.35, 0.0, 0.0, math.radians(30.0), 1.5)
DT = 0.002  # 500 Hz
STREAMS = ("drives", "position", "imu", "ranges", "obstacle", "touch")
R, B = 0.06, 0.20  # wheel radius, half track of the paper's robot


class Rig:
    """A supervisor fed at 500 Hz with every stream fresh unless told to go silent."""

    def __init__(self, cfg: SafetyConfig | None = None, *, geometry: tuple[RangeSensorGeometry, ...] = RING):
        self.cfg = cfg or SafetyConfig()
        self.sup = SafetySupervisor(self.cfg, geometry, DETECTOR)
        self.inp = SafetyInputs(ranges=(math.inf,) * len(geometry), v_ref_mps=0.5)
        self.now = 0.0
        self.silent: set[str] = set()
        for s in STREAMS:
            setattr(self.inp, f"{s}_t_s", 0.0)

    def tick(self, **changes: object) -> SafetyOutput:
        self.now += DT
        inp = self.inp
        inp.now_s = self.now
        for s in STREAMS:
            if s not in self.silent and getattr(inp, f"{s}_t_s") is not None:
                setattr(inp, f"{s}_t_s", self.now)
        for k, v in changes.items():
            setattr(inp, k, v)
        return self.sup.update(inp)

    def run_until(self, pred: Callable[[SafetyOutput], bool], max_s: float) -> tuple[SafetyOutput, float]:
        t0 = self.now
        while self.now - t0 < max_s:
            out = self.tick()
            if pred(out):
                return out, self.now - t0
        raise AssertionError(f"not reached within {max_s} s: {self.sup.last_output}")

    def started(self, v: float = 0.5) -> Rig:
        self.tick()
        assert self.sup.command_start() == (True, [])
        out = self.tick(v_mps=v)
        assert out.state is RUN, out
        return self


# --------------------------------------------------------------------------- configuration


def test_config_defaults() -> None:
    c = SafetyConfig()
    assert (c.torque_limit_nm, c.wheel_speed_limit_radps, c.wheel_accel_limit_radps2, c.decel_mps2) == (
        20.0,
        30.0,
        20.0,
        1.0,
    )
    assert (c.slow_distance_m, c.stop_distance_m, c.obstacle_detector_stop) == (1.0, 0.35, True)
    assert (c.drives_timeout_s, c.position_timeout_s, c.imu_timeout_s) == (0.05, 1.0, 0.1)
    assert (c.ranges_timeout_s, c.obstacle_timeout_s, c.touch_timeout_s) == (0.3, 0.3, 0.1)
    assert (c.pose_jump_m, c.max_position_std_m, c.overrun_streak_limit) == (0.3, 0.2, 20)
    assert (c.saturation_time_s, c.tracking_error_limit_m, c.require_start_after_reset) == (1.0, 1.5, True)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("torque_limit_nm", 0.0),
        ("decel_mps2", -1.0),
        ("position_timeout_s", math.nan),
        ("touch_timeout_s", math.inf),
        ("stop_distance_m", 1.5),  # not below slow_distance_m
        ("overrun_streak_limit", 0),
        ("overrun_streak_limit", 2.5),
        ("tracking_error_limit_m", -0.1),
        ("obstacle_detector_stop", 1),
        ("fov_margin_deg", 95.0),
        ("pose_jump_m", "0.3"),
    ],
)
def test_config_rejects_bad_values_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        SafetyConfig(**{field: value})  # type: ignore[arg-type]


def test_stopping_distance_check_of_the_defaults() -> None:
    """docs/safety.md: at 1 m/s the ramp needs 0.5 m plus the reaction; slow_distance covers it."""
    c = SafetyConfig()
    assert c.stopping_distance_m(1.0, 0.0) == pytest.approx(0.5)
    reaction = 0.05 + DT  # one ultrasonic cycle (20 Hz) + one tick
    assert c.stopping_distance_m(1.0, reaction) == pytest.approx(0.552)
    assert c.stopping_distance_m(1.0, reaction) < c.slow_distance_m - c.stop_distance_m
    v_max = c.max_approach_speed_mps(reaction)
    assert v_max == pytest.approx(1.089, abs=1e-3)
    assert c.stopping_distance_m(v_max, reaction) == pytest.approx(c.slow_distance_m - c.stop_distance_m)


# --------------------------------------------------------------------------- touch: same tick, latched


def test_touch_gives_estop_and_zero_torque_on_the_same_tick() -> None:
    rig = Rig().started()
    out = rig.tick(touch_pressed=True)
    assert out.state is ESTOP
    assert not out.torque_enabled and not out.drives_enabled
    assert rig.sup.gate(10.0, 10.0, 5.0, 5.0) == (0.0, 0.0)
    assert out.reasons[0] == "touch pressed"


def test_estop_stays_latched_after_the_touch_is_released() -> None:
    rig = Rig().started()
    rig.tick(touch_pressed=True)
    for _ in range(500):
        out = rig.tick(touch_pressed=False, v_mps=0.0)
    assert out.state is ESTOP and out.awaiting_reset and not out.torque_enabled
    assert any("reset required" in r and "touch pressed" in r for r in out.reasons)
    assert rig.sup.gate(5.0, 5.0, 0.0, 0.0) == (0.0, 0.0)
    assert rig.sup.command_start() == (False, ["ESTOP: reset required first"])


def test_reset_refused_while_the_cause_persists_or_the_robot_moves_then_recovery() -> None:
    rig = Rig().started()
    rig.tick(touch_pressed=True)
    ok, reasons = rig.sup.request_reset()
    assert not ok and reasons == ["touch pressed", "robot still moving (0.50 m/s, 0.00 rad/s)"]
    rig.tick(touch_pressed=False, v_mps=0.3)  # released, but still rolling
    ok, reasons = rig.sup.request_reset()
    assert not ok and reasons == ["robot still moving (0.30 m/s, 0.00 rad/s)"]
    rig.tick(v_mps=0.0)
    assert rig.sup.request_reset() == (True, [])
    out = rig.tick()
    assert out.state is STOP and out.awaiting_start and out.torque_enabled and out.drives_enabled
    assert out.holding
    assert rig.sup.command_start() == (True, [])
    out = rig.tick()
    assert out.state is RUN and out.speed_scale == 1.0
    assert rig.sup.resets_refused == 2 and rig.sup.resets_accepted == 1
    kinds = [(t.from_state, t.to_state) for t in rig.sup.take_transitions()]
    assert kinds == [(STOP, RUN), (RUN, ESTOP), (ESTOP, STOP), (STOP, RUN)]


def test_without_require_start_a_reset_goes_straight_to_run() -> None:
    rig = Rig(SafetyConfig(require_start_after_reset=False))
    assert rig.tick().state is RUN  # no start needed after power-on either
    rig.sup.command_estop()
    assert rig.tick().state is ESTOP
    assert rig.sup.request_reset() == (True, [])
    assert rig.tick().state is RUN


def test_reset_of_nothing_is_refused_with_a_reason() -> None:
    rig = Rig().started()
    assert rig.sup.request_reset() == (False, ["nothing to reset: state RUN"])


# --------------------------------------------------------------------------- stale streams


@pytest.mark.parametrize(
    ("stream", "timeout_field", "safe", "label"),
    [
        ("drives", "drives_timeout_s", FAULT, "drive feedback"),
        ("touch", "touch_timeout_s", ESTOP, "touch sensor"),
        ("position", "position_timeout_s", STOP, "position fix"),
        ("imu", "imu_timeout_s", STOP, "IMU"),
        ("ranges", "ranges_timeout_s", STOP, "ultrasonic ranges"),
        ("obstacle", "obstacle_timeout_s", STOP, "obstacle detector"),
    ],
)
def test_a_silent_stream_reaches_its_safe_state_within_timeout_plus_one_tick(
    stream: str, timeout_field: str, safe: SafetyState, label: str
) -> None:
    rig = Rig().started()
    timeout = getattr(rig.cfg, timeout_field)
    rig.silent.add(stream)
    out, took = rig.run_until(lambda o: o.state is not RUN, timeout + 1.0)
    assert out.state is safe
    assert took <= timeout + DT + 1e-9
    assert took >= timeout - 1e-9  # and not before its timeout
    assert any(r.startswith(label) and r.endswith("s old") for r in out.reasons), out.reasons
    assert rig.sup.counters[f"stale:{stream}"] == 1
    if safe is STOP:
        assert out.torque_enabled and out.drives_enabled  # stop category 1
    else:
        assert not out.torque_enabled and not out.drives_enabled  # category 0


def test_position_fix_reason_reads_its_age() -> None:
    rig = Rig().started()
    rig.tick(position_t_s=rig.now - 1.4)
    assert "position fix 1.4 s old" in rig.sup.last_output.reasons


def test_a_stale_stop_needs_a_start_once_the_stream_is_back() -> None:
    rig = Rig().started()
    rig.silent.add("imu")
    rig.run_until(lambda o: o.state is STOP, 1.0)
    ok, reasons = rig.sup.command_start()
    assert not ok and reasons[0].startswith("IMU ")
    assert rig.sup.starts_refused == 1
    rig.silent.clear()
    out = rig.tick()
    assert out.state is STOP and out.awaiting_start  # cause gone, still stopped
    assert any("start required (stopped by: IMU" in r for r in out.reasons)
    assert rig.sup.command_start() == (True, [])
    assert rig.tick().state is RUN


def test_a_stream_that_never_reported_holds_stop_without_latching() -> None:
    rig = Rig()
    rig.inp.touch_t_s = -math.inf
    rig.silent.add("touch")
    out = rig.tick()
    assert out.state is STOP and "touch sensor: no data yet" in out.reasons
    assert rig.sup.command_start() == (False, ["touch sensor: no data yet"])
    rig.silent.clear()  # first sample arrives
    assert rig.tick().state is STOP  # still waiting for the power-on start
    assert rig.sup.command_start() == (True, [])
    assert rig.tick().state is RUN
    # After the first sample, silence is what it is for that stream: ESTOP for touch.
    rig.silent.add("touch")
    rig.inp.touch_t_s = -math.inf  # even a driver that forgets its time
    assert rig.tick().state is ESTOP


def test_an_unconfigured_device_is_not_checked() -> None:
    rig = Rig()
    rig.inp.imu_t_s = None
    rig.inp.ranges_t_s = None
    rig.inp.ranges = ()
    rig.started()
    for _ in range(200):
        assert rig.tick().state is RUN


# --------------------------------------------------------------------------- STOP causes (start needed)


@pytest.mark.parametrize(
    ("kind", "changes", "fragment"),
    [
        ("pose_jump", {"last_correction_m": 0.45}, "pose jump 0.45 m > 0.3 m"),
        ("position_std", {"position_std_m": 0.25}, "position std 0.25 m > 0.2 m"),
        ("fix_age", {"fix_age_s": 1.4}, "no accepted position fix for 1.4 s"),
        ("tracking_error", {"tracking_error_m": 1.8}, "tracking error 1.8 m > 1.5 m"),
        ("overrun", {"overrun_streak": 20}, "20 loop overruns in a row"),
        ("controller_invalid", {"cmd_valid": False}, "controller output invalid"),
    ],
)
def test_health_causes_stop_until_cleared_and_started(
    kind: str, changes: dict[str, object], fragment: str
) -> None:
    rig = Rig().started()
    out = rig.tick(**changes)
    assert out.state is STOP and out.speed_scale == 0.0 and out.torque_enabled
    assert fragment in out.reasons
    assert rig.sup.counters[kind] == 1
    assert rig.sup.command_start() == (False, [fragment])
    for _ in range(10):
        assert rig.tick().state is STOP  # still present: counted once
    assert rig.sup.counters[kind] == 1
    defaults = SafetyInputs()
    rig.tick(**{k: getattr(defaults, k) for k in changes})
    assert rig.sup.last_output.state is STOP  # cleared, but no automatic restart
    assert rig.sup.command_start() == (True, [])
    assert rig.tick().state is RUN


def test_tracking_error_limit_zero_switches_the_check_off() -> None:
    rig = Rig(SafetyConfig(tracking_error_limit_m=0.0)).started()
    assert rig.tick(tracking_error_m=50.0).state is RUN


def test_torque_saturation_stops_after_saturation_time() -> None:
    rig = Rig().started()
    rig.tick(tau_r_nm=25.0, tau_l_nm=3.0)
    out, took = rig.run_until(lambda o: o.state is STOP, 2.0)
    assert took == pytest.approx(rig.cfg.saturation_time_s, abs=DT + 1e-9)
    assert any(r.startswith("torque at the limit for") for r in out.reasons)
    rig.tick(tau_r_nm=19.0)  # a break restarts the clock
    rig.sup.command_start()
    rig.tick(tau_r_nm=19.0)
    rig.tick(tau_r_nm=20.0)
    for _ in range(int(0.9 / DT)):
        assert rig.tick().state is RUN


def test_operator_stop_is_a_controlled_stop_and_needs_a_start() -> None:
    rig = Rig().started()
    rig.sup.command_stop()
    out = rig.tick()
    assert out.state is STOP and out.torque_enabled and "operator stop" in out.reasons
    out = rig.tick()
    assert out.state is STOP and out.awaiting_start
    rig.sup.command_start()
    assert rig.tick().state is RUN
    rig.sup.command_stop()
    rig.sup.command_start()  # stop and start in the same tick: the stop wins
    assert rig.tick().state is STOP


def test_operator_estop_latches() -> None:
    rig = Rig().started()
    rig.sup.command_estop()
    out = rig.tick()
    assert out.state is ESTOP and not out.torque_enabled and "operator e-stop" in out.reasons
    rig.tick(v_mps=0.0)  # rolled out (torque off)
    assert rig.sup.request_reset() == (True, [])  # an event: it does not persist
    assert rig.tick().state is STOP


def test_a_stop_that_does_not_reach_standstill_escalates_to_estop() -> None:
    rig = Rig().started(v=0.5)
    rig.sup.command_stop()
    rig.tick()
    cfg = rig.cfg
    # The robot keeps 0.5 m/s: caught once the commanded ramp (0.5 m/s to 0 over 0.5 / decel, after
    # the margin) has come down by more than the tolerance.
    ramp = 0.5 / cfg.decel_mps2
    budget = cfg.stop_monitor_margin_s + ramp * cfg.stop_monitor_speed_mps / 0.5
    out, took = rig.run_until(lambda o: o.state is not STOP, budget + 0.1)
    assert out.state is ESTOP and took == pytest.approx(budget, abs=2 * DT)
    assert any(r.startswith("stop not progressing as commanded") for r in out.reasons)
    assert rig.sup.counters["stop_monitor"] == 1


def test_a_stop_decelerating_as_commanded_is_not_escalated_for_residual_creep() -> None:
    """Issue 10.2: a robot that follows the stop ramp and then creeps at -0.02 m/s (the controller
    driving back to the frozen reference) is not e-stopped."""
    rig = Rig().started(v=0.5)
    rig.sup.command_stop()
    rig.tick(v_mps=0.5)
    ramp = 0.5 / rig.cfg.decel_mps2
    t0 = rig.now
    while rig.now - t0 < 6.0:
        late = max(0.0, rig.now - t0 - 0.3)  # lagging the ramp by 0.3 s
        v = max(0.0, 0.5 * (1.0 - late / ramp))
        out = rig.tick(v_mps=v if v > 0.0 else -0.02)
        assert out.state is STOP, out.reasons
    assert rig.sup.counters["stop_monitor"] == 0


def test_a_stop_that_stalls_half_way_escalates() -> None:
    rig = Rig().started(v=0.5)
    rig.sup.command_stop()
    rig.tick(v_mps=0.5)
    t0 = rig.now
    out = rig.tick(v_mps=0.5)
    while rig.now - t0 < 3.0 and out.state is STOP:
        out = rig.tick(v_mps=max(0.25, 0.5 - (rig.now - t0)))  # decelerates, then holds 0.25 m/s
    assert out.state is ESTOP and rig.sup.counters["stop_monitor"] == 1


# --------------------------------------------------------------------------- FAULT


def test_drive_fault_latches_fault_and_reset_waits_for_the_drive() -> None:
    rig = Rig().started()
    out = rig.tick(drive_fault="EMCY 0x2310 continuous over-current (node 1)")
    assert out.state is FAULT and not out.torque_enabled and not out.drives_enabled
    assert out.reasons[0] == "drive fault: EMCY 0x2310 continuous over-current (node 1)"
    rig.tick(v_mps=0.0)
    ok, reasons = rig.sup.request_reset()
    assert not ok and reasons == ["drive fault: EMCY 0x2310 continuous over-current (node 1)"]
    rig.tick(drive_fault="")
    assert rig.sup.request_reset() == (True, [])
    assert rig.tick().state is STOP
    assert rig.sup.counters["drive_fault"] == 1


def test_nonfinite_controller_output_is_a_fault_with_zero_torque() -> None:
    rig = Rig().started()
    out = rig.tick(tau_r_nm=math.nan, tau_l_nm=1.0)
    assert out.state is FAULT and "non-finite controller output" in out.reasons
    assert rig.sup.gate(math.nan, 1.0, 0.0, 0.0) == (0.0, 0.0)
    assert rig.sup.counters["nonfinite"] == 1


def test_the_gate_itself_faults_on_a_nonfinite_torque() -> None:
    rig = Rig().started()
    rig.tick(tau_r_nm=1.0, tau_l_nm=1.0)
    assert rig.sup.gate(math.inf, 1.0, 0.0, 0.0) == (0.0, 0.0)
    assert rig.sup.state is FAULT and not rig.sup.torque_enabled
    assert rig.sup.gate(1.0, 1.0, 0.0, 0.0) == (0.0, 0.0)  # latched
    (tr,) = rig.sup.take_transitions()[-1:]
    assert (tr.from_state, tr.to_state) == (RUN, FAULT) and "non-finite" in tr.reasons[0]
    assert rig.sup.counters["nonfinite"] == 1
    assert rig.sup.request_reset()[0] is False  # the non-finite value is the last thing seen
    rig.tick(v_mps=0.0)
    assert rig.sup.request_reset() == (True, [])


# --------------------------------------------------------------------------- the torque gate


def test_torque_limit_is_curvature_preserving() -> None:
    rig = Rig().started()
    tr, tl = rig.sup.gate(40.0, -24.0, 0.0, 0.0)
    assert max(abs(tr), abs(tl)) == pytest.approx(20.0)
    assert tr / tl == pytest.approx(40.0 / -24.0)
    assert rig.sup.gate(12.0, 7.0, 0.0, 0.0) == (12.0, 7.0)  # within the limit: untouched
    assert rig.sup.limited_ticks == 1


def test_wheel_speed_limit_removes_accelerating_torque() -> None:
    rig = Rig().started()
    tr, tl = rig.sup.gate(5.0, -5.0, 31.0, 20.0)  # right wheel over 30 rad/s
    assert tr == 0.0  # would speed it up further
    assert tl == -5.0  # brakes the left wheel: kept


# --------------------------------------------------------------------------- obstacles by direction


def ranges_with(n: int = 8, **by_index: float) -> tuple[float | None, ...]:
    out: list[float | None] = [math.inf] * n
    for k, v in by_index.items():
        out[int(k[1:])] = v
    return tuple(out)


def test_layout_of_the_default_ring() -> None:
    layout = SensorLayout.build(RING, DETECTOR, 10.0)
    assert layout.forward == (0,) and layout.backward == (4,)
    assert layout.detector_forward and not layout.detector_backward


def test_obstacle_behind_does_not_stop_forward_motion() -> None:
    rig = Rig().started()
    out = rig.tick(v_mps=0.5, ranges=ranges_with(s4=0.1, s3=0.1, s5=0.1))
    assert out.state is RUN and out.speed_scale == 1.0 and out.direction == 1
    out = rig.tick(v_mps=-0.5)  # reversing into it
    assert out.state is STOP and "obstacle 0.10 m behind (ultrasonic 4)" in out.reasons


def test_obstacle_ahead_slows_then_stops_and_clears_by_itself() -> None:
    rig = Rig().started()
    out = rig.tick(v_mps=0.5, ranges=ranges_with(s0=0.675))
    assert out.state is SLOW and out.speed_scale == pytest.approx(0.5)
    assert "slowing: obstacle 0.68 m ahead (ultrasonic 0)" in out.reasons
    out = rig.tick(ranges=ranges_with(s0=0.31))
    assert out.state is STOP and out.speed_scale == 0.0 and out.torque_enabled
    assert "obstacle 0.31 m ahead (ultrasonic 0)" in out.reasons
    assert rig.tick(ranges=ranges_with(s0=0.38)).state is STOP  # inside the hysteresis band
    out = rig.tick(ranges=ranges_with(s0=0.41))
    assert out.state is SLOW  # automatic: no start needed
    assert rig.tick(ranges=ranges_with()).state is RUN
    assert rig.sup.counters["obstacle"] == 1 and rig.sup.counters["obstacle_slow"] == 2


def test_sideways_sensors_count_only_when_the_motion_is_in_their_fov_plus_margin() -> None:
    geometry = (
        RangeSensorGeometry(0.3, 0.1, math.radians(20.0)),  # 20 deg <= 15 + 10: protects forward
        RangeSensorGeometry(0.3, 0.2, math.radians(30.0)),  # 30 deg > 25: does not
        RangeSensorGeometry(0.0, 0.35, math.radians(90.0)),  # facing left
        RangeSensorGeometry(0.0, 0.35, math.radians(90.0), fov_rad=math.radians(170.0)),  # wide: both
    )
    layout = SensorLayout.build(geometry, None, 10.0)
    assert layout.forward == (0, 3) and layout.backward == (3,)
    rig = Rig(geometry=geometry).started()
    assert rig.tick(v_mps=0.5, ranges=(math.inf, 0.1, 0.1, math.inf)).state is RUN
    out = rig.tick(ranges=(0.2, math.inf, math.inf, math.inf))
    assert out.state is STOP and "obstacle 0.20 m ahead (ultrasonic 0)" in out.reasons
    rig2 = Rig(geometry=geometry).started()
    assert rig2.tick(v_mps=-0.5, ranges=(math.inf, math.inf, math.inf, 0.2)).state is STOP


def test_nearly_stopped_the_reference_gives_the_direction() -> None:
    rig = Rig().started()
    out = rig.tick(v_mps=0.01, v_ref_mps=0.3, ranges=ranges_with(s0=0.2))
    assert out.state is STOP and out.direction == 1
    out = rig.tick(v_mps=0.01, v_ref_mps=-0.3)  # will drive away from it
    assert out.state is SLOW or out.state is RUN
    assert out.direction == -1
    out = rig.tick(v_mps=0.0, v_ref_mps=0.0)  # turning on the spot: not translating
    assert out.direction == 0 and out.state is RUN


def test_obstacle_detector_counts_forward_only() -> None:
    rig = Rig().started()
    out = rig.tick(v_mps=0.5, obstacle_detected=True, obstacle_distance_m=0.9)
    assert out.state is STOP and "obstacle detected 0.90 m ahead (obstacle detector)" in out.reasons
    out = rig.tick(v_mps=-0.5)
    assert out.state is RUN
    out = rig.tick(v_mps=0.5, obstacle_distance_m=math.nan)
    assert out.state is STOP and "obstacle detected ahead (obstacle detector)" in out.reasons
    rig2 = Rig(SafetyConfig(obstacle_detector_stop=False)).started()
    out = rig2.tick(v_mps=0.5, obstacle_detected=True, obstacle_distance_m=0.675)
    assert out.state is SLOW and out.speed_scale == pytest.approx(0.5)


def test_invalid_range_readings_stop() -> None:
    rig = Rig().started()
    out = rig.tick(v_mps=0.5, ranges=ranges_with(s0=math.nan))
    assert out.state is STOP and "ultrasonic 0 range invalid (nan)" in out.reasons
    rig2 = Rig().started()
    out = rig2.tick(v_mps=0.5, ranges=(math.inf,) * 7)
    assert out.state is STOP and "7 ranges for 8 ultrasonic sensors" in out.reasons


def simulate_approach(wall_m: float, appear_s: float, v0: float = 1.0) -> tuple[float, SafetyOutput, float]:
    """A point robot driving a straight reference at v0 towards a wall (range = wall - front).

    Kinematics: v follows the scaled reference with |v_dot| <= decel_mps2. The ultrasonic ring
    measures at 20 Hz (the reading is held between cycles); the wall exists from ``appear_s`` on.
    Returns (minimum clearance, last output, final speed).
    """
    cfg = SafetyConfig()
    sup = SafetySupervisor(cfg, RING)
    scaler = SpeedScaler.from_config(cfg, R, B)
    scaler.reset(scale=1.0)  # cruising
    inp = SafetyInputs(drives_t_s=0.0, ranges_t_s=0.0, ranges=ranges_with(), v_mps=v0, v_ref_mps=v0)
    sup.update(inp)
    sup.command_start()
    x, v, t = 0.0, v0, 0.0
    front = 0.35
    next_scan, scan = 0.0, math.inf
    min_clear = math.inf
    out = sup.last_output
    for _ in range(int(8.0 / DT)):
        t += DT
        if t >= next_scan:
            next_scan += 0.05
            scan = wall_m - (x + front) if t >= appear_s else math.inf
            inp.ranges_t_s = t
        inp.now_s = t
        inp.drives_t_s = t
        inp.v_mps = v
        inp.ranges = (scan, *(math.inf,) * 7)
        out = sup.update(inp)
        scaler.step(out.speed_scale, DT, v0, 0.0)
        v_cmd = scaler.scale * v0
        dv = max(-cfg.decel_mps2 * DT, min(cfg.decel_mps2 * DT, v_cmd - v))
        v += dv
        x += v * DT
        if t >= appear_s:
            min_clear = min(min_clear, wall_m - (x + front))
    return min_clear, out, v


def test_robot_at_1mps_approaching_a_wall_stops_before_contact() -> None:
    min_clear, out, v = simulate_approach(wall_m=4.0, appear_s=0.0)
    assert min_clear > 0.0
    assert min_clear > 0.3  # it creeps up to about stop_distance_m, never through it
    assert v == pytest.approx(0.0, abs=1e-3)
    assert out.state in (STOP, SLOW)


def test_the_documented_approach_speed_is_where_the_stop_distance_starts_to_be_eaten() -> None:
    cfg = SafetyConfig()
    v_max = cfg.max_approach_speed_mps(0.05 + DT)  # 1.09 m/s with the defaults
    below, _, _ = simulate_approach(wall_m=4.0, appear_s=0.0, v0=0.98 * v_max)
    above, _, _ = simulate_approach(wall_m=4.0, appear_s=0.0, v0=1.1 * v_max)
    assert below >= cfg.stop_distance_m - 1e-3
    assert 0.0 < above < cfg.stop_distance_m - 0.05


def test_a_wall_appearing_inside_the_slow_zone_is_still_not_hit() -> None:
    # 0.75 m ahead of the front at 1 m/s: stopping distance 0.5 m + up to 0.052 s of reaction.
    min_clear, out, v = simulate_approach(wall_m=0.35 + 0.75 + 2.0, appear_s=2.0)
    assert min_clear > 0.0
    assert v == pytest.approx(0.0, abs=1e-3)
    assert out.state is STOP and out.holding


# --------------------------------------------------------------------------- transitions and counters


def test_transitions_and_counters_record_every_cause_with_reasons() -> None:
    rig = Rig().started()
    rig.tick(v_mps=0.5, ranges=ranges_with(s0=0.3))
    rig.tick(v_mps=0.5, ranges=ranges_with())
    rig.tick(touch_pressed=True)
    trs = rig.sup.take_transitions()
    assert [(t.from_state, t.to_state) for t in trs] == [(STOP, RUN), (RUN, STOP), (STOP, RUN), (RUN, ESTOP)]
    assert trs[0].reasons == ("operator start",)
    assert trs[1].reasons == ("obstacle 0.30 m ahead (ultrasonic 0)",)
    assert trs[2].reasons == ("cleared: obstacle 0.30 m ahead (ultrasonic 0)",)
    assert trs[3].reasons[0] == "touch pressed"
    assert trs[3].t_s == pytest.approx(rig.now)
    assert rig.sup.take_transitions() == []
    c = rig.sup.counters
    assert set(c) == set(CAUSE_KINDS)
    assert c["obstacle"] == 1 and c["touch"] == 1 and sum(c.values()) == 2


# --------------------------------------------------------------------------- the speed scaler


def test_speed_scaler_ramps_at_the_deceleration_limit_and_integrates_tau() -> None:
    s = SpeedScaler(1.0, 20.0, R, B, scale=1.0)
    steps = 0
    while s.scale > 0.0:
        s.step(0.0, DT, 1.0, 0.0)
        steps += 1
        assert s.scale_dot >= -1.0 - 1e-9  # 1 m/s^2 at v_ref 1 m/s
    assert steps * DT == pytest.approx(1.0, abs=DT)
    assert s.tau == pytest.approx(0.5, abs=DT)  # mean scale 0.5 over 1 s
    # A turning reference: the faster wheel (v + b w) / r = 25 rad/s limits the ramp to 0.8 /s.
    s.reset(scale=1.0)
    s.step(0.0, 0.1, 0.5, 5.0)
    assert s.scale == pytest.approx(1.0 - 0.08)
    s.step(1.0, 0.1, math.nan, 0.0)  # never NaN: a NaN reference gets the slowest ramp
    assert 0.0 <= s.scale <= 1.0
    s.halt()
    assert s.scale == 0.0 and s.scale_dot == 0.0


def test_speed_scaler_scaled_reference_uses_the_chain_rule() -> None:
    s = SpeedScaler(1.0, 20.0, R, B, scale=0.5)
    s.step(0.0, 0.1, 0.5, 0.0)  # s: 0.5 -> 0.3, s_dot = -2
    ref = Reference(1.0, 2.0, 0.3, 0.5, 0.2, 0.1, -0.4)
    out = s.scaled(ref)
    sc, sd = s.scale, s.scale_dot
    assert (out.x_m, out.y_m, out.phi_rad) == (1.0, 2.0, 0.3)
    assert out.v_mps == pytest.approx(sc * 0.5) and out.w_radps == pytest.approx(sc * 0.2)
    assert out.v_dot == pytest.approx(sc * sc * 0.1 + sd * 0.5)
    assert out.w_dot == pytest.approx(sc * sc * -0.4 + sd * 0.2)
    s.reset(scale=1.0)
    assert s.scaled(ref) is ref


# --------------------------------------------------------------------------- the input helpers


def test_input_helpers_take_the_driver_types() -> None:
    inp = SafetyInputs()
    inp.set_wheels(WheelState(1.0, 0.0, 0.0, 3.0, 4.0, 0.0, 0.0))
    assert (inp.drives_t_s, inp.psi_r_dot, inp.psi_l_dot) == (1.0, 3.0, 4.0)
    inp.set_ranges((RangeReading(0.9, 0, 1.2), RangeReading(0.8, 1, math.inf)))
    assert inp.ranges == (1.2, math.inf) and inp.ranges_t_s == 0.8  # the oldest sensor
    inp.set_ranges((RangeReading(0.9, 0, 1.2), None))
    assert list(inp.ranges) == [1.2, None] and inp.ranges_t_s == -math.inf
    inp.set_obstacle(ObstacleState(0.7, True, 0.4))
    assert (inp.obstacle_t_s, inp.obstacle_detected, inp.obstacle_distance_m) == (0.7, True, 0.4)
    inp.set_touch(None)
    assert inp.touch_t_s == -math.inf and not inp.touch_pressed
    inp.set_touch(TouchState(0.6, True))
    assert inp.touch_pressed


# --------------------------------------------------------------------------- random inputs

_any_float = st.one_of(
    st.floats(min_value=-50.0, max_value=50.0),
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, 20.0, -20.0, 30.5]),
)
_age = st.one_of(
    st.none(),
    st.just(math.inf),
    st.floats(min_value=0.0, max_value=2.0),
    st.just(math.nan),
)
_step = st.fixed_dictionaries(
    {
        "dt": st.sampled_from([DT, DT, DT, 0.05, 0.5, 0.0]),
        "v_mps": _any_float,
        "w_radps": _any_float,
        "psi_r_dot": _any_float,
        "psi_l_dot": _any_float,
        "tau_r_nm": _any_float,
        "tau_l_nm": _any_float,
        "cmd_valid": st.booleans(),
        "v_ref_mps": _any_float,
        "tracking_error_m": _any_float,
        "ages": st.tuples(*[_age] * 6),
        "ranges": st.lists(st.one_of(st.none(), _any_float), min_size=0, max_size=9).map(tuple),
        "obstacle_detected": st.booleans(),
        "obstacle_distance_m": _any_float,
        "touch_pressed": st.booleans(),
        "drive_fault": st.sampled_from(["", "", "", "EMCY 0x2310"]),
        "fix_age_s": _any_float,
        "position_std_m": _any_float,
        "last_correction_m": _any_float,
        "overrun_streak": st.integers(min_value=0, max_value=40),
        "command": st.sampled_from([None, None, None, "start", "stop", "estop", "reset"]),
    }
)


@settings(max_examples=150, deadline=None)
@given(st.lists(_step, min_size=1, max_size=40), st.booleans())
def test_random_input_sequences_never_raise_and_the_torque_stays_safe(
    steps: list[dict[str, object]], need_start: bool
) -> None:
    cfg = SafetyConfig(require_start_after_reset=need_start)
    sup = SafetySupervisor(cfg, RING, DETECTOR)
    inp = SafetyInputs()
    now = 0.0
    for s in steps:
        now += float(s["dt"])  # type: ignore[arg-type]
        inp.now_s = now
        for k, v in s.items():
            if k in ("dt", "ages", "command"):
                continue
            setattr(inp, k, v)
        for name, age in zip(STREAMS, s["ages"], strict=True):  # type: ignore[call-overload]
            setattr(inp, f"{name}_t_s", None if age is None else now - age)
        cmd = s["command"]
        if cmd == "start":
            sup.command_start()
        elif cmd == "stop":
            sup.command_stop()
        elif cmd == "estop":
            sup.command_estop()
        elif cmd == "reset":
            sup.request_reset()
        out = sup.update(inp)
        assert 0.0 <= out.speed_scale <= 1.0
        assert isinstance(out.reasons, tuple) and all(isinstance(r, str) for r in out.reasons)
        if out.state is not RUN:
            assert out.reasons
        tr, tl = sup.gate(inp.tau_r_nm, inp.tau_l_nm, inp.psi_r_dot, inp.psi_l_dot)
        assert math.isfinite(tr) and math.isfinite(tl)
        assert max(abs(tr), abs(tl)) <= cfg.torque_limit_nm * (1.0 + 1e-12)
        if sup.state in (ESTOP, FAULT) or not out.torque_enabled:
            assert (tr, tl) == (0.0, 0.0)
        if out.state in (ESTOP, FAULT):
            assert not out.torque_enabled and not out.drives_enabled
    for t in sup.take_transitions():
        assert t.from_state is not t.to_state and t.reasons


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-1.0, 2.0) | st.just(math.nan), _any_float, _any_float), min_size=1, max_size=50
    )
)
def test_speed_scaler_stays_in_range_and_within_its_rate(steps: list[tuple[float, float, float]]) -> None:
    s = SpeedScaler(1.0, 20.0, R, B, scale=1.0)
    for target, v_ref, w_ref in steps:
        before = s.scale
        s.step(target, DT, v_ref, w_ref)
        assert 0.0 <= s.scale <= 1.0
        assert abs(s.scale - before) <= s.max_rate(v_ref, w_ref) * DT * (1.0 + 1e-9)
        assert math.isfinite(s.tau)


# --------------------------------------------------------------------------- cost (measured, not asserted)


def test_update_cost_is_measured(record_property: Callable[[str, object], None]) -> None:
    """Median cost of update() + gate() on a quiet RUN tick and on a SLOW tick (reported, not asserted)."""
    results = {}
    for label, ranges in (("run", ranges_with()), ("slow", ranges_with(s0=0.7))):
        rig = Rig().started()
        rig.inp.ranges = ranges
        rig.inp.v_mps = 0.5
        sup, inp = rig.sup, rig.inp
        samples = []
        clock = time.perf_counter_ns
        for _ in range(5000):
            rig.now += DT
            now = rig.now
            inp.now_s = now
            inp.drives_t_s = inp.position_t_s = inp.imu_t_s = now
            inp.ranges_t_s = inp.obstacle_t_s = inp.touch_t_s = now
            t0 = clock()
            sup.update(inp)
            sup.gate(5.0, 4.0, 8.0, 7.0)
            samples.append(clock() - t0)
        results[label] = statistics.median(samples) / 1000.0
        record_property(f"safety_update_median_us_{label}", round(results[label], 2))
    assert all(math.isfinite(v) for v in results.values())


def test_config_replace_keeps_validation() -> None:
    with pytest.raises(ValueError, match="slow_distance_m"):
        replace(SafetyConfig(), slow_distance_m=-1.0)
