"""The supervisor's cause kinds as bits: one bit a kind, masks by the state each leads to.

Kept apart from the supervisor (runtime/safety/supervisor.py) so its table reads in one place; the
supervisor's hot path tests these masks (a quiet tick costs a few comparisons).
"""

from __future__ import annotations

from wmr.drivers.registry import KINDS

# Cause kinds, in severity order. Each is one bit of a mask: bit i is CAUSE_KINDS[i].
FAULT_KINDS = ("drive_fault", "stale:drives", "nonfinite")
ESTOP_KINDS = ("touch", "stale:touch", "operator_estop", "stop_monitor")
STOP_KINDS = (  # STOP until a start, once cleared
    "stale:position",
    "stale:imu",
    "stale:ranges",
    "stale:obstacle",
    "fix_age",
    "position_std",
    "pose_jump",
    "saturation",
    "tracking_error",
    "overrun",
    "controller_invalid",
    "invalid_ranges",
    "operator_stop",
)
STREAMS = KINDS  # one input stream a device kind
AUTO_KINDS = ("obstacle", *(f"nodata:{s}" for s in STREAMS))  # STOP, cleared by itself
CAUSE_KINDS: tuple[str, ...] = (*FAULT_KINDS, *ESTOP_KINDS, *STOP_KINDS, *AUTO_KINDS, "obstacle_slow")
BIT = {k: 1 << i for i, k in enumerate(CAUSE_KINDS)}


def mask(kinds: tuple[str, ...]) -> int:
    m = 0
    for k in kinds:
        m |= BIT[k]
    return m


FAULT = mask(FAULT_KINDS)
ESTOP = mask(ESTOP_KINDS)
STOP = mask(STOP_KINDS)
AUTO = mask(AUTO_KINDS)
EVENTS = mask(("operator_estop", "stop_monitor", "operator_stop"))  # last one tick, never "persist"
LATCHING = FAULT | ESTOP
START_BLOCK = LATCHING | STOP | (AUTO & ~BIT["obstacle"])  # obstacle clearance never blocks a start
B_DRIVE_FAULT = BIT["drive_fault"]
B_NONFINITE = BIT["nonfinite"]
B_TOUCH = BIT["touch"]
B_OP_ESTOP = BIT["operator_estop"]
B_STOP_MONITOR = BIT["stop_monitor"]
B_FIX_AGE = BIT["fix_age"]
B_POS_STD = BIT["position_std"]
B_POSE_JUMP = BIT["pose_jump"]
B_SATURATION = BIT["saturation"]
B_TRACKING = BIT["tracking_error"]
B_OVERRUN = BIT["overrun"]
B_CTL_INVALID = BIT["controller_invalid"]
B_INVALID_RANGES = BIT["invalid_ranges"]
B_OP_STOP = BIT["operator_stop"]
B_OBSTACLE = BIT["obstacle"]
B_SLOW = BIT["obstacle_slow"]
STALE_BIT = tuple(BIT[f"stale:{s}"] for s in STREAMS)
NODATA_BIT = tuple(BIT[f"nodata:{s}"] for s in STREAMS)
