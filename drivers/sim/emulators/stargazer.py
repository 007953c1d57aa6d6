"""A StarGazer on a pseudo-terminal: the vendor's command protocol and position reports of the
simulated robot, with fault injection.

The emulator thread reads what the driver sends (recording each command and the gaps between the
bytes of a frame, to check the vendor's pacing), answers like the sensor does:

- ``~#CalcStop``` / ``~#CalcStart``` -> ``~!CalcStop``` / ``~!CalcStart```; reports flow only between
  CalcStart and CalcStop. While calculating, every other command is ignored (the vendor asks for
  CalcStop first).
- ``~@Name``` -> ``~!Name``` then ``~$Name|value```; ``~#Name|value``` -> ``~!Name|value``` (store).
- ``~#SetEnd``` / ``~#HeightCalc``` -> ack, then ``~!ParameterUpdate``` after update_delay_s
  (SetEnd copies the parameters into ``committed``, the "flash"). ``~#Reset``` restores the defaults.
- unknown names get no answer.

While calculating it reports at rate_hz the pose of P from the world (under ``world.lock``; with
``advance_world`` it first advances the world to its clock, as a real device does not wait for the
controller), mapped through ``convention`` with ``from_pose`` (the exact inverse of the driver's
``to_fix``), plus Gaussian noise; inside a dead zone (rectangles of P's position in the map) it
sends ``~*DeadZone``` instead. The report is sent when it is measured (no latency emulated).
"""

from __future__ import annotations

import math
import random
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence

from wmr.drivers.sim.emulators.pty import PtyPort
from wmr.drivers.sim.emulators.thread import EmulatorThread
from wmr.drivers.sim.world import SimWorld
from wmr.drivers.stargazer.protocol import (
    COMMANDS,
    ETX,
    STX,
    Convention,
    MarkerPose,
    Mounting,
    Request,
    StarGazerDecoder,
    encode_report,
    from_pose,
)

LAYOUTS = ("fw209", "multi", "fw2008")
_VERSIONS = {"fw209": "2.09", "multi": "03.05", "fw2008": "2008"}
#: Longest a write may wait for room in the pty before the rest is dropped (an overrun).
_WRITE_PATIENCE_S = 0.05
_LOOP_STEP_S = 0.002


