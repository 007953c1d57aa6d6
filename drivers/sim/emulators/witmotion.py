"""A WitMotion WT901 emulator on a pseudo-terminal, fed from the simulated world.

A thread sends, at the device's output rate, the packets of one output cycle in the device's order:
0x51 acceleration, 0x52 angular rate, 0x53 angle (and 0x59 quaternion with ``send_quaternion``),
in the device's axes (``z_sign``, ``yaw_offset_rad``: the mounting the driver must undo).

What it measures, like ``wmr.drivers.sim.fake.imu``: the gyro sees the body's TRUE yaw rate
(``PlantState.yaw_rate_radps``, which the encoders do not see under slip) + bias + noise, with the
bias in the body frame (so the driver's gyro_z = true yaw rate + ``gyro_bias_radps``); yaw = the
true heading (wrapped) + noise; acceleration forward = finite difference of ``forward_mps`` between
cycles, lateral = forward * yaw rate, z = +g.

It answers configuration writes ``FF AA reg lo hi``: the key (unlock), the output rate register
(changes its rate; "once" sends one cycle, "none" stops), the baud register (recorded) and save
(counted). With ``require_unlock`` (newer firmware) writes before an unlock are refused and counted.

Fault injection: ``inject_silence(seconds)``, ``inject_garbage(n_bytes, seed)``,
``corrupt_checksum_probability`` (per packet) and ``split_packets`` (each cycle's bytes go out in
several writes cut at random places, with a short pause between them).
"""

from __future__ import annotations

import math
import random
import threading
import time
from collections.abc import Callable

from wmr.drivers.sim.emulators.pty import PtyPort
from wmr.drivers.sim.emulators.thread import EmulatorThread
from wmr.drivers.sim.world import SimWorld
from wmr.drivers.witmotion import protocol as wp
from wmr.drivers.witmotion.driver import Matrix, Mounting, euler_to_matrix, matrix_to_euler

_IDLE_S = 0.005  # longest sleep: configuration writes are read at least this often


