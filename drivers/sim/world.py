"""The simulated world the fake drivers read from and write to, and the footing they share.

``SimWorld`` owns the plant and maps the runtime's monotonic clock onto plant time, so fakes can be
polled by the real loop: every fake calls ``advance(now_s)`` first; the first caller in a tick
integrates, the others find the world already there. The torques last applied are held between
advances (zero-order hold, as a drive holds its setpoint). A stalled process must not make the
world spin: one advance integrates at most ``max_advance_s`` and the rest is counted as skipped.

``FakeDriver`` (lifecycle and health), ``Schedule`` (a device's own sample rate on the runtime clock)
and ``Delayed`` (latency) are here because every fake needs them and none owns them.
"""

from __future__ import annotations

import math
import random
import threading
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

from wmr.control.params import PAPER_PLANT, PlantParams
from wmr.control.plant import Plant, PlantState
from wmr.control.types import SlipProfile
from wmr.drivers.interfaces import DriverHealth
from wmr.drivers.lifecycle import DriverLifecycle

T = TypeVar("T")

#: Times closer than this are the same instant (float sums of periods drift by ulps).
_EPS_S = 1e-9


@dataclass(frozen=True, slots=True)
class Obstacle:
    """A circular obstacle in the map frame (m)."""

    x_m: float
    y_m: float
    radius_m: float