class StarGazerEmulator(EmulatorThread):
    """A StarGazer on ``path`` (a pty slave), measuring the robot of ``world``. Use as a context
    manager or call ``start()`` / ``stop()``."""

    def __init__(
        self,
        world: SimWorld,
        *,
        layout: str = "fw209",
        rate_hz: float = 10.0,
        convention: Convention | None = None,
        noise_xy_m: float = 0.0,
        noise_yaw_rad: float = 0.0,
        dead_zones: Iterable[Sequence[float]] = (),
        marker_id: int = 2322,
        markers: int = 1,
        mode: str = "I",
        update_delay_s: float = 0.2,
        drop_probability: float = 0.0,
        version: str | None = None,
        seed: int = 0,
        advance_world: bool = True,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__()
        if layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f"rate_hz must be > 0, got {rate_hz!r}")
        if markers not in (1, 2) or (markers == 2 and layout != "multi"):
            raise ValueError("two markers a report need the multi layout")
        self.world = world
        self.layout = layout
        self.period_s = 1.0 / rate_hz
        self.convention: Convention = convention if convention is not None else Mounting()
        self.noise_xy_m = noise_xy_m
        self.noise_yaw_rad = noise_yaw_rad
        self.dead_zones = [
            (min(r[0], r[2]), min(r[1], r[3]), max(r[0], r[2]), max(r[1], r[3])) for r in dead_zones
        ]
        self.marker_id = marker_id
        self.markers = markers
        self.mode = mode
        self.update_delay_s = update_delay_s
        self.drop_probability = drop_probability  # may be changed while running
        self.advance_world = advance_world
        self._clock = clock
        self.defaults: dict[str, str] = {
            "Version": version if version is not None else _VERSIONS[layout],
            "MarkHeight": "2200", "HeightFix": "No", "MarkType": "HLD1S", "MarkMode": "Alone",
            "IDNum": "4", "RefID": str(marker_id), "MapMode": "Stop", "BaudRate": "115200",
        }  # fmt: skip
        self.params = dict(self.defaults)  # what reads answer (written at once)
        self.committed = dict(self.defaults)  # the "flash" (copied at SetEnd's ParameterUpdate)
        # records, for tests
        self.commands: list[str] = []  # bodies received, e.g. "#CalcStop", "@Version", "#MarkType|HLD2S"
        self.byte_gaps: list[float] = []  # seconds between consecutive bytes of a received frame
        self.frame_byte_times: list[list[float]] = []  # when each byte of each received frame was read
        self.reports_sent = 0
        self.dead_zones_sent = 0
        self.updates_sent = 0
        self.dropped = 0
        self.overrun_bytes = 0

        self.port = PtyPort()
        self.path = self.port.path
        self._rng = random.Random(seed)
        self._lock = threading.Lock()  # guards the injection state below
        self._inject: deque[bytes] = deque()
        self._ignore = 0
        self._silent_until = 0.0
        self._partial = 0
        self._calculating = False
        self._next_report_s = math.inf
        self._scheduled: list[tuple[float, Callable[[], None]]] = []
        self._decoder = StarGazerDecoder()
        self._in_frame = False
        self._last_byte_s = 0.0

    # ------------------------------------------------------------------ control

    @property
    def calculating(self) -> bool:
        """Between CalcStart and CalcStop (reporting)."""
        return self._calculating

    thread_name = "stargazer-emulator"

    def _after_stop(self) -> None:
        """Once the thread has stopped: close the pty (the driver then sees the port vanish)."""
        self.port.close()

    close = EmulatorThread.stop

    # ------------------------------------------------------------------ fault injection

    def inject_silence(self, seconds: float) -> None:
        """Send nothing at all (reports, acks) for this long."""
        with self._lock:
            self._silent_until = self._clock() + seconds

    def inject_garbage(self, n_bytes: int, seed: int = 0) -> None:
        """n random bytes (never ``~``) between two frames."""
        rng = random.Random(seed)
        junk = bytes(b for b in (rng.randrange(256) for _ in range(n_bytes * 2)) if b != STX)[:n_bytes]
        with self._lock:
            self._inject.append(junk)

    def inject_overlong(self, length: int = 200) -> None:
        """A frame start followed by ``length`` bytes and no ETX (the next frame's ``~`` follows)."""
        with self._lock:
            self._inject.append(b"~^I" + b"1" * length)

    def inject_partial(self, frames: int = 10) -> None:
        """Split the next frames into 2-4 writes a couple of milliseconds apart."""
        with self._lock:
            self._partial += frames

    def ignore_commands(self, n: int) -> None:
        """Give no answer (and no effect) to the next n command frames."""
        with self._lock:
            self._ignore += n

    # ------------------------------------------------------------------ thread

    def _run(self) -> None:
        while not self._stop.is_set():
            now = self._clock()
            wait = min(_LOOP_STEP_S, max(0.0, self._next_report_s - now))
            data = self.port.read(wait)
            if self.port.closed:
                return
            now = self._clock()
            if data:
                self._received(data, now)
            self._run_scheduled(now)
            with self._lock:
                injections = list(self._inject)
                self._inject.clear()
            for junk in injections:
                self._write(junk)
            if self._calculating and now >= self._next_report_s:
                self._next_report_s += self.period_s
                if self._next_report_s <= now:
                    self._next_report_s = now + self.period_s
                self._report()

    def _received(self, data: bytes, now: float) -> None:
        for b in data:
            if b == STX:
                self._in_frame = True
                self.frame_byte_times.append([now])
            elif self._in_frame:
                self.byte_gaps.append(now - self._last_byte_s)
                self.frame_byte_times[-1].append(now)
                self._in_frame = b != ETX
            self._last_byte_s = now
        for msg in self._decoder.feed(data):
            if isinstance(msg, Request):
                self._request(msg, now)

    def _request(self, req: Request, now: float) -> None:
        body = req.kind + req.name + (f"|{req.value}" if req.value else "")
        self.commands.append(body)
        with self._lock:
            if self._ignore > 0:
                self._ignore -= 1
                return
        name = req.name
        if req.kind == "#" and name == "CalcStop":
            self._calculating = False
            self._next_report_s = math.inf
            self._send(b"~!CalcStop`")
        elif req.kind == "#" and name == "CalcStart":
            if not self._calculating:  # state first: the ack lets the driver go on
                self._calculating = True
                self._next_report_s = now + self.period_s
            self._send(b"~!CalcStart`")
        elif self._calculating:
            return  # the vendor's order: CalcStop before anything else
        elif req.kind == "@":
            if name in self.params:
                self._send(f"~!{name}`".encode())
                self._send(f"~${name}|{self.params[name]}`".encode())
        elif req.value:
            if name in self.params and name != "Version":
                self.params[name] = req.value
                self._send(f"~!{name}|{req.value}`".encode())
        elif name in COMMANDS:
            if name == "SetEnd":
                self._scheduled.append((now + self.update_delay_s, self._commit))
            elif name == "HeightCalc":
                self._scheduled.append((now + self.update_delay_s, self._parameter_update))
            elif name == "Reset":
                self.params = dict(self.defaults)
            self._send(f"~!{name}`".encode())

    def _commit(self) -> None:
        self.committed = dict(self.params)
        self._parameter_update()

    def _parameter_update(self) -> None:
        self.updates_sent += 1
        self._send(b"~!ParameterUpdate`")

    def _run_scheduled(self, now: float) -> None:
        due = [a for t, a in self._scheduled if t <= now]
        self._scheduled = [(t, a) for t, a in self._scheduled if t > now]
        for action in due:
            action()

    def _report(self) -> None:
        rng = self._rng
        # every random number is drawn every time, so one setting does not shift the others' streams
        drop = rng.random() < self.drop_probability
        ex, ey, eyaw = rng.gauss(0.0, 1.0), rng.gauss(0.0, 1.0), rng.gauss(0.0, 1.0)
        with self.world.lock:
            if self.advance_world:
                self.world.advance(self._clock())
            s = self.world.state()
            x, y, phi = s.x_p_m, s.y_p_m, s.phi_rad
        if drop:
            self.dropped += 1
            return
        if any(x0 <= x <= x1 and y0 <= y <= y1 for x0, y0, x1, y1 in self.dead_zones):
            self.dead_zones_sent += 1
            self._send(b"~*DeadZone`")
            return
        x += self.noise_xy_m * ex
        y += self.noise_xy_m * ey
        phi += self.noise_yaw_rad * eyaw
        angle, x_cm, y_cm = from_pose(x, y, phi, self.convention)
        try:
            z_cm = int(self.params["MarkHeight"]) / 10.0
        except ValueError:
            z_cm = 220.0
        marks = [MarkerPose(self.marker_id + k, angle, x_cm, y_cm, z_cm) for k in range(self.markers)]
        self.reports_sent += 1
        self._send(encode_report(marks, self.layout, self.mode))

    # ------------------------------------------------------------------ output

    def _send(self, frame: bytes) -> None:
        with self._lock:
            split = self._partial > 0
            if split:
                self._partial -= 1
        if not split or len(frame) < 4:
            self._write(frame)
            return
        cuts = sorted(self._rng.sample(range(1, len(frame)), self._rng.randint(1, 3)))
        for a, b in zip([0, *cuts], [*cuts, len(frame)], strict=True):
            self._write(frame[a:b])
            time.sleep(0.002)

    def _write(self, data: bytes) -> None:
        with self._lock:
            if self._clock() < self._silent_until:
                return
        deadline = time.monotonic() + _WRITE_PATIENCE_S
        while data and not self.port.closed:
            n = self.port.write(data)
            data = data[n:]
            if data:
                if time.monotonic() > deadline:
                    self.overrun_bytes += len(data)
                    return
                time.sleep(0.001)
