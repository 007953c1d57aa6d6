"""Two CiA 402 wheel drives on a python-can bus, moving the simulated robot (a thread of their own).

Each emulated drive has an object dictionary subset (the objects of drivers/cia402/protocol.py,
PDO communication and mapping, heartbeats, rated torque, error register), answers expedited SDO
(aborts for unknown objects and sub-indices, read-only, wrong length, mapping a valid PDO, values
out of range), obeys NMT (boot-up heartbeat on start and on every reset), produces its heartbeat,
runs the power state machine and supervises the master's heartbeat (0x1016: armed by the first
heartbeat received after it is set, as CiA 301 says; silent longer than the consumer time -> EMCY
0x8130, fault, zero torque).

On SYNC it applies the synchronous RPDOs received since the last SYNC (as a drive does), advances
the world to its own clock (``clock() - start``) under ``world.lock``, applies the target torques
(zero unless *operation enabled*) and sends the TPDOs mapped with transmission type 1..240 from the
world's wheel angles and rates. Event-driven TPDOs (0xFE/0xFF) are not sent. The defaults differ on
purpose from the driver's mapping (TPDO1 = statusword only, TPDO3 on, event-driven TPDO1/2) so a test
sees the driver's configuration in ``od_value``.

Fault injection: ``inject_silence`` (deaf and mute for a while: no heartbeat, no answers; the
consumer heartbeat keeps running), ``inject_emcy`` (EMCY and fault; a fault reset clears it),
``set_fault`` (a fault a reset cannot clear until ``clear()``), ``inject_garbage`` (frames of the
wrong length on the drives' COB-IDs), ``drop_pdo_probability`` (TPDOs lost, seeded).
"""

from __future__ import annotations

import contextlib
import math
import random
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import can
from wmr.drivers.cia402 import protocol as p
from wmr.drivers.cia402.protocol import PowerState as PS
from wmr.drivers.sim.emulators.thread import EmulatorThread
from wmr.drivers.sim.world import SimWorld

Key = tuple[int, int]

NO_OBJECT, NO_SUB, READ_ONLY, WRITE_ONLY = 0x06020000, 0x06090011, 0x06010002, 0x06010001
LENGTH_HIGH, LENGTH_LOW, RANGE, NOT_MAPPABLE = 0x06070012, 0x06070013, 0x06090030, 0x06040041
TOO_LONG, MAP_INCOMPATIBLE, DEVICE_STATE = 0x06040042, 0x06040043, 0x08000022


def statusword_for(state: PS, extra: int = p.SW_REMOTE) -> int:
    """A device's statusword in a state (bit 4 voltage enabled where the power stage is on)."""
    base = {PS.NOT_READY: 0x00, PS.SWITCH_ON_DISABLED: 0x40, PS.READY_TO_SWITCH_ON: 0x31,
            PS.SWITCHED_ON: 0x33, PS.OPERATION_ENABLED: 0x37, PS.QUICK_STOP_ACTIVE: 0x17,
            PS.FAULT_REACTION_ACTIVE: 0x0F, PS.FAULT: 0x08, PS.UNKNOWN: 0x00}[state]  # fmt: skip
    return base | extra


def transition(state: PS, cw: int, last_cw: int, *, can_reset: bool = True) -> PS:
    """The device's power state after the controlword ``cw`` (``last_cw`` for the reset edge)."""
    if state == PS.FAULT:
        return PS.SWITCH_ON_DISABLED if cw & 0x80 and not last_cw & 0x80 and can_reset else PS.FAULT
    if state in (PS.NOT_READY, PS.FAULT_REACTION_ACTIVE, PS.UNKNOWN) or cw & 0x80:
        return state
    if cw & 0x02 == 0:  # disable voltage
        return PS.SWITCH_ON_DISABLED
    if cw & 0x04 == 0:  # quick stop (this drive stays in quick stop active: option codes 5-8)
        stopping = state in (PS.OPERATION_ENABLED, PS.QUICK_STOP_ACTIVE)
        return PS.QUICK_STOP_ACTIVE if stopping else PS.SWITCH_ON_DISABLED
    if state == PS.QUICK_STOP_ACTIVE:
        return PS.OPERATION_ENABLED if cw & 0x0F == 0x0F else state  # transition 16
    if cw & 0x07 == 0x06:  # shutdown
        return PS.READY_TO_SWITCH_ON
    if state == PS.SWITCH_ON_DISABLED:
        return state  # only shutdown leaves it
    return PS.OPERATION_ENABLED if cw & 0x0F == 0x0F else PS.SWITCHED_ON  # switch on / enable operation