class SimWorld:
    """A plant driven by the runtime clock, plus obstacles for the range, obstacle and touch fakes."""

    def __init__(
        self,
        plant_params: PlantParams = PAPER_PLANT,
        slip: SlipProfile | None = None,
        *,
        max_substep_s: float = 0.001,
        obstacles: Iterable[Obstacle] = (),
        robot_radius_m: float = 0.35,
        max_advance_s: float = 0.5,
        plant: Plant | None = None,
    ) -> None:
        if not (math.isfinite(max_advance_s) and max_advance_s > 0.0):
            raise ValueError(f"max_advance_s must be finite and > 0, got {max_advance_s!r}")
        if not (math.isfinite(robot_radius_m) and robot_radius_m >= 0.0):
            raise ValueError(f"robot_radius_m must be finite and >= 0, got {robot_radius_m!r}")
        self.plant = plant if plant is not None else Plant(plant_params, slip, max_substep_s=max_substep_s)
        self.obstacles: list[Obstacle] = list(obstacles)
        self.robot_radius_m = robot_radius_m
        # The most brake torque the floor transmits per wheel, mu m g r / 2 (inf: not limited).
        p = self.plant.params
        friction_mu = plant_params.friction_mu
        self.traction_torque_nm = (
            friction_mu * p.mass_kg * 9.80665 * p.wheel_radius_m / 2.0 if friction_mu > 0.0 else math.inf
        )
        self.touch_override: bool | None = None  # scripted presses: True/False wins over geometry
        self.max_advance_s = max_advance_s
        self.skipped_s = 0.0  # runtime time not integrated because an advance was capped
        self.rejected_torques = 0  # apply_torque calls with a non-finite value (replaced by 0)
        self._now: float | None = None
        self._torque = (0.0, 0.0)
        # The drives' own quick stop, per wheel (right, left): None, or the ramp the drive runs.
        self._brakes: list[DriveBrake | None] = [None, None]
        self._state: PlantState | None = None
        # Emulators run in threads of their own; they hold this lock around advance/apply/state.
        self.lock = threading.RLock()

    # ------------------------------------------------------------------ time

    @property
    def started(self) -> bool:
        """True once the first advance has set the time origin."""
        return self._now is not None

    @property
    def now_s(self) -> float:
        """The runtime time the world was last advanced to (nan before the first advance)."""
        return self._now if self._now is not None else math.nan

    @property
    def t_s(self) -> float:
        """Plant time."""
        return self.plant.t

    def advance(self, now_s: float) -> None:
        """Integrate the plant up to runtime time now_s with the held torques (never backwards)."""
        if now_s == self._now:  # every fake advances first: after the first of a tick, nothing to do
            return
        if not math.isfinite(now_s):
            raise ValueError(f"advance needs a finite time, got {now_s!r}")
        with self.lock:
            self._advance(now_s)

    def _advance(self, now_s: float) -> None:
        if self._now is None:
            self._now = now_s
            return
        dt = now_s - self._now
        if dt <= 0.0:
            return
        step = dt
        if dt > self.max_advance_s:
            step = self.max_advance_s
            self.skipped_s += dt - step
        if self._brakes[0] is None and self._brakes[1] is None:
            self.plant.step(self._torque[0], self._torque[1], step)
        else:
            self._step_braking(step)
        self._state = None  # before the time: a caller that finds the world at now_s finds it fresh
        self._now = now_s

    def _step_braking(self, step: float) -> None:
        """The drives' own speed loop at BRAKE_LOOP_S: the stop does not depend on the host loop."""
        n = max(1, math.ceil(step / BRAKE_LOOP_S - 1e-9))
        h = step / n
        plant = self.plant
        for _ in range(n):
            s = plant.state()
            rates = (s.psi_r_dot, s.psi_l_dot)
            tau = list(self._torque)
            for i, brake in enumerate(self._brakes):
                if brake is not None:
                    tau[i] = brake.torque(rates[i], h)
            self._torque = (tau[0], tau[1])
            plant.step(tau[0], tau[1], h)

    # ------------------------------------------------------------------ the drives' quick stop

    def quick_stop(self, wheel: int, decel_radps2: float, torque_limit_nm: float) -> None:
        """Wheel 0 (right) or 1 (left): its drive decelerates it on its own ramp (CiA 402 quick stop,
        option code 2), then removes torque at standstill. Started once; a running ramp is kept."""
        with self.lock:
            if self._brakes[wheel] is None:
                s = self.state()
                rate = s.psi_r_dot if wheel == 0 else s.psi_l_dot
                limit = min(torque_limit_nm, self.traction_torque_nm)
                self._brakes[wheel] = DriveBrake(rate, decel_radps2, limit)

    def release(self, wheel: int) -> None:
        """The drive is back under the master's torque command (re-enabled), held torque 0."""
        with self.lock:
            if self._brakes[wheel] is not None:
                self._brakes[wheel] = None
                tau = list(self._torque)
                tau[wheel] = 0.0
                self._torque = (tau[0], tau[1])

    def braking(self, wheel: int) -> bool:
        """The wheel's drive runs its quick stop ramp (and has not reached standstill yet)."""
        brake = self._brakes[wheel]
        return brake is not None and not brake.done

    def stopped_by_drive(self, wheel: int) -> bool:
        """The wheel's drive has finished its quick stop: standstill, torque off."""
        brake = self._brakes[wheel]
        return brake is not None and brake.done

    # ------------------------------------------------------------------ robot

    @property
    def torque(self) -> tuple[float, float]:
        """The wheel torques (right, left) held now (N m)."""
        return self._torque

    def apply_torque(self, tau_r_nm: float, tau_l_nm: float) -> None:
        """Hold these wheel torques from now on; a non-finite value becomes 0 and is counted. A wheel
        whose drive runs its quick stop ignores it (the drive, not the master, sets its torque)."""
        if not math.isfinite(tau_r_nm):
            tau_r_nm = 0.0
            self.rejected_torques += 1
        if not math.isfinite(tau_l_nm):
            tau_l_nm = 0.0
            self.rejected_torques += 1
        held = self._torque
        brakes = self._brakes
        self._torque = (
            float(tau_r_nm) if brakes[0] is None else held[0],
            float(tau_l_nm) if brakes[1] is None else held[1],
        )

    def state(self) -> PlantState:
        """The true robot now (cached until the next advance or reset)."""
        if self._state is None:
            self._state = self.plant.state()
        return self._state

    def reset(
        self,
        x_p_m: float = 0.0,
        y_p_m: float = 0.0,
        phi_rad: float = 0.0,
        v_mps: float = 0.0,
        w_radps: float = 0.0,
    ) -> None:
        """Place the robot (P at x_p, y_p) without moving plant time."""
        self.plant.reset(x_p_m, y_p_m, phi_rad, v_mps, w_radps, t_s=self.plant.t)
        self._state = None

    # ------------------------------------------------------------------ geometry

    def body_to_map(self, x_b: float, y_b: float, yaw_b: float) -> tuple[float, float, float]:
        """A point and direction in P's body frame, in the map frame now."""
        s = self.state()
        c, sn = math.cos(s.phi_rad), math.sin(s.phi_rad)
        return s.x_p_m + c * x_b - sn * y_b, s.y_p_m + sn * x_b + c * y_b, s.phi_rad + yaw_b

    def cone_range(
        self, x_m: float, y_m: float, heading_rad: float, fov_rad: float, max_range_m: float
    ) -> float:
        """Distance from (x, y) to the nearest obstacle surface inside the cone (inf beyond max range)."""
        c, s = math.cos(heading_rad), math.sin(heading_rad)
        half = 0.5 * fov_rad
        best = math.inf
        for ob in self.obstacles:
            best = min(best, _disk_in_cone(ob.x_m - x_m, ob.y_m - y_m, ob.radius_m, c, s, half))
        return best if best <= max_range_m else math.inf

    def touching(self) -> bool:
        """Whether an obstacle overlaps the footprint (a circle around P); touch_override wins."""
        if self.touch_override is not None:
            return self.touch_override
        s = self.state()
        return any(
            math.hypot(ob.x_m - s.x_p_m, ob.y_m - s.y_p_m) < ob.radius_m + self.robot_radius_m
            for ob in self.obstacles
        )


