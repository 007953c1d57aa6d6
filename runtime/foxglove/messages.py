"""Telemetry payloads -> Foxglove messages: one mapping for ``wmr foxglove`` (live) and both recorders.

Per robot ``R`` (docs/foxglove.md has the table; ``map`` is the world frame, ``base_link`` the body at P,
``R/base_link`` when several robots share one view: ``FleetMapper(fleet=True)``):

| topic | schema (protobuf unless said) | from |
|---|---|---|
| ``/R/tf`` | foxglove.FrameTransform map -> base_link | every state sample (the estimated pose) |
| ``/R/pose`` | foxglove.PoseInFrame (map) | every state sample: the estimated pose |
| ``/R/reference`` | foxglove.PoseInFrame (map) | every state sample: the reference |
| ``/R/estimate`` | foxglove.Odometry (map, base_link) | every odometry sample: the pose and twist with covariances |
| ``/R/path`` | foxglove.PosesInFrame (map) | every scene (about 1 Hz): the reference path ahead |
| ``/R/trail`` | foxglove.PosesInFrame (map) | once a second: the driven trail (the last poses, 2 cm apart) |
| ``/R/scene`` | foxglove.SceneUpdate | 10 Hz: the body (coloured by safety state), the ultrasonic cones |
|  |  | cut at their echo, the detector's cone, the echoes as obstacles |
| ``/R/scalars`` | JSON (wmr.foxglove.Scalars) | every state sample: runtime/foxglove/scalars.py |
| ``/R/log`` | foxglove.Log | every event |

``RobotMapper`` keeps what a message needs from earlier ones (the scene's geometry, the trail, the
rates' clocks); its methods take a payload as a dict (as received: non-finite numbers may be null) and
the log time in ns, and return ``(ChannelSpec, bytes)`` pairs. Nothing here does I/O.
"""

from __future__ import annotations

import json
import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any

import foxglove.messages as fm
from wmr.runtime.foxglove.scalars import SCALARS_SCHEMA, SCALARS_SCHEMA_NAME, scalars

WORLD_FRAME = "map"
BODY_FRAME = "base_link"
SCENE_EVERY_S = 0.1
TRAIL_EVERY_S = 1.0
TRAIL_STEP_M = 0.02
TRAIL_POINTS = 500
_CONE_SEGMENTS = 4

_STATE_COLOURS = {
    "RUN": (0.2, 0.75, 0.3),
    "SLOW": (0.95, 0.8, 0.1),
    "STOP": (1.0, 0.5, 0.0),
    "ESTOP": (0.9, 0.1, 0.1),
    "FAULT": (0.6, 0.0, 0.6),
}
_LOG_LEVELS = {
    "debug": fm.LogLevel.Debug,
    "info": fm.LogLevel.Info,
    "warn": fm.LogLevel.Warning,
    "error": fm.LogLevel.Error,
}


@dataclass(frozen=True, slots=True)
class ChannelSpec:
    """A channel as MCAP and Foxglove's WebSocket protocol declare it."""

    topic: str
    schema_name: str
    schema_encoding: str  # protobuf, jsonschema
    schema_data: bytes  # a FileDescriptorSet, or the JSON Schema's text
    message_encoding: str  # protobuf, json


Out = tuple[ChannelSpec, bytes]


@cache
def _schema(kind: str) -> tuple[str, str, bytes, str]:
    if kind == "scalars":
        return SCALARS_SCHEMA_NAME, "jsonschema", json.dumps(SCALARS_SCHEMA).encode(), "json"
    s = getattr(fm, kind).get_schema()
    return s.name, s.encoding, bytes(s.data), "protobuf"


_KINDS = {
    "tf": "FrameTransform",
    "pose": "PoseInFrame",
    "reference": "PoseInFrame",
    "estimate": "Odometry",
    "path": "PosesInFrame",
    "trail": "PosesInFrame",
    "scene": "SceneUpdate",
    "scalars": "scalars",
    "log": "Log",
}
TOPICS = tuple(_KINDS)  # the per-robot topics: /<robot>/<name>


def channel_spec(robot: str, name: str) -> ChannelSpec:
    """The channel of ``/<robot>/<name>`` (``name`` one of ``TOPICS``)."""
    schema_name, schema_encoding, data, message_encoding = _schema(_KINDS[name])
    return ChannelSpec(f"/{robot}/{name}", schema_name, schema_encoding, data, message_encoding)