def error_register(code: int) -> int:
    """0x1001 for an error code: generic, plus current/voltage/temperature/communication bits."""
    extra = {0x2: 0x02, 0x3: 0x04, 0x4: 0x08, 0x8: 0x10}.get(code >> 12, 0x80 if code >> 8 == 0xFF else 0)
    return 0x01 | extra if code else 0


@dataclass(slots=True)
class _Entry:
    value: int
    size: int  # bytes
    signed: bool = False
    access: str = "rw"  # "ro", "rw" or "wo"
    mappable: bool = False

    def raw(self) -> bytes:
        return (self.value & ((1 << 8 * self.size) - 1)).to_bytes(self.size, "little")


def default_od(node: int, rated_mNm: int, heartbeat_ms: int) -> dict[Key, _Entry]:
    od: dict[Key, _Entry] = {}

    def put(
        idx: int, sub: int, value: int, size: int, signed: bool = False, access: str = "rw", m: bool = False
    ) -> None:
        od[(idx, sub)] = _Entry(value, size, signed, access, m)

    put(0x1000, 0, 0x0002_0192, 4, access="ro")  # device type: CiA 402, servo
    put(0x1001, 0, 0, 1, access="ro")
    put(0x1016, 0, 1, 1, access="ro")
    put(0x1016, 1, 0, 4)
    put(0x1017, 0, heartbeat_ms, 2)
    for n in range(1, 5):
        for comm, kind, valid in ((0x1400, "rpdo", n == 1), (0x1800, "tpdo", n <= 3)):
            c = comm + n - 1
            put(c, 0, 2, 1, access="ro")
            put(c, 1, p.pdo_cob_id(kind, n, node) | (0 if valid else p.PDO_INVALID), 4)
            put(c, 2, 1 if c == 0x1802 else 0xFF, 1)
            for sub in range(9):
                put(c + 0x200, sub, 0, 1 if sub == 0 else 4)
    for mapping, entry in ((0x1600, (0x6040, 0, 16)), (0x1A00, (0x6041, 0, 16)), (0x1A02, (0x6061, 0, 8))):
        od[(mapping, 0)].value, od[(mapping, 1)].value = 1, p.map_entry(*entry)
    put(0x603F, 0, 0, 2, access="ro", m=True)
    put(0x6040, 0, 0, 2, m=True)
    put(0x6041, 0, statusword_for(PS.SWITCH_ON_DISABLED), 2, access="ro", m=True)
    put(0x6060, 0, 0, 1, signed=True, m=True)
    put(0x6061, 0, 0, 1, signed=True, access="ro", m=True)
    put(0x6064, 0, 0, 4, signed=True, access="ro", m=True)
    put(0x606C, 0, 0, 4, signed=True, access="ro", m=True)
    put(0x6071, 0, 0, 2, signed=True, m=True)
    put(0x6076, 0, rated_mNm, 4)
    put(0x605A, 0, 2, 2, signed=True)  # quick stop option code: ramp (0x6085), then switch on disabled
    put(0x605E, 0, 0, 2, signed=True)  # fault reaction option code: 0 = power stage off (coast)
    put(0x6085, 0, 0, 4)  # quick stop deceleration, 0x606C units/s (0: the drive's fastest ramp)
    put(0x6072, 0, 2000, 2)  # max torque, per mille of rated
    put(0x6077, 0, 0, 2, signed=True, access="ro", m=True)
    put(0x6502, 0, 1 << 9, 4, access="ro")  # supported drive modes: CST
    return od