def matrix_to_quaternion(m: Matrix) -> tuple[float, float, float, float]:
    """(w, x, y, z) of a rotation matrix, w >= 0."""
    tr = m[0] + m[4] + m[8]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (m[7] - m[5]) / s, (m[2] - m[6]) / s, (m[3] - m[1]) / s)
    elif m[0] > m[4] and m[0] > m[8]:
        s = 2.0 * math.sqrt(1.0 + m[0] - m[4] - m[8])
        q = ((m[7] - m[5]) / s, 0.25 * s, (m[1] + m[3]) / s, (m[2] + m[6]) / s)
    elif m[4] > m[8]:
        s = 2.0 * math.sqrt(1.0 + m[4] - m[0] - m[8])
        q = ((m[2] - m[6]) / s, (m[1] + m[3]) / s, 0.25 * s, (m[5] + m[7]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m[8] - m[0] - m[4])
        q = ((m[3] - m[1]) / s, (m[2] + m[6]) / s, (m[5] + m[7]) / s, 0.25 * s)
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


class WitMotionEmulator(EmulatorThread):
    """A WT901 on ``path`` (a pty slave), measuring the robot of ``world``. Use as a context manager
    or call ``start()`` / ``stop()``."""

    # Keyword parameters, one a knob (a signature: alike in shape to other emulators', not logic).
    def __init__(
        self,
        world: SimWorld,
        *,
        rate_hz: float = 200.0,
        gyro_bias_radps: float = 0.0,
        gyro_noise_radps: float = 0.0,
        accel_noise_mps2: float = 0.0,
        yaw_noise_rad: float = 0.0,
        seed: int = 0,
        z_sign: int = 1,
        yaw_offset_rad: float = 0.0,
        send_quaternion: bool = False,
        temperature_c: float = 25.0,
        version: int = 0,
        require_unlock: bool = True,
        corrupt_checksum_probability: float = 0.0,
        split_packets: bool = False,
        advance_world: bool = True,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (math.isfinite(rate_hz) and rate_hz >= 0.0):
            raise ValueError(f"rate_hz must be finite and >= 0, got {rate_hz!r}")
        super().__init__()
        self.world = world
        self.mounting = Mounting(z_sign, yaw_offset_rad)
        self.gyro_bias_radps = gyro_bias_radps
        self.gyro_noise_radps = gyro_noise_radps
        self.accel_noise_mps2 = accel_noise_mps2
        self.yaw_noise_rad = yaw_noise_rad
        self.send_quaternion = send_quaternion
        self.temperature_c = temperature_c
        self.version = version
        self.require_unlock = require_unlock
        self.corrupt_checksum_probability = corrupt_checksum_probability  # may be changed while running
        self.split_packets = split_packets  # may be changed while running
        self.advance_world = advance_world
        self._clock = clock
        self._rng = random.Random(seed)
        self.port = PtyPort()
        self.path = self.port.path
        self._lock = threading.Lock()
        self._rate_hz = float(rate_hz)
        self._once = False
        self._silence_until = -math.inf
        self._garbage = bytearray()
        self._config = wp.ConfigDecoder()
        self._prev: tuple[float, float] | None = None  # (time, forward velocity) of the last cycle
        # Counters (written by the emulator thread).
        self.cycles = 0  # output cycles measured (sent or silenced)
        self.cycles_sent = 0
        self.packets_sent = 0
        self.bytes_lost = 0  # the pty was full (nobody reading)
        self.corrupted = 0
        self.garbage_sent = 0
        self.unlocked = False
        self.config_writes: list[wp.ConfigWrite] = []
        self.rejected_writes = 0
        self.saves = 0
        self.baud_code: int | None = None
        self.last_truth: tuple[float, float, float] | None = None  # (time, yaw rate, yaw) last measured

    # ------------------------------------------------------------------ lifecycle

    thread_name = "witmotion-emulator"

    def _after_stop(self) -> None:
        """Once the thread has stopped: close the pty (the driver then sees an error on its port)."""
        self.port.close()

    @property
    def rate_hz(self) -> float:
        """The output rate now (0 = no output), as set at construction or by a configuration write."""
        return self._rate_hz

    # ------------------------------------------------------------------ fault injection

    def inject_silence(self, seconds: float) -> None:
        """Send nothing for this long from now (cycles are still measured)."""
        with self._lock:
            self._silence_until = self._clock() + seconds

    def inject_garbage(self, n_bytes: int, seed: int | None = None) -> bytes:
        """Send n random bytes before the next cycle; returns them."""
        rng = random.Random(seed) if seed is not None else self._rng
        with self._lock:
            junk = bytes(rng.getrandbits(8) for _ in range(n_bytes))
            self._garbage += junk
        return junk

    # ------------------------------------------------------------------ thread

    def _run(self) -> None:
        next_t = self._clock()
        last_rate = self._rate_hz
        while not self._stop.is_set():
            self._read_config()
            now = self._clock()
            rate = self._rate_hz
            if rate != last_rate and rate > 0.0:  # a new rate applies from the next period
                next_t = min(next_t, now + 1.0 / rate)
            last_rate = rate
            if rate <= 0.0:
                if self._once:
                    self._once = False
                    self._cycle(now)
                self._stop.wait(_IDLE_S)
                next_t = now
                continue
            if now < next_t:
                self._stop.wait(min(next_t - now, _IDLE_S))
                continue
            next_t += 1.0 / rate
            if next_t < now:  # late (stalled): re-phase, no burst
                next_t = now + 1.0 / rate
            self._cycle(now)

    def _read_config(self) -> None:
        data = self.port.read(0.0)
        if not data:
            return
        for w in self._config.feed(data):
            self.config_writes.append(w)
            if w.register == wp.REG_KEY:
                self.unlocked = w.value == wp.KEY_UNLOCK
                continue
            if self.require_unlock and not self.unlocked:
                self.rejected_writes += 1
                continue
            if w.register == wp.REG_RRATE:
                hz = wp.rate_from_code(w.value)
                if hz is None:
                    self.rejected_writes += 1
                    continue
                self._once = w.value == wp.RATE_ONCE
                self._rate_hz = hz
            elif w.register == wp.REG_BAUD:
                self.baud_code = w.value
            elif w.register == wp.REG_SAVE:
                self.saves += 1

    def _cycle(self, now: float) -> None:
        self.cycles += 1
        frames = self._measure(now)
        with self._lock:
            if now < self._silence_until:
                return
            junk = bytes(self._garbage)
            self._garbage.clear()
        p_bad = self.corrupt_checksum_probability
        if p_bad > 0.0:
            for k, f in enumerate(frames):
                if self._rng.random() < p_bad:
                    frames[k] = f[:-1] + bytes((f[-1] ^ 0xFF,))
                    self.corrupted += 1
        data = junk + b"".join(frames)
        self.garbage_sent += len(junk)
        self.packets_sent += len(frames)
        self.cycles_sent += 1
        if self.split_packets and len(data) > 1:
            cuts = sorted(self._rng.sample(range(1, len(data)), min(3, len(data) - 1)))
            pieces = [data[a:b] for a, b in zip([0, *cuts], [*cuts, len(data)], strict=True)]
            for k, piece in enumerate(pieces):
                if k:
                    time.sleep(0.0002)
                self._write(piece)
        else:
            self._write(data)

    def _write(self, data: bytes) -> None:
        sent = self.port.write(data)
        self.bytes_lost += len(data) - sent

    def _measure(self, now: float) -> list[bytes]:
        """The frames of one output cycle, measured now."""
        with self.world.lock:
            if self.advance_world:
                self.world.advance(now)
            s = self.world.state()
        gauss = self._rng.gauss
        fwd, r = s.forward_mps, s.yaw_rate_radps
        a_fwd = 0.0
        if self._prev is not None and now > self._prev[0]:
            a_fwd = (fwd - self._prev[1]) / (now - self._prev[0])
        self._prev = (now, fwd)
        an, gn, b = self.accel_noise_mps2, self.gyro_noise_radps, self.gyro_bias_radps
        mount = self.mounting
        ax, ay, az = mount.to_device(
            a_fwd + gauss(0.0, an), fwd * r + gauss(0.0, an), wp.GRAVITY_MPS2 + gauss(0.0, an)
        )
        wx, wy, wz = mount.to_device(b + gauss(0.0, gn), b + gauss(0.0, gn), r + b + gauss(0.0, gn))
        yaw = _wrap(s.phi_rad + gauss(0.0, self.yaw_noise_rad))
        r_wd = mount.device_attitude(euler_to_matrix(0.0, 0.0, yaw))
        roll_d, pitch_d, yaw_d = matrix_to_euler(r_wd)
        t = self.temperature_c
        packets: list[wp.Measurement] = [
            wp.Acceleration(ax, ay, az, t),
            wp.AngularRate(wx, wy, wz, t),
            wp.Angle(roll_d, pitch_d, yaw_d, self.version),
        ]
        if self.send_quaternion:
            packets.append(wp.Quaternion(*matrix_to_quaternion(r_wd)))
        self.last_truth = (now, r, _wrap(s.phi_rad))
        return [wp.encode(p) for p in packets]