def _f(v: Any, default: float = math.nan) -> float:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else default


def _stamp(ns: int) -> fm.Timestamp:
    return fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def _pose(x: float, y: float, yaw: float, z: float = 0.0) -> fm.Pose:
    return fm.Pose(
        position=fm.Vector3(x=x, y=y, z=z),
        orientation=fm.Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw)),
    )


def _colour(rgb: tuple[float, float, float], a: float) -> fm.Color:
    return fm.Color(r=rgb[0], g=rgb[1], b=rgb[2], a=a)


def _cone(g: Mapping[str, Any], reach: float, colour: fm.Color) -> fm.TriangleListPrimitive:
    """A sensor's field of view as a flat fan from its position out to ``reach`` (base_link)."""
    x0, y0, yaw = _f(g.get("x_m"), 0.0), _f(g.get("y_m"), 0.0), _f(g.get("yaw_rad"), 0.0)
    half = 0.5 * _f(g.get("fov_rad"), 0.5)
    pts: list[fm.Point3] = []
    apex = fm.Point3(x=x0, y=y0, z=0.05)
    for k in range(_CONE_SEGMENTS):
        a0 = yaw - half + 2.0 * half * k / _CONE_SEGMENTS
        a1 = yaw - half + 2.0 * half * (k + 1) / _CONE_SEGMENTS
        pts.append(apex)
        pts.append(fm.Point3(x=x0 + reach * math.cos(a0), y=y0 + reach * math.sin(a0), z=0.05))
        pts.append(fm.Point3(x=x0 + reach * math.cos(a1), y=y0 + reach * math.sin(a1), z=0.05))
    return fm.TriangleListPrimitive(pose=_pose(0.0, 0.0, 0.0), points=pts, color=colour)


