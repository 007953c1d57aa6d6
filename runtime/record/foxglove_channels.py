"""The Foxglove channels of ``wmr run --record``: the robot's pose, reference, estimate, path, scene and
scalars beside the replay's topics, as ``wmr foxglove`` serves them live (runtime/foxglove/messages.py,
the same mapping), so Foxglove shows a recording as it shows the robot.

They are optional topics: the replay and older readers skip them (runtime/record/reader.py reads the
topics it knows), and a recording without them (every one made before, tests/data/emulated-2s.mcap
included) replays as before. docs/replay.md lists them.

*The loop side* (``FoxgloveTap``, a tick hook and observer of the recorder) does nothing on most ticks:
at the telemetry rate (``telemetry.rate_hz``, also when telemetry is off) it takes the tick's record
(runtime/telemetry/tick_record.py: the tick's pose, reference, controller status, torques, safety
output, covariances, as plain values and immutable tuples), a copy of the one the telemetry stage
handed its sender on this tick, else one filled here, once a second the scene too, and appends it to
the recorder's queue. It never drops a driver input for that: when the queue is full, the record is
not queued (counted in ``skipped``), and no gap is marked (the replay's inputs are whole).

*The writer side* (``FoxgloveWriter``, in the writer thread) builds the state and odometry samples
from it (``tick_record.samples``: what the telemetry sender publishes), maps them to Foxglove
messages, encodes them (protobuf, JSON) and writes them with their schemas, while the loop sleeps.
"""

from __future__ import annotations

import time
from collections import deque
from typing import TYPE_CHECKING, Any

from wmr.runtime.telemetry.scene import cones, path_ahead, scene_sample
from wmr.runtime.telemetry.tick_record import fill, new_record, samples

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

    def _values(self, rt: Runtime, tick: int, now_s: float, tau_r: float, tau_l: float) -> list[Any]:
        """The tick's record: the telemetry stage's of this tick, copied, else filled here from what the
        tick left (the same layout and values: runtime/telemetry/tick_record.py)."""
        stage = rt.telemetry
        rec = stage.last_record(tick) if stage is not None else None
        if rec is not None:
            return rec.copy()
        safety = rt.safety
        assert safety is not None and rt.path_sample is not None
        inp, out = safety.inputs, safety.output
        ds = rt.drivers
        prox = None
        if ds is not None and (ds.ranges is not None or ds.obstacle is not None or ds.touch is not None):
            prox = (True, ds.obstacle is not None, ds.touch is not None)
        s = rt.stats
        rec = new_record()
        fill(
            rec,
            tick,
            now_s,
            time.monotonic_ns(),
            time.time(),
            rt.estimator.pose(),
            safety.scaler.scaled(rt.path_sample),
            rt.controller.status,
            inp.v_mps,
            inp.w_radps,
            inp.tau_r_nm,
            inp.tau_l_nm,
            tau_r,
            tau_l,
            out,
            self._wake_p99,
            self._compute_p99,
            s.overruns,
            s.missed_ticks,
            rt.paths.progress,
            safety.scaler.tau,
            prox,
            inp,
            rt.estimator,
        )
        return rec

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
        if odom is not None:
            out.write(m.odom(odom, log_time_ns), log_time_ns)
        return out.messages - before_n, out.bytes - before_b
