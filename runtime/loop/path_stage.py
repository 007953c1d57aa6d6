"""The loop's side of paths (runtime/loop/paths.py): plan in the command thread, swap in the tick.

``prepare`` runs in the thread that received ``cmd/path`` (zenoh's): it parses, checks and plans the
path against a view of the loop (its trajectory, path time, the robot's estimated position and slip),
to take over ``splice_lead_s`` ahead. ``accept`` runs between ticks: it swaps the trajectory when the
plan still fits (made against the running trajectory, its splice point not yet passed), else plans
again from the command's arguments, in the tick (a rare race, and every replay).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from wmr.control.twist_reference import TwistLimits, TwistReference
from wmr.control.types import Reference, Trajectory
from wmr.runtime.config.runtime_config import RuntimeConfig
from wmr.runtime.log import Log
from wmr.runtime.loop.paths import (
    PathError,
    PathPlan,
    PathProgress,
    PathRequest,
    command_args,
    parse_path_message,
    path_limits,
    plan_request,
    slip_speed_scale,
)

#: (trajectory, path time tau, estimated x, y, slip speed, skid speed, estimated yaw, the loop's time at
#: the current tick's start): what planning paths and taking velocity commands need of the loop.
LoopView = tuple[Trajectory, float, float, float, float, float, float, float]
Events = list[tuple[str, dict[str, object]]]
_DRIVING = (
    "velocity commands are driving the robot: a path is taken once the twist is at rest (the dead-man "
    "time, or a stop)"
)


class PathStage:
    def __init__(self, cfg: RuntimeConfig, log: Log) -> None:
        self.cfg = cfg.paths
        self.limits = path_limits(cfg.paths, cfg.model, cfg.safety.wheel_speed_limit_radps)
        self.progress = PathProgress(cfg.paths)
        self.view: Callable[[], LoopView] | None = None  # set by the runtime once it runs
        p = cfg.paths
        self.twist_limits = TwistLimits(
            p.v_max_mps, p.w_max_radps, p.a_max_mps2, p.alpha_max_radps2, p.deadman_s
        )
        self.twist: TwistReference | None = None  # while velocity commands drive the reference
        self._seq = -1
        self.velocity_dropped = 0  # out-of-order velocity commands
        self._log = log

    # ------------------------------------------------------------------ the command thread

    def prepare(self, text: str) -> tuple[tuple[tuple[str, str], ...], PathPlan] | str:
        """(args, plan) for the command box, or why the path is refused (nothing applied)."""
        view = self.view
        if view is None:
            return "the loop is not running yet: send the path again"
        req = parse_path_message(text, self.cfg)
        if isinstance(req, str):
            return req
        trajectory, tau, x, y, v_slip, u_skid = view()[:6]
        if self._driving(trajectory):
            return _DRIVING
        far = self._too_far(req.points[0], x, y)
        if far:
            return far
        t_splice = tau + self.cfg.splice_lead_s
        plan = self._plan(req, trajectory, t_splice, v_slip, u_skid)
        return plan if isinstance(plan, str) else (command_args(text, t_splice), plan)

    # ------------------------------------------------------------------ the loop, between ticks

    def accept(
        self, args: tuple[tuple[str, str], ...], payload: object, view: LoopView
    ) -> tuple[bool, list[str], Trajectory | None, Events]:
        """(accepted, reasons, the trajectory to run, events) for a path command taken by the loop."""
        trajectory, tau, x, y, v_slip, u_skid = view[:6]
        if self._driving(trajectory):
            return False, [_DRIVING], None, []
        given = dict(args)
        try:
            t_splice = float(given["t_splice_s"])
            text = given["json"]
        except (KeyError, ValueError):
            return False, ["path: the command lacks its message or splice time"], None, []
        if not tau < t_splice:
            return False, ["path arrived after its splice point: send it again"], None, []
        plan = payload if isinstance(payload, PathPlan) else None
        if plan is None or plan.before is not trajectory or plan.t_splice_s != t_splice:
            req = parse_path_message(text, self.cfg)
            if isinstance(req, str):
                return False, [req], None, []
            far = self._too_far(req.points[0], x, y)
            if far:
                return False, [far], None, []
            # In the tick: only for a replay, or a plan made against a trajectory since replaced.
            replanned = self._plan(req, trajectory, t_splice, v_slip, u_skid)
            if isinstance(replanned, str):
                return False, [replanned], None, []
            plan = replanned
        events = self.progress.start(plan)
        self.twist = None
        p = plan.path
        events.append(
            (
                "path_started",
                {
                    "path_id": plan.path_id,
                    "length_m": p.length_m,
                    "duration_s": p.duration_s,
                    "points": plan.points,
                },
            )
        )
        reason = (
            f"path {plan.path_id!r}: {plan.points} points, {p.length_m:.2f} m, {p.duration_s:.1f} s, "
            f"from {t_splice - tau:.2f} s ahead"
        )
        return True, [reason], plan.spliced, events

    def _plan(
        self, req: PathRequest, trajectory: Trajectory, t_splice: float, v_slip: float, u_skid: float
    ) -> PathPlan | str:
        try:
            return plan_request(
                req,
                before=trajectory,
                t_splice_s=t_splice,
                limits=self.limits,
                slip_speed_scale=slip_speed_scale(self.cfg, v_slip, u_skid),
            )
        except (PathError, ValueError) as exc:
            return str(exc)

    def _too_far(self, first: tuple[float, float], x: float, y: float) -> str:
        distance = math.hypot(first[0] - x, first[1] - y)
        if distance <= self.cfg.max_start_distance_m:
            return ""
        return (
            f"the path starts {distance:.2f} m from the robot: more than "
            f"paths.max_start_distance_m = {self.cfg.max_start_distance_m:g} m"
        )

    # ------------------------------------------------------------------ velocity commands

    def _driving(self, trajectory: Trajectory) -> bool:
        twist = self.twist
        return twist is not None and trajectory is twist and not twist.at_rest

    def velocity(
        self, args: tuple[tuple[str, str], ...], view: LoopView
    ) -> tuple[bool, list[str], Trajectory | None, Events]:
        """A velocity command taken by the loop: the reference follows the commanded twist from here.

        The first one (or the first after a stop ended the twist) takes over at the robot's estimated
        pose, with the running reference's speeds: a twist has no path of its own to return to, and
        integrated from the old reference it would carry that reference's tracking error along, an
        offset the robot chases sideways and backwards (to its stop too). Out-of-order commands (a
        sequence number not above the last one) are dropped and counted."""
        trajectory, tau, x, y, yaw, now = view[0], view[1], view[2], view[3], view[6], view[7]
        given = dict(args)
        v, w, seq = float(given["v"]), float(given["w"]), int(given["seq"])
        if seq <= self._seq:
            self.velocity_dropped += 1
            return False, [f"velocity seq {seq} is not after {self._seq}: out of order, dropped"], None, []
        self._seq = seq
        twist, new, events = self.twist, None, []
        if twist is None or trajectory is not twist or twist.ended:
            r = trajectory.sample(tau)
            start = Reference(x, y, yaw, r.v_mps, r.w_radps, 0.0, 0.0)
            twist = self.twist = TwistReference(start, tau, self.twist_limits, now)
            new = twist
            events = self.progress.abort("replaced by velocity commands")
        kept_v, kept_w = twist.command(v, w, now)
        return True, [f"velocity v={kept_v:g} m/s w={kept_w:g} rad/s (seq {seq})"], new, events
