"""Safety supervision of the loop: states RUN/SLOW/STOP/ESTOP/FAULT, the torque gate and the speed scale.

See docs/safety.md. Everything here is pure (no I/O, no clock, no threads) and cheap per tick.
"""

from wmr.runtime.safety.config import SafetyConfig
from wmr.runtime.safety.geometry import SensorCone, SensorLayout
from wmr.runtime.safety.inputs import SafetyInputs, SafetyOutput, SafetyState, Transition
from wmr.runtime.safety.speed_scaler import SpeedScaler
from wmr.runtime.safety.supervisor import CAUSE_KINDS, SafetySupervisor

__all__ = [
    "CAUSE_KINDS",
    "SafetyConfig",
    "SafetyInputs",
    "SafetyOutput",
    "SafetyState",
    "SafetySupervisor",
    "SensorCone",
    "SensorLayout",
    "SpeedScaler",
    "Transition",
]