#: The drives' internal speed loop period during a quick stop (s) and its gain (N m per rad/s): about
#: 70 rad/s of bandwidth on the paper robot's wheel (0.14 kg m^2 of reduced inertia per wheel).
BRAKE_LOOP_S = 0.001
BRAKE_GAIN_NM_PER_RADPS = 10.0
#: |wheel rate| below which a drive at the end of its ramp is at standstill, and for how long it must
#: stay there (holding zero speed) before the drive removes torque: a wheel that stops first is held
#: while the other still brakes, or the body's momentum would spin it backwards.
BRAKE_STANDSTILL_RADPS = 0.05
BRAKE_STANDSTILL_S = 0.3


class DriveBrake:
    """One drive's quick stop: a speed ramp from the wheel rate at the start down to zero at
    ``decel_radps2``, tracked by a proportional speed loop with the drive's torque limit; at the end
    of the ramp, after BRAKE_STANDSTILL_S at standstill, the power stage is switched off (option 2)."""

    __slots__ = ("decel", "done", "limit", "still_s", "target")

    def __init__(self, rate_radps: float, decel_radps2: float, torque_limit_nm: float) -> None:
        self.target = rate_radps
        self.decel = decel_radps2
        self.limit = torque_limit_nm
        self.done = False
        self.still_s = 0.0

    def torque(self, rate_radps: float, h: float) -> float:
        if self.done:
            return 0.0
        t = self.target
        step = self.decel * h
        t = t - step if t > step else (t + step if t < -step else 0.0)
        self.target = t
        if t == 0.0 and abs(rate_radps) < BRAKE_STANDSTILL_RADPS:
            self.still_s += h
            if self.still_s >= BRAKE_STANDSTILL_S:
                self.done = True
                return 0.0
        else:
            self.still_s = 0.0
        tau = BRAKE_GAIN_NM_PER_RADPS * (t - rate_radps)
        lim = self.limit
        return lim if tau > lim else (-lim if tau < -lim else tau)


