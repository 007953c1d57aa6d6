"""The loop process: drivers, estimator, controller and limits, run tick by tick at a fixed rate.

The tick pipeline (DESIGN.md), single-threaded, nothing blocking:
read -> estimate -> reference -> control -> safety gate -> write -> publish.
dt is measured from the monotonic clock, checked, clamped to [period / f, period * f] and passed in.
Start-up: open the zenoh node (when configured; one that cannot open stops start-up when required),
open every driver, wait (ticking, zero torque) until the drives report and a first position fix has
arrived, initialise the estimator at it, activate the drives, then READY=1.
Shutdown (SIGTERM/SIGINT, --duration, a fault, an exception from any stage): zero torque, drives
disabled, drivers closed, every step attempted whatever another raised (runtime/loop/shutdown.py).
"""

from __future__ import annotations

import gc
import math
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING, TextIO

from wmr.control.body_motion import BodyMotionObserver
from wmr.control.estimator import PoseEstimator
from wmr.control.metrics import RunningMetrics, TrackingMetrics
from wmr.control.model import body_rates
from wmr.control.types import Measurement, Reference
from wmr.drivers.errors import DriverError, DriverFault
from wmr.drivers.interfaces import DriverSet, SimulatedPlant
from wmr.runtime.config.runtime_config import RuntimeConfig

if TYPE_CHECKING:
    from wmr.drivers.devices import Devices
    from wmr.runtime.loop.telemetry_stage import TelemetryStage
from wmr.runtime.config.controller import build_controller, check_observer_rate
from wmr.runtime.log import end_status, show_status
from wmr.runtime.loop.path_stage import LoopView, PathStage
from wmr.runtime.loop.ports import Ports
from wmr.runtime.loop.realtime import apply_realtime, freeze_heap, restore_gc
from wmr.runtime.loop.safety_stage import SafetyStage
from wmr.runtime.loop.scheduler import FixedRateScheduler
from wmr.runtime.loop.sdnotify import SdNotifier
from wmr.runtime.loop.shutdown import Steps, stop_drivers
from wmr.runtime.loop.steady_state import SteadyError, SteadyState
from wmr.runtime.loop.timing import STAGES, LoopStats, OverrunLog
from wmr.runtime.safety import SafetyState, Transition


class StartupError(RuntimeError):
    """The robot could not be brought up (a driver failed to open, no position fix in time)."""


@dataclass(slots=True)
class RunSummary:
    ticks: int
    duration_s: float
    stats: LoopStats
    metrics: TrackingMetrics | None
    estimation_rms_m: float | None
    reason: str
    realtime: list[tuple[str, str, str]]
    invalid_commands: int
    limited_ticks: int
    safety: dict[str, object] | None = None
    steady: SteadyState | None = None  # the tracking error over the run's last half (steady_state.py)


