"""The Foxglove channels of ``wmr run --record``: the robot's pose, reference, estimate, path, scene and
scalars beside the replay's topics, as ``wmr foxglove`` serves them live (runtime/foxglove/messages.py,
the same mapping), so Foxglove shows a recording as it shows the robot.

They are optional topics: the replay and older readers skip them (runtime/record/reader.py reads the
topics it knows), and a recording without them (every one made before, tests/data/emulated-2s.mcap
included) replays as before. docs/replay.md lists them.

*The loop side* (``FoxgloveTap``, a tick hook and observer of the recorder) does nothing on most ticks:
at the telemetry rate (``telemetry.rate_hz``, also when telemetry is off) it reads what the runtime
holds at the end of the tick into one tuple of plain values (immutable: the tick's pose, reference,
controller status, torques, safety output, covariances), once a second the scene too, and appends it to
the recorder's queue. It never drops a driver input for that: when the queue is full, the tuple is not
queued (counted in ``skipped``), and no gap is marked (the replay's inputs are whole).

*The writer side* (``FoxgloveWriter``, in the writer thread) builds the state and odometry samples of
runtime/telemetry/schema.py from it (``samples``: what the telemetry stage publishes), maps them to
Foxglove messages, encodes them (protobuf, JSON) and writes them with their schemas, while the loop
sleeps.
"""

from __future__ import annotations

import time
from collections import deque
from typing import TYPE_CHECKING, Any

from wmr.runtime.telemetry.scene import cones, path_ahead, proximity_block, scene_sample
from wmr.runtime.telemetry.schema import odom_sample, state_sample, wrap_pi

if TYPE_CHECKING:
    from wmr.runtime.config.runtime_config import RuntimeConfig
    from wmr.runtime.foxglove.mcap_channels import McapFoxglove
    from wmr.runtime.foxglove.messages import RobotMapper
    from wmr.runtime.loop.runtime import Runtime

#: The queue item's tag (runtime/record/items.py's tags are small integers; this one stays clear of them).
FOX = 100
_mono = time.monotonic_ns


class FoxgloveTap:
    """Loop side (module doc): ``on_tick_start`` (a tick hook) keeps the runtime; ``on_tick`` (a tick
    observer) appends the samples to ``q`` (the recorder's, bounded by ``cap``) every ``every`` ticks."""

    def __init__(self, q: deque[tuple[Any, ...]], cap: int, cfg: RuntimeConfig) -> None:
        self.q = q
        self.cap = cap
        self.cfg = cfg
        self.every = cfg.telemetry.every(cfg.loop.rate_hz)
        self.skipped = 0
        self._countdown = 0
        self._runtime: Runtime | None = None
        self._next_refresh = 0.0
        self._wake_p99 = self._compute_p99 = float("nan")

    def on_tick_start(self, runtime: Runtime, now_s: float) -> None:
        self._runtime = runtime

    def on_tick(self, tick: int, now_s: float, tau_r: float, tau_l: float, state: str) -> None:
        self._countdown -= 1
        if self._countdown > 0:
            return
        self._countdown = self.every
        rt = self._runtime
        if rt is None or rt.safety is None or rt.path_sample is None:
            return
        scene = None
        if now_s >= self._next_refresh:  # once a second: the loop's percentiles, the scene
            self._next_refresh = now_s + 1.0
            self._wake_p99 = rt.stats.wake.percentile_us(99)
            self._compute_p99 = rt.stats.tick.percentile_us(99)
            scene = self._scene(rt, now_s)
        q = self.q
        if len(q) >= self.cap:
            self.skipped += 1
            return
        q.append((FOX, 0, 0, _mono(), self._values(rt, tick, now_s, tau_r, tau_l), scene))

    def _values(self, rt: Runtime, tick: int, now_s: float, tau_r: float, tau_l: float) -> tuple[Any, ...]:
        """What the samples are built from, as the tick left it: plain values and immutable tuples."""
        safety = rt.safety
        assert safety is not None and rt.path_sample is not None
        inp, out = safety.inputs, safety.output
        est = rt.estimator
        progress = rt.paths.progress
        ds = rt.drivers
        prox = None
        if ds is not None and (ds.ranges is not None or ds.obstacle is not None or ds.touch is not None):
            prox = (
                inp.ranges,
                out.clearance_m,
                inp.obstacle_detected if ds.obstacle is not None else None,
                inp.obstacle_distance_m,
                inp.touch_pressed if ds.touch is not None else None,
            )
        s = rt.stats
        return (
            tick,
            now_s,
            est.pose(),
            safety.scaler.scaled(rt.path_sample),
            rt.controller.status,
            inp.v_mps,
            inp.w_radps,
            inp.tau_r_nm,
            inp.tau_l_nm,
            tau_r,
            tau_l,
            out.state.value,
            out.reasons,
            self._wake_p99,
            self._compute_p99,
            s.overruns,
            s.missed_ticks,
            time.monotonic_ns(),
            time.time(),
            progress.state(safety.scaler.tau) if progress.plan is not None else None,
            prox,
            est.pose_covariance(),
            est.covariance_diag(),
        )

    def _scene(self, rt: Runtime, now_s: float) -> dict[str, Any] | None:
        ds = rt.drivers
        if ds is None or rt.safety is None:
            return None
        ring, det = cones(ds)
        model = self.cfg.model
        return scene_sample(
            robot=self.cfg.robot_id,
            t_s=now_s,
            half_track_m=model.half_track_m,
            wheel_radius_m=model.wheel_radius_m,
            sensors=ring,
            detector=det,
            path=path_ahead(rt.trajectory, rt.safety.scaler.tau),
        )


