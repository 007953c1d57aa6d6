"""What a 3D view of the robot needs beside its pose: the state sample's ``proximity`` block (every
sample) and the scene (``wmr.telemetry.scene/1``, about once a second: the body, the ultrasonic ring and
the obstacle detector's cones, the reference path ahead). Schemas: runtime/telemetry/schema.py.

Both are built from plain values, in the loop's thread at the telemetry rate (``proximity_block``) or
once a second (``scene_sample`` and ``path_ahead``: 41 trajectory samples, ~40 us); the loop's
other ticks do nothing here. A value with no echo (nothing in range, never reported, no distance) is
``NO_ECHO_M`` (-1), not null: plots show it, and the Foxglove-safe schemas have no nullable number.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from wmr.runtime.telemetry.schema import SCENE_SCHEMA, wrap_pi

if TYPE_CHECKING:
    from wmr.control.types import Trajectory
    from wmr.drivers.interfaces import DriverSet

NO_ECHO_M = -1.0
#: The scene's reference path ahead: so many seconds of path time, a pose every step.
PATH_AHEAD_S = 5.0
PATH_AHEAD_STEP_S = 0.125
#: The body's radius when no range sensor says where the body ends (m).
DEFAULT_BODY_RADIUS_M = 0.35

Cone = tuple[float, float, float, float, float]  # x_m, y_m, yaw_rad, fov_rad, max_range_m (base_link)


def _echo(v: float | None) -> float:
    # NaN, inf (nothing in range) and None (never reported) are no echo.
    return v if v is not None and v < math.inf and v == v else NO_ECHO_M


def proximity_block(
    ranges: Sequence[float | None],
    clearance_m: float,
    obstacle: bool | None = None,
    obstacle_m: float = math.nan,
    touch: bool | None = None,
) -> dict[str, Any]:
    """The state sample's ``proximity`` (a sensor kind given as None is left out)."""
    out: dict[str, Any] = {"ranges_m": [_echo(r) for r in ranges], "clearance_m": _echo(clearance_m)}
    if obstacle is not None:
        out["obstacle"] = obstacle
        out["obstacle_m"] = _echo(obstacle_m)
    if touch is not None:
        out["touch"] = touch
    return out


def drivers_proximity(ds: DriverSet, clearance_m: float) -> dict[str, Any] | None:
    """``proximity_block`` from the drivers' latest readings (None: the robot has no proximity sensor)."""
    if ds.ranges is None and ds.obstacle is None and ds.touch is None:
        return None
    ranges = [None if r is None else r.range_m for r in ds.ranges.latest()] if ds.ranges is not None else []
    ob = ds.obstacle.latest() if ds.obstacle is not None else None
    touch = ds.touch.latest() if ds.touch is not None else None
    return proximity_block(
        ranges,
        clearance_m,
        None if ds.obstacle is None else (ob is not None and ob.detected),
        ob.distance_m if ob is not None else math.nan,
        None if ds.touch is None else (touch is not None and touch.pressed),
    )


def cones(ds: DriverSet) -> tuple[list[Cone], Cone | None]:
    """The ring's and the detector's geometry (what the drivers say; none when they say nothing)."""
    ring: list[Cone] = []
    if ds.ranges is not None and hasattr(ds.ranges, "geometry"):
        ring = [(g.x_m, g.y_m, g.yaw_rad, g.fov_rad, g.max_range_m) for g in ds.ranges.geometry()]
    det: Cone | None = None
    if ds.obstacle is not None and hasattr(ds.obstacle, "geometry"):
        g = ds.obstacle.geometry()
        if g is not None:
            det = (g.x_m, g.y_m, g.yaw_rad, g.fov_rad, g.max_range_m)
    return ring, det


def path_ahead(trajectory: Trajectory, tau: float) -> list[tuple[float, float, float]]:
    """The trajectory from path time ``tau`` on: (x, y, yaw) every ``PATH_AHEAD_STEP_S``."""
    n = round(PATH_AHEAD_S / PATH_AHEAD_STEP_S)
    out = []
    for k in range(n + 1):
        r = trajectory.sample(tau + k * PATH_AHEAD_STEP_S)
        out.append((r.x_m, r.y_m, wrap_pi(r.phi_rad)))
    return out


def scene_sample(
    *,
    robot: str,
    t_s: float,
    half_track_m: float,
    wheel_radius_m: float,
    sensors: Sequence[Cone],
    detector: Cone | None,
    path: Sequence[tuple[float, float, float]],
    step_s: float = PATH_AHEAD_STEP_S,
) -> dict[str, Any]:
    """The scene (wmr.telemetry.scene/1): the body (a disc about P through the ring's sensors), the
    cones in base_link, the reference's (x, y, yaw) in map one every ``step_s`` of path time."""
    radius = max((math.hypot(c[0], c[1]) for c in sensors), default=DEFAULT_BODY_RADIUS_M)

    def cone(g: Cone) -> dict[str, float]:
        return {"x_m": g[0], "y_m": g[1], "yaw_rad": g[2], "fov_rad": g[3], "max_range_m": g[4]}

    out: dict[str, Any] = {
        "schema": SCENE_SCHEMA,
        "robot": robot,
        "t_s": t_s,
        "frame_id": "map",
        "body": {"radius_m": radius, "half_track_m": half_track_m, "wheel_radius_m": wheel_radius_m},
        "sensors": [cone(g) for g in sensors],
        "path_ahead": {
            "horizon_s": step_s * max(0, len(path) - 1),
            "step_s": step_s,
            "poses": [{"x_m": x, "y_m": y, "yaw_rad": a} for x, y, a in path],
        },
    }
    if detector is not None:
        out["detector"] = cone(detector)
    return out