@dataclass(slots=True)
class _Drive:
    node_id: int
    sign: int
    od: dict[Key, _Entry]
    nmt: int = p.HB_PRE_OPERATIONAL
    power: PS = PS.SWITCH_ON_DISABLED
    last_cw: int = 0
    persistent: int = 0  # a fault code a reset cannot clear (set_fault)
    consumer_last_s: float | None = None  # None: the consumer heartbeat is not armed
    next_hb_s: float = 0.0
    pending: dict[int, bytes] = field(default_factory=dict)  # synchronous RPDOs, applied at SYNC

    def get(self, idx: int, sub: int = 0) -> int:
        return self.od[(idx, sub)].value


class Cia402DriveEmulator(EmulatorThread):
    """Two CiA 402 drives (right = node_ids[0], left = node_ids[1]) moving a SimWorld."""

    def __init__(
        self,
        world: SimWorld,
        *,
        interface: str = "virtual",
        channel: str = "wmr-can",
        node_ids: tuple[int, int] = (1, 2),
        master_node_id: int = 127,
        rated_torque_mNm: int = 10_000,
        counts_per_rev: int = 16384,
        gear_ratio: float = 1.0,
        velocity_units_per_rev_per_s: float = 0.0,
        signs: tuple[int, int] = (1, -1),
        heartbeat_ms: int = 20,
        seed: int = 0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__()
        self.world = world
        self.interface, self.channel = interface, channel
        self.node_ids = node_ids
        self.master_node_id = master_node_id
        self.rated_torque_mNm, self.heartbeat_ms = rated_torque_mNm, heartbeat_ms
        self.counts_per_rev, self.gear_ratio = counts_per_rev, gear_ratio
        self.units_per_rev_per_s = velocity_units_per_rev_per_s or float(counts_per_rev)
        self.drop_pdo_probability = 0.0
        self.sync_count = 0
        self.malformed = 0  # frames to us the emulator could not parse
        self.dropped_pdos = 0
        self.emcy_log: list[tuple[int, int]] = []  # (node, code) of every EMCY raised
        self._clock = clock
        self._rng = random.Random(seed)
        self._lock = threading.RLock()
        self._drives = {n: _Drive(n, s, self._defaults(n)) for n, s in zip(node_ids, signs, strict=True)}
        self._silent_until = -math.inf
        self._garbage: deque[p.Frame] = deque()
        self._bus: can.BusABC | None = None
        self._t0 = 0.0

    # ------------------------------------------------------------------ lifecycle

    thread_name = "cia402-emulator"

    def _before_start(self) -> None:
        self._bus = can.Bus(interface=self.interface, channel=self.channel, receive_own_messages=False)
        self._t0 = self._clock()
        with self._lock:
            for d in self._drives.values():
                self._boot(d, 0.0, full=True)

    def _after_stop(self) -> None:
        """Once the thread has stopped: power the drives off (zero torque) and shut the bus down."""
        with self._lock:
            for d in self._drives.values():
                d.power = PS.SWITCH_ON_DISABLED
            with self.world.lock:
                self.world.apply_torque(0.0, 0.0)
            bus, self._bus = self._bus, None
            if bus is not None:
                bus.shutdown()

    # ------------------------------------------------------------------ inspection and faults

    def now_s(self) -> float:
        return self._clock() - self._t0

    def od_value(self, node: int, idx: int, sub: int = 0) -> int:
        with self._lock:
            return self._drives[node].get(idx, sub)

    def power_state(self, node: int) -> PS:
        with self._lock:
            return self._drives[node].power

    def nmt_state(self, node: int) -> int:
        with self._lock:
            return self._drives[node].nmt

    def inject_silence(self, seconds: float) -> None:
        """Neither receive nor send for ``seconds`` (a cut cable or a hung CAN controller)."""
        with self._lock:
            self._silent_until = self.now_s() + seconds

    def inject_emcy(self, code: int, node: int | None = None) -> None:
        """Raise an error on a drive (default: the right one): EMCY, fault, zero torque."""
        with self._lock:
            self._enter_fault(self._drives[node or self.node_ids[0]], code, self.now_s())

    def set_fault(self, code: int = 0x2310, node: int | None = None) -> None:
        """A fault that stays (fault reset refused) until ``clear()``."""
        with self._lock:
            d = self._drives[node or self.node_ids[0]]
            d.persistent = code
            self._enter_fault(d, code, self.now_s())

    def inject_garbage(self, n: int) -> None:
        """Queue n frames of the wrong length (or an unknown heartbeat state) on the drives' COB-IDs."""
        kinds = ((p.COB_TPDO1, 3), (p.COB_TPDO2, 7), (p.COB_HEARTBEAT, 2), (p.COB_EMCY, 4), (p.COB_SDO_TX, 5))
        with self._lock:
            for i in range(n):
                node = self.node_ids[i // 6 % 2]
                if i % 6 == 5:
                    self._garbage.append(p.Frame(p.COB_HEARTBEAT + node, b"\x33"))
                else:
                    base, length = kinds[i % 6]
                    self._garbage.append(p.Frame(base + node, bytes(range(0xA0, 0xA0 + length))))

    def clear(self) -> None:
        """End every injection (silence, lasting faults, PDO drops, queued garbage)."""
        with self._lock:
            self._silent_until = -math.inf
            self.drop_pdo_probability = 0.0
            self._garbage.clear()
            for d in self._drives.values():
                d.persistent = 0

    # ------------------------------------------------------------------ the thread

    def _run(self) -> None:
        bus = self._bus
        assert bus is not None
        while not self._stop.is_set():
            try:
                msg = bus.recv(timeout=0.001)
            except can.CanError:
                return  # the bus was shut down
            with self._lock:
                now = self.now_s()
                if msg is not None and now >= self._silent_until:
                    self._on_frame(msg, now)
                self._timers(now)

    def _silent(self, now: float) -> bool:
        return now < self._silent_until

    def _send(self, frame: p.Frame) -> None:
        if self._bus is None or self._silent(self.now_s()):
            return
        with contextlib.suppress(can.CanError):  # a drive does not care whether anybody listens
            self._bus.send(can.Message(arbitration_id=frame.cob_id, data=frame.data, is_extended_id=False))

    def _timers(self, now: float) -> None:
        self._brakes_done(now)
        for d in self._drives.values():
            period = d.get(0x1017) / 1000.0
            if period > 0.0 and now >= d.next_hb_s:
                d.next_hb_s = d.next_hb_s + period if d.next_hb_s + period > now else now + period
                self._send(p.heartbeat(d.node_id, d.nmt))
            ms = d.get(0x1016, 1) & 0xFFFF
            if d.consumer_last_s is not None and ms and now - d.consumer_last_s > ms / 1000.0:
                d.consumer_last_s = None
                self._enter_fault(d, 0x8130, now)
        while self._garbage and not self._silent(now):
            self._send(self._garbage.popleft())

    def _on_frame(self, msg: can.Message, now: float) -> None:
        if msg.is_error_frame or msg.is_extended_id or msg.is_remote_frame:
            return
        req = p.decode_request(msg.arbitration_id, bytes(msg.data), self._drives, self.master_node_id)
        if isinstance(req, p.SyncFrame):
            self._on_sync(now)
        elif isinstance(req, p.NmtCommand):
            for d in self._drives.values():
                if req.node in (0, d.node_id):
                    self._nmt(d, req.cmd, now)
        elif isinstance(req, p.Heartbeat):
            for d in self._drives.values():
                watch = d.get(0x1016, 1)
                if watch >> 16 & 0x7F == req.node and watch & 0xFFFF:
                    d.consumer_last_s = now
        elif isinstance(req, p.Rpdo):
            self._on_rpdo(self._drives[req.node], req, msg.arbitration_id, now)
        elif isinstance(req, p.Sdo):
            d = self._drives[req.node]
            if d.nmt != p.HB_STOPPED:
                self._on_sdo(d, req, now)
        elif isinstance(req, p.Malformed):
            self.malformed += 1

    # ------------------------------------------------------------------ NMT and the power stage

    def _defaults(self, node: int) -> dict[Key, _Entry]:
        return default_od(node, self.rated_torque_mNm, self.heartbeat_ms)

    def _boot(self, d: _Drive, now: float, *, full: bool) -> None:
        """Power-on / reset node (full) or reset communication: boot-up, then pre-operational."""
        self._leave_operational(d, now)
        fresh = self._defaults(d.node_id)
        if full:
            d.od, d.power, d.last_cw = fresh, PS.SWITCH_ON_DISABLED, 0
        else:
            d.od.update({k: v for k, v in fresh.items() if 0x1000 <= k[0] < 0x2000})
        d.nmt, d.consumer_last_s = p.HB_PRE_OPERATIONAL, None
        d.pending.clear()
        self._send(p.heartbeat(d.node_id, p.HB_BOOTUP))
        d.next_hb_s = now + d.get(0x1017) / 1000.0

    def _nmt(self, d: _Drive, cmd: int, now: float) -> None:
        if cmd == p.NMT_START:
            d.nmt = p.HB_OPERATIONAL
        elif cmd in (p.NMT_STOP, p.NMT_PRE_OPERATIONAL):
            self._leave_operational(d, now)
            d.nmt = p.HB_STOPPED if cmd == p.NMT_STOP else p.HB_PRE_OPERATIONAL
        else:
            self._boot(d, now, full=cmd == p.NMT_RESET_NODE)

    def _leave_operational(self, d: _Drive, now: float) -> None:
        """Losing operational while powered disables the power stage (no torque without PDOs)."""
        d.pending.clear()
        if d.nmt == p.HB_OPERATIONAL and d.power in (PS.OPERATION_ENABLED, PS.QUICK_STOP_ACTIVE):
            d.power = PS.SWITCH_ON_DISABLED
            self._apply_torques(now)

    def _controlword(self, d: _Drive, cw: int, now: float) -> None:
        old = d.power
        d.power = transition(old, cw, d.last_cw, can_reset=not d.persistent)
        d.last_cw = cw
        if old == PS.FAULT and d.power != PS.FAULT:
            d.od[(0x603F, 0)].value = d.od[(0x1001, 0)].value = 0
            self._send(p.emcy(d.node_id, 0x0000, 0))  # error reset
        if d.power == PS.QUICK_STOP_ACTIVE and old == PS.OPERATION_ENABLED:
            if d.get(0x605A) in (0, 3, 4, 7, 8):  # 0: disable drive; 3/4, 7/8 (current/voltage limit):
                d.power = PS.SWITCH_ON_DISABLED  # not emulated: treated as torque off
            else:
                self._brake(d, now)
        elif d.power not in (PS.QUICK_STOP_ACTIVE, PS.FAULT_REACTION_ACTIVE):
            self._release(d)
        if old == PS.OPERATION_ENABLED and d.power != PS.OPERATION_ENABLED:
            self._apply_torques(now)

    def _enter_fault(self, d: _Drive, code: int, now: float) -> None:
        """A fault: with fault reaction 0x605E = 2 an enabled drive first decelerates on its quick stop
        ramp (FAULT REACTION ACTIVE), then enters FAULT at standstill; else the power stage goes off."""
        powered = d.power in (PS.OPERATION_ENABLED, PS.QUICK_STOP_ACTIVE)
        if powered and d.get(0x605E) == 2:
            d.power = PS.FAULT_REACTION_ACTIVE
            self._brake(d, now)
        else:
            d.power = PS.FAULT
            self._release(d)
        register = error_register(code)
        d.od[(0x603F, 0)].value, d.od[(0x1001, 0)].value = code, register
        self.emcy_log.append((d.node_id, code))
        self._apply_torques(now)
        self._send(p.emcy(d.node_id, code, register))

    # ------------------------------------------------------------------ the drive's own quick stop

    def _wheel(self, d: _Drive) -> int:
        return self.node_ids.index(d.node_id)

    def _brake(self, d: _Drive, now: float) -> None:
        """Decelerate the wheel on the quick stop ramp (0x6085) within the max torque (0x6072): the
        world runs the ramp in its own time, so it does not depend on the master's SYNCs."""
        decel_units = d.get(0x6085)
        # 0x606C units/s^2 -> motor rev/s^2 -> wheel rad/s^2; 0 = the fastest ramp the torque allows
        decel = decel_units / self.units_per_rev_per_s / self.gear_ratio * 2.0 * math.pi or 1e3
        limit = d.get(0x6072) / 1000.0 * p.permille_to_torque(1000, d.get(0x6076), self.gear_ratio)
        with self.world.lock:
            self.world.advance(now)
            self.world.quick_stop(self._wheel(d), decel, limit)

    def _release(self, d: _Drive) -> None:
        with self.world.lock:
            self.world.release(self._wheel(d))

    def _brakes_done(self, now: float) -> None:
        """At standstill: quick stop (option 1, 2) -> switch on disabled; fault reaction -> fault."""
        for d in self._drives.values():
            if d.power in (PS.QUICK_STOP_ACTIVE, PS.FAULT_REACTION_ACTIVE):
                with self.world.lock:
                    self.world.advance(now)
                    done = self.world.stopped_by_drive(self._wheel(d))
                if not done:
                    continue
                if d.power == PS.FAULT_REACTION_ACTIVE:
                    d.power = PS.FAULT
                elif d.get(0x605A) in (1, 2):
                    d.power = PS.SWITCH_ON_DISABLED
                else:
                    continue  # option codes 5, 6: stay in quick stop active, holding
                self._release(d)

    def _apply_torques(self, now: float) -> None:
        """Advance the world to now with the torques held, then hold the drives' torques from now."""
        taus = []
        for node in self.node_ids:
            d = self._drives[node]
            permille = d.get(0x6071) if d.power == PS.OPERATION_ENABLED else 0
            d.od[(0x6077, 0)].value = permille
            taus.append(d.sign * p.permille_to_torque(permille, d.get(0x6076), self.gear_ratio))
        with self.world.lock:
            self.world.advance(now)
            self.world.apply_torque(taus[0], taus[1])

    # ------------------------------------------------------------------ PDOs

    def _on_rpdo(self, d: _Drive, req: p.Rpdo, cob_id: int, now: float) -> None:
        comm = 0x1400 + req.n - 1
        if d.nmt != p.HB_OPERATIONAL or d.get(comm, 1) & p.PDO_INVALID or d.get(comm, 1) & 0x7FF != cob_id:
            return
        if d.get(comm, 2) <= 240:
            d.pending[req.n] = req.data  # synchronous: takes effect at the next SYNC
        else:
            self._apply_rpdo(d, req.n, req.data, now)

    def _apply_rpdo(self, d: _Drive, n: int, data: bytes, now: float) -> None:
        mapping = 0x1600 + n - 1
        entries = [d.get(mapping, i) for i in range(1, d.get(mapping, 0) + 1)]
        if len(data) < sum(e & 0xFF for e in entries) // 8:
            self._send(p.emcy(d.node_id, 0x8210, error_register(0x8210)))  # PDO length error
            return
        offset = 0
        for e in entries:
            entry = d.od[(e >> 16, e >> 8 & 0xFF)]
            entry.value = int.from_bytes(data[offset : offset + entry.size], "little", signed=entry.signed)
            offset += entry.size
            if e >> 16 == 0x6040:
                self._controlword(d, entry.value, now)

    def _on_sync(self, now: float) -> None:
        self.sync_count += 1
        for d in self._drives.values():
            if d.nmt == p.HB_OPERATIONAL:
                for n in sorted(d.pending):
                    self._apply_rpdo(d, n, d.pending[n], now)
            d.pending.clear()
        self._apply_torques(now)
        with self.world.lock:
            s = self.world.state()
        for node, psi, rate in zip(
            self.node_ids, (s.psi_r_rad, s.psi_l_rad), (s.psi_r_dot, s.psi_l_dot), strict=True
        ):
            d = self._drives[node]
            d.od[(0x6064, 0)].value = p.rad_to_counts(d.sign * psi, self.counts_per_rev, self.gear_ratio)
            d.od[(0x606C, 0)].value = p.radps_to_velocity(
                d.sign * rate, self.units_per_rev_per_s, self.gear_ratio
            )
            self._refresh(d)
            if d.nmt == p.HB_OPERATIONAL:
                self._send_tpdos(d)

    def _refresh(self, d: _Drive) -> None:
        d.od[(0x6041, 0)].value = statusword_for(d.power)
        d.od[(0x6061, 0)].value = d.get(0x6060)

    def _send_tpdos(self, d: _Drive) -> None:
        for n in range(1, 5):
            comm = 0x1800 + n - 1
            cob, tt, count = d.get(comm, 1), d.get(comm, 2), d.get(comm + 0x200, 0)
            if cob & p.PDO_INVALID or not 1 <= tt <= 240 or self.sync_count % tt or not count:
                continue
            mapped = (d.get(comm + 0x200, i) for i in range(1, count + 1))
            data = b"".join(d.od[(e >> 16, e >> 8 & 0xFF)].raw() for e in mapped)
            if self.drop_pdo_probability > 0.0 and self._rng.random() < self.drop_pdo_probability:
                self.dropped_pdos += 1
                continue
            self._send(p.Frame(cob & 0x7FF, data))

    # ------------------------------------------------------------------ SDO server

    def _on_sdo(self, d: _Drive, req: p.Sdo, now: float) -> None:
        key = (req.idx, req.sub)
        entry = d.od.get(key)
        if req.kind == "abort":
            return
        if entry is None:
            code = NO_SUB if any(k[0] == req.idx for k in d.od) else NO_OBJECT
            self._send(p.sdo_abort(d.node_id, req.idx, req.sub, code))
            return
        if req.kind == "upload":
            if entry.access == "wo":
                self._send(p.sdo_abort(d.node_id, req.idx, req.sub, WRITE_ONLY))
                return
            self._refresh(d)
            self._send(p.sdo_upload_reply(d.node_id, req.idx, req.sub, entry.raw()))
            return
        value = int.from_bytes(req.data, "little", signed=entry.signed)
        code = self._refuse(d, key, entry, req.data, value)
        if code:
            self._send(p.sdo_abort(d.node_id, req.idx, req.sub, code))
            return
        entry.value = value
        if key == (0x6040, 0):
            self._controlword(d, value, now)
        elif key == (0x1016, 1):
            d.consumer_last_s = None  # armed again by the next heartbeat received
        elif key == (0x1017, 0):
            d.next_hb_s = now
        self._send(p.sdo_download_ok(d.node_id, req.idx, req.sub))

    def _refuse(self, d: _Drive, key: Key, entry: _Entry, data: bytes, value: int) -> int:
        """The abort code of a download, or 0 when it is accepted."""
        idx, sub = key
        if entry.access == "ro":
            return READ_ONLY
        if len(data) != entry.size:
            return LENGTH_HIGH if len(data) > entry.size else LENGTH_LOW
        if idx & 0xFFFC in (0x1400, 0x1800):  # PDO communication (0x1400-3, 0x1800-3)
            kind = "rpdo" if idx < 0x1800 else "tpdo"
            own = p.pdo_cob_id(kind, (idx & 0x3) + 1, d.node_id)
            if sub == 1 and (value & 0x3FFF_FFFF != own):
                return RANGE  # only the predefined connection set
            if sub == 2 and 240 < value < 252:
                return RANGE
            return 0
        if idx & 0xFFFC in (0x1600, 0x1A00):  # PDO mapping: only while the PDO is invalid
            if not d.get(idx - 0x200, 1) & p.PDO_INVALID:
                return DEVICE_STATE
            if sub != 0:
                return MAP_INCOMPATIBLE if d.get(idx, 0) else 0
            if value > 8:
                return RANGE
            bits = 0
            for i in range(1, value + 1):
                e = d.get(idx, i)
                target = d.od.get((e >> 16, e >> 8 & 0xFF))
                wrong_way = "ro" if idx < 0x1A00 else "wo"
                if (
                    target is None
                    or not target.mappable
                    or target.access == wrong_way
                    or target.size * 8 != e & 0xFF
                ):
                    return NOT_MAPPABLE
                bits += e & 0xFF
            return TOO_LONG if bits > 64 else 0
        if key == (0x6060, 0) and value not in (0, p.MODE_CST):
            return RANGE
        return 0
