"""The ``paths`` section: how a path (``wmr/<id>/cmd/path``) or a velocity command (``cmd/velocity``)
from a planner or an operator is accepted and limited. Every key's type, unit, bounds and default
stated once, here."""

from __future__ import annotations

from dataclasses import dataclass

from wmr.drivers.settings import setting


@dataclass(frozen=True, slots=True)
class PathsConfig:
    v_max_mps: float = setting(0.5, unit="m/s", gt=0.0, max=5.0, doc="top speed along a path")
    a_max_mps2: float = setting(0.5, unit="m/s^2", gt=0.0, max=10.0, doc="acceleration along it")
    j_max_mps3: float = setting(2.0, unit="m/s^3", gt=0.0, max=100.0, doc="jerk along it")
    a_lat_max_mps2: float = setting(0.5, unit="m/s^2", gt=0.0, max=10.0, doc="lateral acceleration")
    max_points: int = setting(10_000, min=2, max=1_000_000, doc="most points a path may have")
    max_length_m: float = setting(1000.0, unit="m", gt=0.0, doc="longest path accepted")
    max_start_distance_m: float = setting(
        2.0, unit="m", gt=0.0, doc="farthest the path's first point may be from the robot"
    )
    max_payload_bytes: int = setting(
        2_000_000, min=1024, doc="largest path message accepted (JSON), read before parsing"
    )
    splice_lead_s: float = setting(
        0.5,
        unit="s",
        gt=0.0,
        max=10.0,
        doc="path time ahead of the reference where a new path takes over (planning happens meanwhile)",
    )
    slip_slowdown: float = setting(
        2.0,
        unit="s/m",
        min=0.0,
        max=100.0,
        doc="speed scale 1 / (1 + slip_slowdown * estimated slip speed): slower where the wheels slip",
    )
    done_tolerance_m: float = setting(
        0.05, unit="m", gt=0.0, doc="distance to the last point within which a path is done"
    )
    done_timeout_s: float = setting(
        5.0, unit="s", gt=0.0, doc="after the reference ends, how long the robot may take to get there"
    )
    w_max_radps: float = setting(1.0, unit="rad/s", gt=0.0, max=20.0, doc="velocity commands: top yaw rate")
    alpha_max_radps2: float = setting(
        2.0, unit="rad/s^2", gt=0.0, max=100.0, doc="velocity commands: yaw acceleration"
    )
    deadman_s: float = setting(
        0.3, unit="s", gt=0.0, max=10.0, doc="velocity commands: older than this, the robot stops (ramped)"
    )