class Runtime:
    """One robot's loop process. ``run()`` blocks until stopped; ``request_stop()`` is signal-safe."""

    def __init__(self, cfg: RuntimeConfig, ports: Ports, *, record_metrics: bool = True) -> None:
        self.cfg = cfg
        self.ports = ports
        self.notifier = ports.notifier if ports.notifier is not None else SdNotifier.from_env()
        self.status_stream = ports.status_stream
        self.log = ports.log
        self.clock = ports.clock
        self.sleep_until = ports.sleep_until
        self.record_metrics = record_metrics
        self.stats = LoopStats()
        self.devices: Devices | None = None
        self.plant: SimulatedPlant | None = None  # the simulated robot behind fake/emulated devices
        self.commands = ports.commands
        self.safety: SafetyStage | None = None
        self.telemetry: TelemetryStage | None = None
        self.motion_start_s = 0.0
        self.drivers: DriverSet | None = None
        self.estimator = PoseEstimator(cfg.estimator)
        self.body_motion = BodyMotionObserver()
        self.controller = build_controller(cfg.controller, cfg.model)
        self.controller_config = cfg.controller
        self._last_zeta = (0.0, 0.0)
        self.trajectory = cfg.trajectory
        self.paths = PathStage(cfg, self.log)  # paths from a planner or an operator (cmd/path)
        self.path_sample: Reference | None = None  # the trajectory at this tick's path time (traces)
        self.stop_reason = ""
        self._stop = False
        self.metrics = RunningMetrics()
        self.steady = SteadyError()
        self._est_err2 = 0.0
        self._est_n = 0
        self.invalid_commands = 0
        self.limited_ticks = 0
        self.hooks = ports.tick_hooks  # start of tick: fault injection, scripted events
        self.tick_observers = ports.tick_observers  # end of tick: recording, replay

    # ------------------------------------------------------------------ lifecycle

    def request_stop(self, reason: str = "stop requested") -> None:
        if not self._stop:
            self.stop_reason = reason
        self._stop = True

    def _open_telemetry(self) -> None:
        """The zenoh node, before any device is touched: a required node that cannot open stops start-up."""
        from wmr.runtime.loop.telemetry_stage import TelemetryStage
        from wmr.runtime.telemetry.publisher import TelemetryError

        self.telemetry = TelemetryStage(self.cfg, self.commands, self.stats, log_to=self.log)
        try:
            self.telemetry.open()
        except TelemetryError as exc:
            self.telemetry = None
            raise StartupError(
                f"{exc} (telemetry.required: this robot does not start without its operators' commands)"
            ) from None
        if self.telemetry.node is None:  # not required, and it could not open: the robot runs on without
            self.telemetry = None

    def _open(self) -> None:
        try:
            self.devices = self.ports.devices()
            self.drivers = self.devices.drivers
            self.plant = self.devices.plant
            for d in self.drivers.all():
                d.open()
        except DriverError as exc:
            raise StartupError(f"driver start-up failed: {exc}") from exc

    def _refuse_startup_commands(self) -> None:
        """Commands that arrived while start-up waited are not applied late (a stale start); an e-stop is."""
        items, estop = self.commands.take()
        for c in items:
            if c.name == "estop":
                self.commands.answer(c.token, True, "e-stop (latched on the first tick)")
            else:  # logged as the safety stage logs the loop's answers (the sender's side does not)
                self.commands.answer(c.token, False, why := "arrived during start-up: send it again")
                self.log("warn", "command", name=c.name, source=c.source, accepted=False, reason=why)
        if estop:
            self.commands.put("estop", source="start-up")

    def _shutdown(self, now_s: float, steps: Steps | None = None) -> None:
        """Commanded stop: zero torque, drives disabled, everything closed; no step skipped (shutdown.py)."""
        own = steps if steps is not None else Steps(self.log)
        if self.drivers is not None:
            stop_drivers(own, self.drivers, now_s)
        if self.devices is not None:
            own.attempt("emulators_stop_failed", "emulators", self.devices.stop)
        if steps is None:
            own.done()

    def _finish(self, now_s: float) -> None:
        """Whatever ended the run (a fault, a bug, a signal): torque off, drives disabled, devices closed."""
        steps = Steps(self.log)
        steps.attempt("notify_failed", "sd_notify", self.notifier.stopping)
        self._shutdown(now_s, steps)
        if self.telemetry is not None:
            steps.attempt("telemetry_close_failed", "telemetry", self.telemetry.close)
        if self.cfg.loop.realtime.gc_freeze:
            steps.attempt("gc_restore_failed", "gc", restore_gc)
        steps.done()

    def _await_startup(self, sched: FixedRateScheduler, t0_ns: int) -> float:
        """Tick with zero torque until the drives report and (if configured) a position fix arrived."""
        ds = self.drivers
        assert ds is not None
        timeout_s = self.cfg.loop.startup_timeout_s
        while not self._stop:
            sched.wait()
            now_s = (self.clock() - t0_ns) / 1e9
            for d in ds.all():
                d.poll(now_s)
            ds.drives.command(0.0, 0.0)
            ds.drives.write(now_s)
            wheels = ds.drives.latest()
            fix = ds.position.take_fix() if ds.position is not None else None
            if wheels is not None and (ds.position is None or fix is not None):
                if fix is not None:
                    self.estimator.update_fix(
                        fix.t_s, fix.x_m, fix.y_m, fix.yaw_rad
                    )  # initialises at the fix
                else:
                    self.estimator.reset(0.0, 0.0, 0.0, now_s)
                return now_s
            if now_s > timeout_s:
                what = "wheel drive feedback" if wheels is None else "position fix"
                raise StartupError(f"no {what} within loop.startup_timeout_s = {timeout_s:g} s")
        return (self.clock() - t0_ns) / 1e9

    def _enable(self, ds: DriverSet, start_s: float) -> list[tuple[str, str, str]]:
        """Drives enabled, the supervisor and telemetry wired, real-time settings applied: ready to loop."""
        cfg = self.cfg
        for d in ds.all():
            d.activate()
        self.controller.reset(0.0, 0.0)
        self.safety = SafetyStage(
            cfg.safety,
            ds,
            self.controller,
            self.commands,
            cfg.model.wheel_radius_m,
            cfg.model.half_track_m,
            log_to=self.log,
        )
        self.safety.trajectory = self.trajectory
        self.safety.on_change = self._apply_change
        self.safety.transition_listeners.append(self._on_transition)
        self.paths.view = self._path_view
        if self.telemetry is not None:
            self.telemetry.attach(ds, self.safety.status, self.paths, self.estimator, self.safety.inputs)
            self.safety.transition_listeners.append(self.telemetry.on_transition)
        self._refuse_startup_commands()
        self.motion_start_s = start_s
        # Last, just before the loop: threads started so far (drivers, emulators, zenoh) keep the default
        # policy; only the loop thread runs SCHED_FIFO on its CPU.
        rt_results = apply_realtime(cfg.loop.realtime)
        for setting, outcome, detail in rt_results:
            level = "info" if outcome == "applied" else "warn"
            self.log(level, "realtime", setting=setting, outcome=outcome, detail=detail)
        if cfg.loop.realtime.gc_freeze:  # what start-up added since run() froze the heap: no collection here
            freeze_heap(collect=False)
        return rt_results

    # ------------------------------------------------------------------ the loop

    def run(self, duration_s: float | None = None) -> RunSummary:
        cfg = self.cfg
        period_ns = round(1e9 / cfg.loop.rate_hz)
        period_s = period_ns / 1e9
        sched = FixedRateScheduler(period_ns, clock=self.clock, sleep_until=self.sleep_until)
        rt_results: list[tuple[str, str, str]] = []
        now_s = 0.0
        t0_ns: int | None = None
        try:
            if cfg.telemetry.enabled:  # first: a port taken by another runtime must cost no device a reset
                self._open_telemetry()
            self._open()
            ds = self.drivers
            assert ds is not None
            if cfg.loop.realtime.gc_freeze:  # the full collection (tens of ms) before the first deadline
                freeze_heap()
            t0_ns = sched.start()
            self.notifier.status("starting: waiting for drives and a position fix")
            start_s = self._await_startup(sched, t0_ns)
            if not self._stop:  # a signal during start-up: the drives are never enabled
                rt_results = self._enable(ds, start_s)
                now_s = self._loop(sched, t0_ns, start_s, period_s, duration_s)
        except DriverError as exc:
            self.stop_reason = f"driver fault: {exc}"
            self.log("error", "driver_fault", error=str(exc))
            raise
        except Exception as exc:  # a bug in a stage (controller, hook, telemetry, ...): shut down, then raise
            self.stop_reason = self.stop_reason or f"internal error: {exc!r}"
            raise
        finally:
            # Whatever happened (a fault, a bug, a signal): torque off, drives disabled, devices closed.
            if t0_ns is not None:  # now, not the last completed tick's time (a tick may have raised)
                now_s = max(now_s, (self.clock() - t0_ns) / 1e9)
            self._finish(now_s)
            if self.status_stream is not None:  # the status line ends here: what follows has its own lines
                end_status(self.status_stream)
        return self._summary(rt_results)

    def _loop(
        self, sched: FixedRateScheduler, t0_ns: int, start_s: float, period_s: float, duration_s: float | None
    ) -> float:
        cfg = self.cfg
        ds = self.drivers
        assert ds is not None
        drives, position, imu = ds.drives, ds.position, ds.imu
        polled = ds.all()
        est = self.estimator
        ctl = self.controller
        safety = self.safety
        assert safety is not None
        safety.autostart = cfg.loop.autostart
        stats = self.stats
        st_hist = [stats.stages[name] for name in STAGES]
        metrics = self.metrics
        model = cfg.model
        clamp_lo, clamp_hi = period_s / cfg.loop.dt_clamp_factor, period_s * cfg.loop.dt_clamp_factor
        overrun_log = OverrunLog(cfg.loop.overrun_warn_interval_s, self.log)
        status_every = cfg.loop.status_interval_s
        next_status = 0.0
        sd_status_every = cfg.systemd.status_interval_s
        next_sd_status = 0.0
        notifier = self.notifier
        watchdog_on = cfg.systemd.watchdog and notifier.watchdog_interval_s is not None
        gc_every = cfg.loop.realtime.gc_collect_interval_s
        next_gc = gc_every
        gc_frozen = cfg.loop.realtime.gc_freeze
        plant = self.plant
        # With emulated devices the emulators advance the plant themselves; the loop only reads it.
        world_fed_by_loop = plant if plant is not None and plant.fed_by_loop else None
        clock = self.clock
        ready_sent = False
        prev_ns = clock()
        now_s = (prev_ns - t0_ns) / 1e9
        # Counted from here, after the drives were enabled (seconds on a slow machine), not from start_s.
        end_s = now_s + duration_s if duration_s is not None else math.inf
        period_ns = sched.period_ns
        hooks = self.hooks
        streak_of = self.ports.overrun_streak
        progress = self.paths.progress
        tick_observers = self.tick_observers
        telemetry = self.telemetry
        use_imu_yaw = cfg.estimator.use_imu_yaw
        last_imu_yaw_t = -math.inf
        last_gyro_t = -math.inf
        body = self.body_motion
        imu_fresh_s = 0.05  # an accelerometer sample older than this is not integrated
        while not self._stop:
            deadline, wake_ns, skipped = sched.wait()
            # The scheduler's own read of the clock (no second read): a recording logs the value
            # its skip decision used, so a replay skips the same deadlines.
            t_ns = deadline + wake_ns
            dt = (t_ns - prev_ns) / 1e9
            prev_ns = t_ns
            if dt < clamp_lo or dt > clamp_hi:
                stats.dt_clamped += 1
                dt = clamp_lo if dt < clamp_lo else clamp_hi
            now_s = (t_ns - t0_ns) / 1e9
            t_traj = now_s - start_s
            if now_s >= end_s:
                self.request_stop("duration reached")
                break
            stats.wake.record(wake_ns)
            if skipped:
                stats.missed_ticks += skipped
            for hook in hooks:
                hook(self, now_s)
            safety.take_commands(now_s)
            ctl = self.controller  # a gains change between ticks replaces it

            if world_fed_by_loop is not None:
                # The simulated physics between ticks: timed apart, it is not a cost the robot pays.
                world_fed_by_loop.advance(now_s)
                t_w = clock()
                stats.sim.record(t_w - t_ns)
                t_ns = t_w
            # read
            for d in polled:
                d.poll(now_s)
            t1 = clock()
            # estimate
            wheels = drives.latest()
            if wheels is None:
                raise DriverFault("wheel drives never reported")  # start-up waited for them: cannot happen
            v, w = body_rates(model, wheels.psi_r_dot, wheels.psi_l_dot)
            self._last_zeta = (v, w)
            sample = imu.latest() if imu is not None else None
            gyro = None
            if sample is not None and sample.t_s > last_gyro_t:  # only a new sample restarts its hold
                last_gyro_t = sample.t_s
                gyro = sample.gyro_z
            est.predict(now_s, v, w, gyro)
            if (
                use_imu_yaw
                and sample is not None
                and sample.t_s > last_imu_yaw_t
                and sample.yaw_rad == sample.yaw_rad
            ):
                last_imu_yaw_t = sample.t_s
                est.update_imu_yaw(sample.t_s, sample.yaw_rad)
            if position is not None:
                fix = position.take_fix()
                if fix is not None:
                    est.update_fix(fix.t_s, fix.x_m, fix.y_m, fix.yaw_rad)
            x, y, yaw = est.pose()
            # The body's velocity at P: the accelerometer integrated, held to the estimator's slip.
            ys = est.yaw_continuous
            if sample is not None and now_s - sample.t_s < imu_fresh_s:
                rate = sample.gyro_z - est.gyro_bias
                body.update(dt, v, x, y, ys, est.v_slip, est.u_skid, rate, sample.accel_x, sample.accel_y)
            else:
                body.update(dt, v, x, y, ys, est.v_slip, est.u_skid, w, math.nan, math.nan)
            t2 = clock()
            # reference: the trajectory at the path time tau, time-scaled by the supervisor's speed scale
            ref, raw_ref = safety.reference(self.trajectory)  # (velocity commands: their twist, integrated)
            self.path_sample = raw_ref
            t3 = clock()
            # control
            # The body's motion for the controllers that use it: slip and skid, and the gyro's yaw rate
            # (bias removed) on the ticks a new sample arrived.
            yaw_rate = gyro - est.gyro_bias if gyro is not None else math.nan
            cmd, _ = ctl.update(Measurement(x, y, yaw, v, w, body.v_slip, body.u_skid, yaw_rate), ref, dt)
            t4 = clock()
            # safety: the supervisor decides on this tick's inputs and gates this tick's torque
            if not cmd.valid:
                self.invalid_commands += 1
            tracking_error = math.hypot(ref.x_m - x, ref.y_m - y)
            streak = stats.overrun_streak if streak_of is None else streak_of(stats.ticks)
            tau_r, tau_l = safety.decide_and_gate(
                now_s, dt, wheels, v, w, cmd, tracking_error, est, raw_ref, streak + skipped
            )  # deadlines missed in a stall count as overruns: a long stall stops the robot
            ctl.applied(tau_r, tau_l)
            status = ctl.status  # as the tick ends: a re-engagement in decide_and_gate resets ctl
            t5 = clock()
            # write
            drives.command(tau_r, tau_l)
            drives.write(now_s)
            t6 = clock()
            # publish (stats, metrics record, watchdog, status)
            if self.record_metrics:
                metrics.add(
                    t_traj,
                    tracking_error,
                    status.v_c - v,
                    status.w_c - w,
                    tau_r,
                    tau_l,
                    wheels.psi_r_dot,
                    wheels.psi_l_dot,
                )
                self.steady.add(t_traj, tracking_error)
                if plant is not None:
                    true_x, true_y = plant.true_position()
                    ee = math.hypot(true_x - x, true_y - y)
                    self._est_err2 += ee * ee
                    self._est_n += 1
            if progress.plan is not None:  # a path runs: its end, when it comes
                ended = progress.on_tick(safety.scaler.tau, x, y)
                if ended:
                    self._emit(ended)
            if telemetry is not None:
                telemetry.tick(
                    stats.ticks,
                    now_s,
                    (x, y, yaw),
                    ref,
                    status,
                    v,
                    w,
                    (cmd.right_nm, cmd.left_nm),
                    (tau_r, tau_l),
                    safety.output,
                    progress,
                    safety.scaler.tau,
                )
                if telemetry.link_lost():
                    self.commands.put("stop", source="operator link lost")
            if tick_observers:
                state = safety.output.state.value
                for observe in tick_observers:
                    observe(stats.ticks, now_s, tau_r, tau_l, state)
            if not ready_sent:
                notifier.ready()
                ready_sent = True
            healthy = stats.overrun_streak < cfg.systemd.max_overrun_streak and not drives.fault
            if watchdog_on and healthy and notifier.watchdog_due(now_s):
                notifier.watchdog()
            if now_s >= next_sd_status and notifier.enabled:
                next_sd_status = now_s + sd_status_every
                notifier.status(self._status_text(t_traj, x, y, yaw, ref.x_m, ref.y_m))
            if self.status_stream is not None and now_s >= next_status:
                next_status = now_s + status_every
                self._print_status(t_traj, x, y, yaw, ref.x_m, ref.y_m)
            t7 = clock()

            stats.ticks += 1
            compute = t7 - t_ns
            stats.tick.record(compute)
            st_hist[0].record(t1 - t_ns)
            st_hist[1].record(t2 - t1)
            st_hist[2].record(t3 - t2)
            st_hist[3].record(t4 - t3)
            st_hist[4].record(t5 - t4)
            st_hist[5].record(t6 - t5)
            st_hist[6].record(t7 - t6)
            if t7 > deadline + period_ns:
                stats.overruns += 1
                stats.overrun_streak += 1
                if stats.overrun_streak > stats.max_overrun_streak:
                    stats.max_overrun_streak = stats.overrun_streak
                overrun_log.overrun(stats, now_s, t7 - deadline - period_ns, compute)  # 1 line/interval
            else:
                stats.overrun_streak = 0
                if overrun_log.count and now_s >= overrun_log.next_s:  # the interval's overruns, reported
                    overrun_log.flush(stats, now_s)
                # A safe point: the tick finished with time to spare; collect young garbage there.
                if gc_frozen and now_s >= next_gc and deadline + period_ns - t7 > period_ns // 2:
                    next_gc = now_s + gc_every
                    gc.collect(0)
        overrun_log.flush(stats, now_s)
        return now_s

    def _path_view(self) -> LoopView:
        """What planning a path needs of the loop (read from the command thread: plain attributes)."""
        est, s = self.estimator, self.safety
        tau, now = (s.scaler.tau, s.now_s) if s is not None else (0.0, 0.0)
        return self.trajectory, tau, est.x, est.y, est.v_slip, est.u_skid, est.yaw, now

    def _emit(self, events: list[tuple[str, dict[str, object]]]) -> None:
        """Path events: the log and the telemetry's event stream."""
        for name, fields in events:
            self.log("info", name, **fields)
            if self.telemetry is not None and self.telemetry.node is not None:
                self.telemetry.node.offer_event(name, "info", **fields)

    def _on_transition(self, tr: Transition) -> None:
        if tr.to_state in (SafetyState.ESTOP, SafetyState.FAULT) and self.paths.progress.plan is not None:
            self._emit(self.paths.progress.abort(f"safety {tr.to_state.value}: {'; '.join(tr.reasons)}"))

    def _apply_change(
        self, name: str, args: tuple[tuple[str, str], ...], payload: object = None
    ) -> tuple[bool, list[str]]:
        """An operator's trajectory, path or gains change, between ticks (validated like the config file)."""
        from wmr.runtime.config.tools import ConfigError
        from wmr.runtime.loop.live_changes import apply_gains, live_trajectory

        safety = self.safety
        assert safety is not None
        if name in ("path", "velocity"):
            view = self._path_view()
            paths = self.paths
            ok, reasons, trajectory, events = (
                paths.accept(args, payload, view) if name == "path" else paths.velocity(args, view)
            )
            if trajectory is not None:
                self.trajectory = safety.trajectory = trajectory
            self._emit(events)
            return ok, reasons
        try:
            if name == "trajectory":
                kind, self.trajectory = live_trajectory(args)
                self.paths.twist = None
                self._emit(self.paths.progress.abort(f"replaced by trajectory {kind}"))
                safety.trajectory = self.trajectory
                safety.scaler.reset(0.0, 0.0)
                safety.reanchor(self.estimator.x, self.estimator.y, back_s=0.0, ahead_s=60.0)
                return True, [f"trajectory {kind}"]
            new_cfg = apply_gains(self.controller_config, args)
            # Validated exactly as the config file is: at the largest dt the loop may clamp to.
            loop = self.cfg.loop
            check_observer_rate(
                new_cfg, loop.period_s * loop.dt_clamp_factor, "controller.observer.bandwidth_radps"
            )
        except ConfigError as exc:
            return False, [str(exc)]
        v, w = self._last_zeta
        self.controller = build_controller(new_cfg, self.cfg.model)
        self.controller.reset(v, w)
        self.controller_config = new_cfg
        safety.controller = self.controller
        return True, ["gains " + " ".join(f"{k}={val}" for k, val in args)]

    def transitions_since(self, t_s: float) -> list[tuple[float, str, tuple[str, ...], int]]:
        """The safety transitions at or after runtime time t_s: (t, state, reasons, tick)."""
        return self.safety.transitions_since(t_s) if self.safety is not None else []

    # ------------------------------------------------------------------ reporting

    def _status_text(self, t: float, x: float, y: float, yaw: float, xd: float, yd: float) -> str:
        s = self.stats
        state = self.safety.output.state.value if self.safety is not None else "-"
        return (
            f"t={t:7.2f}s {state:5s} ticks={s.ticks} pose=({x:+.3f},{y:+.3f},{math.degrees(yaw):+6.1f}deg) "
            f"e={math.hypot(xd - x, yd - y):.3f}m wake_p99={s.wake.percentile_us(99):.0f}us "
            f"overruns={s.overruns} missed={s.missed_ticks}"
        )

    def _print_status(self, t: float, x: float, y: float, yaw: float, xd: float, yd: float) -> None:
        out = self.status_stream  # drawn by the log's one writer: records clear and redraw it
        if out is not None and not show_status(out, self._status_text(t, x, y, yaw, xd, yd)):
            self.status_stream = None

    def _summary(self, rt: list[tuple[str, str, str]]) -> RunSummary:
        metrics = self.metrics.result() if self.metrics.count >= 2 else None
        est_rms = math.sqrt(self._est_err2 / self._est_n) if self._est_n else None
        duration = self.stats.ticks / self.cfg.loop.rate_hz
        return RunSummary(
            self.stats.ticks,
            duration,
            self.stats,
            metrics,
            est_rms,
            self.stop_reason or "stopped",
            rt,
            self.invalid_commands,
            self.safety.supervisor.limited_ticks if self.safety is not None else 0,
            self.safety.status() if self.safety is not None else None,
            self.steady.result(),
        )


def status_stream_for_terminal() -> TextIO | None:
    return sys.stderr if sys.stderr.isatty() else None