class FoxgloveWriter:
    """Writer side (module doc): one FOX item to its Foxglove messages in the MCAP file."""

    def __init__(self, mcap_writer: Any, robot: str) -> None:
        from wmr.runtime.foxglove.mcap_channels import McapFoxglove
        from wmr.runtime.foxglove.messages import RobotMapper

        self.out: McapFoxglove = McapFoxglove(mcap_writer)
        self.mapper: RobotMapper = RobotMapper(robot)

    def handle(self, item: tuple[Any, ...], log_time_ns: int) -> tuple[int, int]:
        """Write one item's messages; (messages, bytes) written."""
        state, odom = samples(self.mapper.robot, item[4])
        scene = item[5]
        m, out = self.mapper, self.out
        before_n, before_b = out.messages, out.bytes
        if scene is not None:
            out.write(m.scene(scene, log_time_ns), log_time_ns)
        out.write(m.state(state, log_time_ns), log_time_ns)
        out.write(m.odom(odom, log_time_ns), log_time_ns)
        return out.messages - before_n, out.bytes - before_b


def samples(robot: str, values: tuple[Any, ...]) -> tuple[dict[str, Any], dict[str, Any]]:
    """The state and odometry samples (runtime/telemetry/schema.py) of one queued ``FoxgloveTap`` tuple."""
    (
        tick, now_s, (x, y, yaw), ref, st, v, w, cmd_r, cmd_l, tau_r, tau_l, state_name, reasons,
        wake_p99, compute_p99, overruns, missed, mono, unix_s, path, prox, pose_cov, diag,
    ) = values  # fmt: skip
    yaw = wrap_pi(yaw)
    state = state_sample(
        robot=robot,
        t_s=now_s,
        tick=tick,
        x=x,
        y=y,
        yaw=yaw,
        x_d=ref.x_m,
        y_d=ref.y_m,
        phi_d=wrap_pi(ref.phi_rad),
        v_d=ref.v_mps,
        w_d=ref.w_radps,
        x_e=st.x_e,
        y_e=st.y_e,
        phi_e=st.phi_e,
        v=v,
        w=w,
        v_c=st.v_c,
        w_c=st.w_c,
        tau_cmd_r=cmd_r,
        tau_cmd_l=cmd_l,
        tau_r=tau_r,
        tau_l=tau_l,
        d_v=st.d_hat_v,
        d_w=st.d_hat_w,
        mu_v=st.mu_hat_v,
        mu_w=st.mu_hat_w,
        safety=state_name,
        reasons=reasons,
        wake_p99_us=wake_p99,
        compute_p99_us=compute_p99,
        overruns=overruns,
        missed_ticks=missed,
        mono_ns=mono,
        path=path,
        proximity=proximity_block(*prox) if prox is not None else None,
    )
    xx, xy, xa, yy, ya, aa = pose_cov
    _, _, _, gyro_var, slip_var, skid_var = diag
    odom = odom_sample(
        robot=robot,
        t_s=now_s,
        mono_ns=mono,
        unix_s=unix_s,
        x=x,
        y=y,
        yaw=yaw,
        v=v,
        w=w,
        pose_cov=((xx, xy, xa), (xy, yy, ya), (xa, ya, aa)),
        twist_var=(slip_var, skid_var, gyro_var),
    )
    return state, odom
