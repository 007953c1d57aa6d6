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
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Generic, TypeVar

from control.params import PAPER_ROBOT, RobotParams
from control.plant import Plant, PlantState
from control.types import SlipProfile
from drivers.errors import DriverError
from drivers.interfaces import DriverHealth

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
        params: RobotParams = PAPER_ROBOT,
        slip: SlipProfile | None = None,
        *,
        load_torque_nm: tuple[float, float] = (0.0, 0.0),
        load_ripple_nm: tuple[float, float] = (0.0, 0.0),
        load_ripple_hz: float = 0.0,
        rolling_resistance: float = 0.0,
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
        self.plant = (
            plant
            if plant is not None
            else Plant(
                params,
                slip,
                load_torque_nm=load_torque_nm,
                load_ripple_nm=load_ripple_nm,
                load_ripple_hz=load_ripple_hz,
                rolling_resistance=rolling_resistance,
                max_substep_s=max_substep_s,
            )
        )
        self.obstacles: list[Obstacle] = list(obstacles)
        self.robot_radius_m = robot_radius_m
        self.touch_override: bool | None = None  # scripted presses: True/False wins over geometry
        self.max_advance_s = max_advance_s
        self.skipped_s = 0.0  # runtime time not integrated because an advance was capped
        self.rejected_torques = 0  # apply_torque calls with a non-finite value (replaced by 0)
        self._now: float | None = None
        self._torque = (0.0, 0.0)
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
        self.plant.step(self._torque[0], self._torque[1], step)
        self._now = now_s
        self._state = None

    # ------------------------------------------------------------------ robot

    @property
    def torque(self) -> tuple[float, float]:
        """The wheel torques (right, left) held now (N m)."""
        return self._torque

    def apply_torque(self, tau_r_nm: float, tau_l_nm: float) -> None:
        """Hold these wheel torques from now on; a non-finite value becomes 0 and is counted."""
        if not math.isfinite(tau_r_nm):
            tau_r_nm = 0.0
            self.rejected_torques += 1
        if not math.isfinite(tau_l_nm):
            tau_l_nm = 0.0
            self.rejected_torques += 1
        self._torque = (float(tau_r_nm), float(tau_l_nm))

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


def _disk_in_cone(dx: float, dy: float, radius: float, c: float, s: float, half: float) -> float:
    """Distance from the apex to the nearest point of a disk (centre d from the apex) inside a cone of
    axis (c, s) and half-angle ``half`` < pi/2; inf if they do not meet."""
    dist = math.hypot(dx, dy)
    if dist <= radius:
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
        if h <= radius and t0 >= 0.0:
            t = t0 - math.sqrt(radius * radius - h * h)
            if t >= 0.0:
                best = min(best, t)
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

    def arrived(self, now_s: float) -> list[T]:
        out: list[T] = []
        while self._q and self._q[0][0] <= now_s + _EPS_S:
            out.append(self._q.popleft()[1])
        return out

    def clear(self) -> None:
        self._q.clear()


class FakeDriver:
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

    @property
    def active(self) -> bool:
        return self._active

    def open(self) -> None:
        self._opened = True

    def activate(self) -> None:
        if not self._opened:
            raise DriverError(f"{self.name}: activate() before open()")
        self._active = True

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