def _disk_in_cone(dx: float, dy: float, radius: float, c: float, s: float, half: float) -> float:
    """Distance from the apex to the nearest point of a disk (centre d from the apex) inside a cone of
    axis (c, s) and half-angle ``half`` < pi/2; inf if they do not meet."""
    dist = math.hypot(dx, dy)
    if dist <= radius * (1.0 + 1e-12):  # the apex in the disk, or on its circle up to rounding: touching
        return 0.0
    along = dx * c + dy * s
    across = abs(dy * c - dx * s)  # the cone is symmetric: work on the + side
    if math.atan2(across, along) <= half:
        return dist - radius  # the nearest point of the disk lies on the axis to its centre
    # Otherwise the nearest point of disk and cone lies on an edge ray.
    best = math.inf
    ch, sh = math.cos(half), math.sin(half)
    for u_across in (sh, -sh):
        t0 = along * ch + across * u_across
        h = abs(along * u_across - across * ch)
        if h <= radius:
            half_chord = math.sqrt(radius * radius - h * h)
            # The apex is outside the disk, so both crossings lie on the same side of it; where it is on
            # the circle itself rounding may put the near one a hair behind it: that is distance 0.
            if t0 + half_chord >= 0.0:
                best = min(best, max(t0 - half_chord, 0.0))
    return best


class Schedule:
    """A device's own sample clock: due once a period on the runtime clock, first at the first poll.

    A poll that comes late takes one sample and re-phases (no burst of catch-up samples).
    """

    def __init__(self, rate_hz: float) -> None:
        self.period_s = 1.0 / rate_hz
        self._next: float | None = None

    def due(self, now_s: float) -> bool:
        if self._next is None:
            self._next = now_s + self.period_s
            return True
        if now_s < self._next - _EPS_S:
            return False
        self._next += self.period_s
        if self._next <= now_s + _EPS_S:
            self._next = now_s + self.period_s
        return True


class Delayed(Generic[T]):
    """Items that become available a latency after they were made (FIFO, latency constant)."""

    def __init__(self, latency_s: float) -> None:
        self.latency_s = latency_s
        self._q: deque[tuple[float, T]] = deque()

    def push(self, made_s: float, item: T) -> None:
        self._q.append((made_s + self.latency_s, item))

    def arrived(self, now_s: float) -> Sequence[T]:
        """The items due by now_s, oldest first; on most polls none: nothing allocated then."""
        q = self._q
        if not q or q[0][0] > now_s + _EPS_S:
            return ()
        out: list[T] = []
        while q and q[0][0] <= now_s + _EPS_S:
            out.append(q.popleft()[1])
        return out

    def clear(self) -> None:
        self._q.clear()


class FakeDriver(DriverLifecycle):
    """Lifecycle and health shared by the fakes: poll works once opened, commands only while active.

    Subclasses implement ``_poll(now_s)`` (the world has been advanced to now_s) and may override
    ``_on_deactivate()`` (called on deactivate and on close while active).
    """

    def __init__(self, name: str, world: SimWorld, seed: int) -> None:
        self.name = name
        self.health = DriverHealth()
        self.world = world
        self._rng = random.Random(seed)
        self._opened = False
        self._active = False
        # Fault injection (scripted events, tests): a silent device delivers nothing new.
        self.silent_until_s = -math.inf

    def inject_silence(self, now_s: float, duration_s: float) -> None:
        """Deliver nothing from now_s for duration_s (a device gone quiet, a cable pulled)."""
        self.silent_until_s = now_s + duration_s

    def inject_garbage(self, n_frames: int) -> None:
        """What a real driver does with garbage from the wire: count it as malformed and skip it."""
        self.health.malformed += n_frames

    @property
    def opened(self) -> bool:
        return self._opened

    def open(self) -> None:
        self._opened = True

    def deactivate(self) -> None:
        self._active = False
        self._on_deactivate()

    def close(self) -> None:
        if self._active:
            self.deactivate()
        self._opened = False

    def poll(self, now_s: float) -> None:
        """Advance the world to now_s and sample what is due; nothing happens before open()."""
        if not self._opened:
            return
        self.world.advance(now_s)
        if now_s < self.silent_until_s:
            return
        self._poll(now_s)

    def _poll(self, now_s: float) -> None:
        raise NotImplementedError

    def _on_deactivate(self) -> None:
        return None

    def _received(self, now_s: float) -> None:
        self.health.messages += 1
        self.health.last_rx_s = now_s
