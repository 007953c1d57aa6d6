"""A reference driven by velocity commands (teleoperation, planners that output twists).

The reference pose is the commanded twist (v, w) integrated, so the tracking controller keeps running
(and its slip rejection with it) while an operator or a planner drives. The twist ramps towards the
last command within the acceleration limits; a command older than the dead-man time counts as (0, 0),
so a lost sender brings a controlled stop. ``advance`` moves it on (the loop, once a tick, at
increasing path time); ``sample`` only reads (any thread), holding the last advanced state.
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
    """The reference integrated from commanded twists; starts at ``start`` (the reference it takes over)."""

    __slots__ = ("_cmd", "_cmd_t", "_ref", "_t", "limits")

    def __init__(self, start: Reference, t0_s: float, limits: TwistLimits) -> None:
        self.limits = limits
        self._t = t0_s
        self._ref = Reference(start.x_m, start.y_m, start.phi_rad, start.v_mps, start.w_radps, 0.0, 0.0)
        self._cmd = (start.v_mps, start.w_radps)
        self._cmd_t = t0_s  # the takeover counts as a command: the dead-man runs from it

    @property
    def name(self) -> str:
        return "velocity"

    @property
    def at_rest(self) -> bool:
        return self._ref.v_mps == 0.0 and self._ref.w_radps == 0.0

    def command(self, v_mps: float, w_radps: float, t_s: float) -> tuple[float, float]:
        """A new target twist at path time t_s, clamped to the speed limits; returns what was kept."""
        lim = self.limits
        v = max(-lim.v_max_mps, min(lim.v_max_mps, v_mps))
        w = max(-lim.w_max_radps, min(lim.w_max_radps, w_radps))
        self._cmd, self._cmd_t = (v, w), t_s
        return v, w

    def advance(self, t_s: float) -> None:
        """Move the reference on to path time t_s (the loop, each tick)."""
        dt = t_s - self._t
        if not dt > 0.0:
            return
        lim, r = self.limits, self._ref
        target_v, target_w = self._cmd if t_s - self._cmd_t <= lim.deadman_s else (0.0, 0.0)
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

    def sample(self, t_s: float) -> Reference:
        return self._ref
