"""Paths from a planner or an operator (``wmr/<id>/cmd/path``): checked and planned off the tick,
spliced into the reference between ticks, followed to their end.

The heavy work (parsing, smoothing, time-parameterisation: wmr.control.path_plan) runs in the thread
that received the command, against the loop's reference as it stands: the new path takes over at
``t_splice`` = the reference's path time plus ``paths.splice_lead_s``, from the old reference's state
there, so the reference has no jump. The loop only swaps the trajectory (``accept``); a plan made
against a trajectory that has since been replaced, or one whose splice point the loop already passed,
is made again in the tick from the command's recorded arguments (the JSON and t_splice), which is
also how a replay gets the same path without the thread.

A path ends ``done`` once its reference has ended and the robot is within ``done_tolerance_m`` of the
last point, or ``aborted`` when another path or trajectory replaces it, when the robot latches ESTOP
or FAULT, or when it has not got there ``done_timeout_s`` after the reference ended.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from wmr.control.params import RobotParams
from wmr.control.path_plan import PathError, PathLimits, SplicedTrajectory, TimedPath, check_path, plan_path
from wmr.control.types import Trajectory
from wmr.runtime.config.paths import PathsConfig

_ID_MAX = 64


@dataclass(frozen=True, slots=True)
class PathRequest:
    """A path message, parsed: the points in the map frame, optional speeds, the sender's id for it."""

    path_id: str
    points: list[tuple[float, float]]
    speeds: list[float] | None


def parse_path_message(text: str, cfg: PathsConfig) -> PathRequest | str:
    """The path in a ``cmd/path`` payload (JSON), or why it is refused.

    ``{"path_id": "p1", "frame": "map", "points": [[x, y], ...]}`` or ``"poses": [[x, y, yaw], ...]``
    (the yaw is not used: the heading follows the curve), optional ``"speeds": [v, ...]`` (one per
    point, m/s, the most the path may go there).
    """
    if len(text.encode("utf-8", "surrogatepass")) > cfg.max_payload_bytes:
        return f"path message over paths.max_payload_bytes = {cfg.max_payload_bytes} bytes"
    try:
        msg = json.loads(text, parse_constant=_no_constant)
    except (ValueError, RecursionError) as exc:
        return f"path message is not JSON: {str(exc)[:120]}"
    if not isinstance(msg, dict):
        return "path message: expected a JSON object {path_id, frame, points | poses, speeds}"
    unknown = set(msg) - {"path_id", "frame", "points", "poses", "speeds", "schema"}
    if unknown:
        return f"path message: unknown key(s) {', '.join(sorted(map(str, unknown)))[:120]}"
    path_id = msg.get("path_id", "")
    if not isinstance(path_id, str) or len(path_id) > _ID_MAX or not path_id.isprintable():
        return f"path_id: expected a printable string of at most {_ID_MAX} characters"
    frame = msg.get("frame", "map")
    if frame != "map":
        return f"frame: paths are given in the map frame, got {str(frame)[:40]!r}"
    if ("points" in msg) == ("poses" in msg):
        return "path message: give either points [[x, y], ...] or poses [[x, y, yaw], ...]"
    rows = msg["points"] if "points" in msg else msg["poses"]
    width = 2 if "points" in msg else 3
    if not isinstance(rows, list):
        return f"{'points' if width == 2 else 'poses'}: expected a list"
    if len(rows) > cfg.max_points:
        return f"{len(rows)} points: more than paths.max_points = {cfg.max_points}"
    points: list[tuple[float, float]] = []
    for i, row in enumerate(rows):
        if not (isinstance(row, list) and len(row) == width and all(_is_number(v) for v in row)):
            return f"point {i}: expected {width} numbers, got {str(row)[:60]}"
        points.append((float(row[0]), float(row[1])))
    speeds = msg.get("speeds")
    if speeds is not None:
        if not (
            isinstance(speeds, list) and len(speeds) == len(points) and all(_is_number(v) for v in speeds)
        ):
            return "speeds: expected one number (m/s) per point"
        speeds = [float(v) for v in speeds]
    return PathRequest(path_id, points, speeds)


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number here")


def _is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def velocity_args(text: str) -> tuple[str, tuple[tuple[str, str], ...]] | str:
    """``{"v": m/s, "w": rad/s, "seq": n}``: finite numbers, seq a non-negative integer (drops out of order)."""
    try:
        msg = json.loads(text, parse_constant=_no_constant)
    except (ValueError, RecursionError):
        return 'velocity needs {"v": m/s, "w": rad/s, "seq": n} (JSON) as payload'
    if not isinstance(msg, dict) or set(msg) - {"v", "w", "seq"} or not {"v", "w", "seq"} <= set(msg):
        return 'velocity: expected exactly {"v": ..., "w": ..., "seq": ...}'
    v, w, seq = msg["v"], msg["w"], msg["seq"]
    if not all(_is_number(x) and math.isfinite(x) for x in (v, w)):
        return "velocity: v and w must be finite numbers"
    if not (isinstance(seq, int) and _is_number(seq) and 0 <= seq < 2**63):
        return "velocity: seq must be an integer >= 0"
    return "velocity", (("v", repr(float(v))), ("w", repr(float(w))), ("seq", str(seq)))