class RobotMapper:
    """One robot's telemetry into Foxglove messages (module doc)."""

    def __init__(self, robot: str, body_frame: str = BODY_FRAME) -> None:
        self.robot = robot
        self.body_frame = body_frame  # base_link; <robot>/base_link when several robots share a view
        self.specs = {name: channel_spec(robot, name) for name in TOPICS}
        self.geometry: Mapping[str, Any] | None = None  # the last scene message
        self.trail: deque[tuple[float, float, float]] = deque(maxlen=TRAIL_POINTS)
        self._next_scene_s = -math.inf
        self._next_trail_s = -math.inf

    def _out(self, name: str, msg: Any) -> Out:
        return self.specs[name], msg.encode()

    # ------------------------------------------------------------------ per payload kind

    def state(self, p: Mapping[str, Any], stamp_ns: int) -> list[Out]:
        """A wmr.telemetry.state/1 sample: tf, pose, reference, scalars; the scene and trail at their rates."""
        ts = _stamp(stamp_ns)
        pose = p.get("pose") or {}
        ref = p.get("ref") or {}
        x, y, yaw = _f(pose.get("x_m")), _f(pose.get("y_m")), _f(pose.get("yaw_rad"))
        rx, ry, rphi = _f(ref.get("x_m")), _f(ref.get("y_m")), _f(ref.get("phi_rad"))
        q = fm.Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))
        out = [
            self._out(
                "tf",
                fm.FrameTransform(
                    timestamp=ts,
                    parent_frame_id=WORLD_FRAME,
                    child_frame_id=self.body_frame,
                    translation=fm.Vector3(x=x, y=y, z=0.0),
                    rotation=q,
                ),
            ),
            self._out("pose", fm.PoseInFrame(timestamp=ts, frame_id=WORLD_FRAME, pose=_pose(x, y, yaw))),
            self._out(
                "reference", fm.PoseInFrame(timestamp=ts, frame_id=WORLD_FRAME, pose=_pose(rx, ry, rphi))
            ),
            (self.specs["scalars"], json.dumps(scalars(p), separators=(",", ":"), allow_nan=False).encode()),
        ]
        t = _f(p.get("t_s"), 0.0)
        if math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw):
            last = self.trail[-1] if self.trail else None
            if last is None or math.hypot(x - last[0], y - last[1]) >= TRAIL_STEP_M:
                self.trail.append((x, y, yaw))
        if t >= self._next_trail_s and self.trail:
            self._next_trail_s = t + TRAIL_EVERY_S
            poses = [_pose(a, b, c) for a, b, c in self.trail]
            out.append(self._out("trail", fm.PosesInFrame(timestamp=ts, frame_id=WORLD_FRAME, poses=poses)))
        if t >= self._next_scene_s:
            self._next_scene_s = t + SCENE_EVERY_S
            out.append(self._out("scene", self.scene_update(p, ts)))
        return out

    def odom(self, p: Mapping[str, Any], stamp_ns: int) -> list[Out]:
        """A wmr.telemetry.odom/1 sample: the estimate with its covariances (foxglove.Odometry)."""
        pose = p.get("pose") or {}
        twist = p.get("twist") or {}
        pos, ori = pose.get("position") or {}, pose.get("orientation") or {}
        lin, ang = twist.get("linear") or {}, twist.get("angular") or {}

        def cov(v: Any) -> list[float]:
            return [_f(c) for c in v] if isinstance(v, list) and len(v) == 36 else [math.nan] * 36

        msg = fm.Odometry(
            timestamp=_stamp(stamp_ns),
            frame_id=str(p.get("frame_id") or WORLD_FRAME),
            body_frame_id=self.body_frame,  # the payload's child_frame_id is base_link
            pose=fm.Pose(
                position=fm.Vector3(x=_f(pos.get("x")), y=_f(pos.get("y")), z=_f(pos.get("z"), 0.0)),
                orientation=fm.Quaternion(
                    x=_f(ori.get("x"), 0.0), y=_f(ori.get("y"), 0.0), z=_f(ori.get("z")), w=_f(ori.get("w"))
                ),
            ),
            linear_velocity=fm.Vector3(x=_f(lin.get("x")), y=_f(lin.get("y"), 0.0), z=_f(lin.get("z"), 0.0)),
            angular_velocity=fm.Vector3(x=_f(ang.get("x"), 0.0), y=_f(ang.get("y"), 0.0), z=_f(ang.get("z"))),
            pose_covariance=cov(pose.get("covariance")),
            velocity_covariance=cov(twist.get("covariance")),
        )
        return [self._out("estimate", msg)]

    def scene(self, p: Mapping[str, Any], stamp_ns: int) -> list[Out]:
        """A wmr.telemetry.scene/1 message: kept for the scene updates; the path ahead (PosesInFrame)."""
        self.geometry = p
        ahead = p.get("path_ahead") or {}
        poses = [
            _pose(_f(q.get("x_m")), _f(q.get("y_m")), _f(q.get("yaw_rad"), 0.0))
            for q in ahead.get("poses", ())
            if isinstance(q, Mapping)
        ]
        frame = str(p.get("frame_id") or WORLD_FRAME)
        return [self._out("path", fm.PosesInFrame(timestamp=_stamp(stamp_ns), frame_id=frame, poses=poses))]

    def event(self, p: Mapping[str, Any], stamp_ns: int) -> list[Out]:
        """A wmr.telemetry.event/1 event as a foxglove.Log line."""
        fields = p.get("fields")
        text = str(p.get("event", "?")) + (f" {json.dumps(fields, sort_keys=True)}" if fields else "")
        level = _LOG_LEVELS.get(str(p.get("level", "")), fm.LogLevel.Unknown)
        return [
            self._out("log", fm.Log(timestamp=_stamp(stamp_ns), level=level, message=text, name=self.robot))
        ]

    # ------------------------------------------------------------------ the scene

    def scene_update(self, p: Mapping[str, Any], ts: fm.Timestamp) -> fm.SceneUpdate:
        """The robot's body, its cones and echoes, in base_link (frame-locked: they follow /R/tf)."""
        geo = self.geometry or {}
        body = geo.get("body") or {}
        radius = _f(body.get("radius_m"), 0.35)
        half_track = _f(body.get("half_track_m"), 0.25)
        wheel_r = _f(body.get("wheel_radius_m"), 0.1)
        state = str((p.get("safety") or {}).get("state", ""))
        rgb = _STATE_COLOURS.get(state, (0.5, 0.5, 0.5))
        grey = (0.6, 0.6, 0.6)

        def entity(name: str, **prims: Any) -> fm.SceneEntity:
            return fm.SceneEntity(
                timestamp=ts, frame_id=self.body_frame, id=f"{self.robot}/{name}", frame_locked=True, **prims
            )

        wheels = [
            fm.CubePrimitive(
                pose=_pose(0.0, side * half_track, 0.0, wheel_r),
                size=fm.Vector3(x=2.0 * wheel_r, y=0.04, z=2.0 * wheel_r),
                color=_colour((0.15, 0.15, 0.15), 1.0),
            )
            for side in (1.0, -1.0)
        ]
        entities = [
            entity(
                "body",
                cylinders=[
                    fm.CylinderPrimitive(
                        pose=_pose(0.0, 0.0, 0.0, 0.1),
                        size=fm.Vector3(x=2.0 * radius, y=2.0 * radius, z=0.2),
                        bottom_scale=1.0,
                        top_scale=1.0,
                        color=_colour(rgb, 0.6),
                    )
                ],
                cubes=wheels,
                arrows=[
                    fm.ArrowPrimitive(
                        pose=_pose(0.0, 0.0, 0.0, 0.22),
                        shaft_length=0.8 * radius,
                        shaft_diameter=0.03,
                        head_length=0.1,
                        head_diameter=0.08,
                        color=_colour((1.0, 1.0, 1.0), 0.9),
                    )
                ],
                texts=[
                    fm.TextPrimitive(
                        pose=_pose(0.0, 0.0, 0.0, 0.5),
                        billboard=True,
                        font_size=14.0,
                        scale_invariant=True,
                        color=_colour(rgb, 1.0),
                        text=f"{self.robot} {state}",
                    )
                ],
            )
        ]
        prox = p.get("proximity") or {}
        ranges = prox.get("ranges_m") or []
        sensors: Sequence[Any] = geo.get("sensors") or []
        cones, echoes = [], []
        for i, g in enumerate(sensors):
            if not isinstance(g, Mapping):
                continue
            r = _f(ranges[i]) if i < len(ranges) else -1.0
            echo = r >= 0.0 and math.isfinite(r)
            reach = r if echo else _f(g.get("max_range_m"), 3.0)
            cones.append(_cone(g, reach, _colour((1.0, 0.55, 0.0) if echo else grey, 0.35 if echo else 0.1)))
            if echo:
                yaw = _f(g.get("yaw_rad"), 0.0)
                echoes.append(
                    fm.SpherePrimitive(
                        pose=_pose(
                            _f(g.get("x_m"), 0.0) + r * math.cos(yaw),
                            _f(g.get("y_m"), 0.0) + r * math.sin(yaw),
                            0.0,
                            0.1,
                        ),
                        size=fm.Vector3(x=0.12, y=0.12, z=0.12),
                        color=_colour((0.9, 0.1, 0.1), 0.9),
                    )
                )
        det = geo.get("detector")
        if isinstance(det, Mapping):
            seen = prox.get("obstacle") is True
            d = _f(prox.get("obstacle_m"), -1.0)
            reach = d if seen and d >= 0.0 else _f(det.get("max_range_m"), 1.0)
            cones.append(
                _cone(det, reach, _colour((0.9, 0.1, 0.1) if seen else (0.3, 0.5, 1.0), 0.3 if seen else 0.1))
            )
        entities.append(entity("ultrasonic", triangles=cones))
        entities.append(entity("obstacles", spheres=echoes))
        return fm.SceneUpdate(entities=entities)


class FleetMapper:
    """Every robot's mapper, by the payload's robot (or the key's). ``fleet``: several robots may share
    one view, so each robot's body frame is ``<robot>/base_link`` (one tf tree, a child per robot);
    else it is ``base_link`` (REP-105)."""

    def __init__(self, fleet: bool = False) -> None:
        self.robots: dict[str, RobotMapper] = {}
        self.fleet = fleet

    def robot(self, robot: str) -> RobotMapper:
        m = self.robots.get(robot)
        if m is None:
            m = self.robots[robot] = RobotMapper(robot, f"{robot}/{BODY_FRAME}" if self.fleet else BODY_FRAME)
        return m

    def map(self, kind: str, robot: str, payload: Mapping[str, Any], stamp_ns: int) -> list[Out]:
        """``kind``: state, odom, scene or events (the key's kind); anything else maps to nothing."""
        m = self.robot(robot)
        if kind == "state":
            return m.state(payload, stamp_ns)
        if kind == "odom":
            return m.odom(payload, stamp_ns)
        if kind == "scene":
            return m.scene(payload, stamp_ns)
        if kind == "events":
            return m.event(payload, stamp_ns)
        return []
