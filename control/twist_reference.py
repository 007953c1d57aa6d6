"""A reference driven by velocity commands (teleoperation, planners that output twists).

The reference pose is the commanded twist (v, w) integrated, so the tracking controller keeps running
(and its slip rejection with it) while an operator or a planner drives. It starts at the robot's pose
with the speeds of the reference it takes over (a twist has no path of its own to return to: started
at the old reference it would carry that reference's tracking error along, an offset the robot then
chases sideways and backwards). The twist ramps towards the last command within the acceleration
limits; a command older than the dead-man time, on the loop's clock, counts as (0, 0), so a lost
sender brings a controlled stop.

``advance`` moves it on (the loop, once a tick, at increasing path time: the pose and the ramps run in
path time, so the supervisor's time-scaling slows and stops it along its motion); ``sample`` only
reads (any thread), holding the last advanced state. While the supervisor stops the robot the speeds
are held (the stop's time-scaling brings the reference to a stand, at its own deceleration); the stop
``end``s the twist (no command counts any more), and ``rest`` puts it at rest once the reference
stands, whatever path time does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wmr.control.types import Reference


@dataclass(frozen=True, slots=True)
class TwistLimits:
    v_max_mps: float = 0.5
    w_max_radps: float = 1.0
    a_max_mps2: float = 0.5
    alpha_max_radps2: float = 2.0
    deadman_s: float = 0.3

    def __post_init__(self) -> None:
        for name in ("v_max_mps", "w_max_radps", "a_max_mps2", "alpha_max_radps2", "deadman_s"):
            value = getattr(self, name)
            if not (isinstance(value, float | int) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"TwistLimits.{name} must be a finite number > 0, got {value!r}")


def _toward(now: float, target: float, step: float) -> float:
    return target if abs(target - now) <= step else now + math.copysign(step, target - now)


class TwistReference:
    """The reference integrated from commanded twists; starts at ``start`` (the robot's pose, the
    speeds of the reference it takes over) at path time ``t0_s`` and loop time ``now_s``."""

    __slots__ = ("_cmd", "_cmd_t", "_ended", "_ref", "_t", "limits")

    def __init__(self, start: Reference, t0_s: float, limits: TwistLimits, now_s: float = 0.0) -> None:
        self.limits = limits
        self._t = t0_s
        self._ref = Reference(start.x_m, start.y_m, start.phi_rad, start.v_mps, start.w_radps, 0.0, 0.0)
        self._cmd = (start.v_mps, start.w_radps)
        self._cmd_t = now_s  # the takeover counts as a command: the dead-man runs from it
        self._ended = False

    @property
    def name(self) -> str:
        return "velocity"

    @property
    def at_rest(self) -> bool:
        return self._ref.v_mps == 0.0 and self._ref.w_radps == 0.0

    @property
    def ended(self) -> bool:
        """Stopped by the supervisor: it follows no command any more (a new one starts a new twist)."""
        return self._ended

    def command(self, v_mps: float, w_radps: float, now_s: float) -> tuple[float, float]:
        """A new target twist at loop time now_s, clamped to the speed limits; returns what was kept."""
        lim = self.limits
        v = max(-lim.v_max_mps, min(lim.v_max_mps, v_mps))
        w = max(-lim.w_max_radps, min(lim.w_max_radps, w_radps))
        if not self._ended:
            self._cmd, self._cmd_t = (v, w), now_s
        return v, w

    def target(self, now_s: float) -> tuple[float, float]:
        """The twist it ramps towards at loop time now_s: the last command; (0, 0) past the dead-man
        time or once ended."""
        if self._ended or now_s - self._cmd_t > self.limits.deadman_s:
            return 0.0, 0.0
        return self._cmd

    def advance(self, t_s: float, now_s: float, stopping: bool = False) -> None:
        """Move the reference on to path time t_s at loop time now_s (the loop, each tick).

        ``stopping``: the supervisor is stopping the robot (its speed scale is 0): the speeds are held,
        the time-scaling alone brings the reference to a stand (a ramp of the twist's own on top of it
        would brake harder than the stop's deceleration)."""
        dt = t_s - self._t
        if not dt > 0.0:
            return
        lim, r = self.limits, self._ref
        target_v, target_w = (r.v_mps, r.w_radps) if stopping else self.target(now_s)
        v = _toward(r.v_mps, target_v, lim.a_max_mps2 * dt)
        w = _toward(r.w_radps, target_w, lim.alpha_max_radps2 * dt)
        # Midpoint of the step's heading: second order for a steady turn.
        phi_mid = r.phi_rad + 0.5 * (r.w_radps + w) * 0.5 * dt
        vm = 0.5 * (r.v_mps + v)
        x = r.x_m + vm * math.cos(phi_mid) * dt
        y = r.y_m + vm * math.sin(phi_mid) * dt
        phi = r.phi_rad + 0.5 * (r.w_radps + w) * dt
        self._ref = Reference(x, y, phi, v, w, (v - r.v_mps) / dt, (w - r.w_radps) / dt)
        self._t = t_s

    def anchor(self, x_m: float, y_m: float, phi_rad: float) -> None:
        """Move the pose to the robot's (a stop from where it is, a re-engagement), keeping the speeds."""
        r = self._ref
        self._ref = Reference(x_m, y_m, phi_rad, r.v_mps, r.w_radps, r.v_dot, r.w_dot)

    def end(self) -> None:
        """The supervisor stopped the robot: no command counts any more (a velocity command after it
        starts a new twist); ``rest`` once the reference stands, else it ramps to rest."""
        self._ended = True

    def rest(self, now_s: float) -> None:
        """The reference stands (the speed scale is 0): a twist with nothing to follow (ended, or past
        its dead-man time) is at rest where it is, at once: path time, standing, would never ramp it."""
        if self.target(now_s) == (0.0, 0.0):
            r = self._ref
            self._ref = Reference(r.x_m, r.y_m, r.phi_rad, 0.0, 0.0, 0.0, 0.0)

    def sample(self, t_s: float) -> Reference:
        return self._ref