def path_limits(cfg: PathsConfig, model: RobotParams, wheel_speed_limit_radps: float) -> PathLimits:
    return PathLimits(
        v_max_mps=cfg.v_max_mps,
        a_max_mps2=cfg.a_max_mps2,
        j_max_mps3=cfg.j_max_mps3,
        a_lat_max_mps2=cfg.a_lat_max_mps2,
        wheel_speed_max_radps=wheel_speed_limit_radps,
        wheel_radius_m=model.wheel_radius_m,
        half_track_m=model.half_track_m,
        max_points=cfg.max_points,
        max_length_m=cfg.max_length_m,
    )


@dataclass(frozen=True, slots=True)
class PathPlan:
    """A planned path and where it takes over from ``before`` (the trajectory it was planned against)."""

    path_id: str
    before: Trajectory
    t_splice_s: float
    path: TimedPath
    spliced: SplicedTrajectory
    points: int


def plan_request(
    req: PathRequest,
    *,
    before: Trajectory,
    t_splice_s: float,
    limits: PathLimits,
    slip_speed_scale: float,
) -> PathPlan:
    """The path of ``req`` from ``before``'s reference at ``t_splice_s`` (PathError: refused)."""
    points = check_path(req.points, req.speeds, limits)  # plan_path drops duplicates (and their speeds) too
    start = before.sample(t_splice_s)
    path = plan_path(
        req.points,
        start=start,
        limits=limits,
        speeds=req.speeds,
        slip_speed_scale=slip_speed_scale,
        path_id=req.path_id,
    )
    return PathPlan(
        req.path_id, before, t_splice_s, path, SplicedTrajectory(before, path, t_splice_s), len(points)
    )


def command_args(text: str, t_splice_s: float) -> tuple[tuple[str, str], ...]:
    """What a path command records (and a replay plans from): the message and the splice time."""
    return (("json", text), ("t_splice_s", repr(t_splice_s)))


def slip_speed_scale(cfg: PathsConfig, v_slip_mps: float, u_skid_mps: float) -> float:
    """Slower where the wheels slip: 1 / (1 + k |slip|), the estimated slip and skid speeds."""
    slip = math.hypot(v_slip_mps, u_skid_mps)
    return 1.0 / (1.0 + cfg.slip_slowdown * slip) if math.isfinite(slip) else 1.0


class PathProgress:
    """The running path: how far along it is, and its end (events for telemetry and the log)."""

    __slots__ = ("_cfg", "_ended_at", "plan")

    def __init__(self, cfg: PathsConfig) -> None:
        self._cfg = cfg
        self.plan: PathPlan | None = None
        self._ended_at = math.nan

    def start(self, plan: PathPlan) -> list[tuple[str, dict[str, object]]]:
        events = self.abort(f"replaced by path {plan.path_id!r}") if self.plan is not None else []
        self.plan = plan
        self._ended_at = math.nan
        return events

    def abort(self, reason: str) -> list[tuple[str, dict[str, object]]]:
        plan, self.plan = self.plan, None
        if plan is None:
            return []
        return [("path_aborted", {"path_id": plan.path_id, "reason": reason})]

    def state(self, tau_s: float) -> dict[str, object] | None:
        """Progress for the state telemetry: path id, arc length done and left, time to go."""
        plan = self.plan
        if plan is None:
            return None
        t = max(0.0, tau_s - plan.t_splice_s)
        p = plan.path
        return {
            "path_id": plan.path_id,
            "done_m": p.arc_length_at(t),
            "left_m": p.remaining_m(t),
            "time_to_go_s": p.time_to_go_s(t),
            "started": tau_s >= plan.t_splice_s,
        }

    def on_tick(self, tau_s: float, x_m: float, y_m: float) -> list[tuple[str, dict[str, object]]]:
        """Called once a tick while a path runs: its end, when it comes."""
        plan = self.plan
        if plan is None or tau_s < plan.t_splice_s + plan.path.duration_s:
            return []
        end = plan.path.sample(plan.path.duration_s)
        error = math.hypot(end.x_m - x_m, end.y_m - y_m)
        if error <= self._cfg.done_tolerance_m:
            self.plan = None
            return [("path_done", {"path_id": plan.path_id, "final_error_m": error})]
        if math.isnan(self._ended_at):
            self._ended_at = tau_s
        if tau_s - self._ended_at > self._cfg.done_timeout_s:
            return self.abort(f"not within {self._cfg.done_tolerance_m:g} m of the end ({error:.3f} m)")
        return []


__all__ = [
    "PathError",
    "PathPlan",
    "PathProgress",
    "PathRequest",
    "command_args",
    "parse_path_message",
    "path_limits",
    "plan_request",
    "slip_speed_scale",
    "velocity_args",
]
