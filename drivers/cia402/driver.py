"""Both wheel drives as CiA 402 slaves on CANopen: cyclic synchronous torque (CST) with SYNC'd PDOs.

Lifecycle (drivers/interfaces.py): ``open()`` brings communication up and blocks (bounded by
``startup_timeout_s``): NMT reset communication, wait for both boot-ups, configure by SDO
(heartbeats, PDO mapping, mode 10 = CST, consumer heartbeat watching us), read the rated torque,
NMT start, then the power state machine to *switched on* (fault reset first if needed): no torque.
``activate()`` enables operation with target torque 0 (bumpless); ``deactivate()`` sends torque 0,
then disable voltage or quick stop (``stop_mode``); ``close()`` deactivates, turns the drive's
consumer heartbeat off, leaves the drives pre-operational and shuts the bus down.

Per tick: ``poll(now_s)`` drains at most ``max_frames_per_poll`` frames with ``recv(timeout=0)``,
never blocks, and builds a WheelState once both drives' TPDO1 and TPDO2 of a SYNC are in (t_s is
that poll's now_s). ``write(now_s)`` is one transaction: RPDO1 (controlword, target torque) to
each drive, then SYNC (a drive applies synchronous RPDOs at the next SYNC, and answers it with its
TPDOs), and the master heartbeat when due. A send refused by the driver (ENOBUFS, queue full) is
counted in ``health.dropped`` and dropped: the loop never sees a CAN exception.

Faults (``fault``, latched until ``activate()`` succeeds after a fault reset): EMCY (code and
meaning), a drive in fault or leaving operation enabled (statusword), a heartbeat silent for
``heartbeat_timeout_s``, no PDO for ``pdo_timeout_s``, a boot-up or an NMT state other than
operational, CAN bus-off. A fault stops commanding torque at once: the faulted drive runs its fault
reaction and the other its quick stop (0x605A/0x605E = 2, ramp 0x6085, written at start-up);
``quick_stop()`` does the same for both (e-stop, touch). ``reset_fault()`` is the operator's reset.

Why not the ``canopen`` package (its Notifier thread, dropped error frames): docs/drivers.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import can
from wmr.drivers.can_socket import CanBusOptions, ReceiveDrops, open_can
from wmr.drivers.cia402 import protocol as p
from wmr.drivers.cia402.protocol import PowerState as PS
from wmr.drivers.cia402.settings import Cia402Settings
from wmr.drivers.errors import DriverError, DriverFault, DriverOpenError, DriverTimeout
from wmr.drivers.interfaces import WheelState
from wmr.drivers.lifecycle import DeviceDriver
from wmr.drivers.transport import TransportFactory

_CYCLE_S = 0.01  # blocking phases: how long one RPDO/SYNC cycle waits for both TPDO1


# Field declarations (alike in shape to other dataclasses, no logic).
@dataclass(slots=True)
class _Node:
    """What the master knows about one drive."""

    node_id: int
    sign: int
    side: str
    rated_mNm: int = 0
    state: PS = PS.UNKNOWN
    statusword: int = -1
    nmt: int = -1
    last_cw: int = p.CW_DISABLE_VOLTAGE
    raw_pos: int | None = None
    pos_counts: int = 0  # unwrapped
    torque: int = 0
    velocity: int = 0
    fresh1: bool = False  # TPDO1 / TPDO2 since the last WheelState
    fresh2: bool = False
    last_hb_s: float = -math.inf  # poll clock
    last_pdo_s: float = -math.inf
    hb_lost: bool = False
    booted: bool = False
    reconfigure: bool = False


class Cia402Drives(DeviceDriver[Cia402Settings]):
    """The right and left wheel drives on one CAN bus (WheelDrives)."""

    def __init__(self, settings: Cia402Settings, *, transports: TransportFactory | None = None) -> None:
        super().__init__("cia402", settings, transports)
        s = settings
        self.foreign_frames = 0  # frames of other nodes (ignored)
        self.rejected_commands = 0  # non-finite torques, sent as 0
        self.receive_buffer_bytes = 0  # the socket's effective SO_RCVBUF (0: no OS socket)
        self._rx_drops = ReceiveDrops(None)  # frames the kernel dropped, the receive buffer full
        self._nodes = (
            _Node(s.right_node_id, s.right_sign, "right"),
            _Node(s.left_node_id, s.left_sign, "left"),
        )
        self._by_id = {n.node_id: n for n in self._nodes}
        self._stop_target = PS.QUICK_STOP_ACTIVE if s.stop_mode == "quick_stop" else PS.SWITCH_ON_DISABLED
        self._upr = s.velocity_units_per_rev_per_s or float(s.counts_per_rev)
        self._bus: can.BusABC | None = None
        self._fault = ""
        self._cmd = (0.0, 0.0)
        self._latest: WheelState | None = None
        self._target = PS.SWITCHED_ON  # where write() steers the drives
        self._starting = False  # in a blocking phase: no latching, the sequence decides
        self._started = False  # NMT start sent
        self._rebase = False  # the next poll restarts the liveness clocks
        self._next_hb_s: float | None = None  # master heartbeat, poll clock
        self._hb_period_s = s.producer_heartbeat_ms / 1000.0

    # ------------------------------------------------------------------ WheelDrives

    @property
    def enabled(self) -> bool:
        return self._active and not self._fault and all(n.state == PS.OPERATION_ENABLED for n in self._nodes)

    @property
    def fault(self) -> str:
        return self._fault

    def latest(self) -> WheelState | None:
        return self._latest

    def command(self, tau_r_nm: float, tau_l_nm: float) -> None:
        if not self._active:
            return
        if not (math.isfinite(tau_r_nm) and math.isfinite(tau_l_nm)):
            self.rejected_commands += 1
            tau_r_nm = tau_r_nm if math.isfinite(tau_r_nm) else 0.0
            tau_l_nm = tau_l_nm if math.isfinite(tau_l_nm) else 0.0
        self._cmd = (tau_r_nm, tau_l_nm)

    def quick_stop(self) -> None:
        """Both drives to QUICK STOP ACTIVE from the next write: they ramp down on 0x6085 and switch
        themselves off at standstill (0x605A = 2). Never blocks."""
        self._active = False
        self._cmd = (0.0, 0.0)
        self._target = PS.QUICK_STOP_ACTIVE

    def reset_fault(self, now_s: float) -> str:
        """Fault reset (controlword bit 7 edge) up to *switched on* (no torque), bounded in time; the
        latched fault is cleared only once both drives are there and their heartbeats are back."""
        if not self._fault:
            return ""
        if self._bus is None:
            return "the CAN bus is closed"
        for n in self._nodes:  # (the poll clock restarts after a blocking phase: _rebase)
            if n.hb_lost or (not self._rebase and now_s - n.last_hb_s > self.settings.heartbeat_timeout_s):
                return f"no heartbeat from node {n.node_id} ({n.side})"
        self._starting = True
        try:
            self._reconfigure_rebooted()
            deadline = self._transports.monotonic() + min(self.settings.startup_timeout_s, 0.5)
            reset = self._drive_to(PS.SWITCHED_ON, deadline, True, False)
        except DriverError as exc:
            return f"fault reset failed: {exc}"
        finally:
            self._starting = False
            self._rebase = True  # the poll clock did not run while this blocked
        if not reset:
            states = ", ".join(f"node {n.node_id} ({n.side}) {n.state}" for n in self._nodes)
            return f"still faulted after a fault reset: {states}"
        self._fault = ""
        self._target = PS.SWITCHED_ON
        return ""

    @property
    def opened(self) -> bool:
        return self._bus is not None

    def open(self) -> None:
        if self._bus is not None:
            return
        s = self.settings
        options = CanBusOptions(self._filters(), s.error_frames, s.receive_buffer_bytes)
        try:
            opened = open_can(
                self._transports, s.interface, s.channel, options, owner=self.name, bitrate=s.bitrate
            )
        except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
            raise DriverOpenError(f"{self.name}: cannot open CAN {s.interface}:{s.channel}: {exc}") from exc
        self._bus = opened.bus
        self.receive_buffer_bytes = opened.receive_buffer_bytes
        self._rx_drops = ReceiveDrops(opened.socket)
        try:
            self._startup()
        except BaseException:
            self._shutdown_bus()
            raise

    def activate(self) -> None:
        if self._bus is None:
            raise DriverError(f"{self.name}: activate() before open()")
        if self._active and not self._fault:
            return
        self._starting = True
        try:
            self._reconfigure_rebooted()
            self._cmd = (0.0, 0.0)
            deadline = self._transports.monotonic() + self.settings.startup_timeout_s
            self._drive_to(PS.OPERATION_ENABLED, deadline, True, True)
        except DriverError as exc:
            self._target = self._stop_target
            self._fault = self._fault or str(exc)
            raise
        finally:
            self._starting = False
        self._fault = ""
        self._active = True
        self._target = PS.OPERATION_ENABLED
        self._rebase = True

    def _reconfigure_rebooted(self) -> None:
        for n in self._nodes:
            if n.reconfigure:  # the drive rebooted: its mapping and heartbeats are gone
                self._configure(n)
                self._send(p.nmt(p.NMT_START, n.node_id))
                n.reconfigure = False

    def deactivate(self) -> None:
        self._active = False
        self._cmd = (0.0, 0.0)
        if self._bus is None:
            return
        for n in self._nodes:  # torque 0 first, in the state the drive is in
            self._send(p.rpdo1(n.node_id, n.last_cw, 0))
        self._send(p.sync())
        self._starting = True
        try:
            deadline = self._transports.monotonic() + self.settings.sdo_timeout_s
            if not self._drive_to(self._stop_target, deadline, True, False):
                self.health.timeouts += 1
                self.health.last_error = "deactivate: the drives did not confirm the stop"
        finally:
            self._starting = False
        self._target = self._stop_target
        self._rebase = True

    def close(self) -> None:
        if self._bus is None:
            return
        try:
            self.deactivate()
            for n in self._nodes:  # so the drive does not fault when our heartbeat stops
                try:
                    self._sdo_write(n, p.SdoWrite(0x1016, 1, 0, 4), retries=0)
                except DriverError as exc:
                    self.health.last_error = str(exc)
                self._send(p.nmt(p.NMT_PRE_OPERATIONAL, n.node_id))
        finally:
            self._shutdown_bus()

    def poll(self, now_s: float) -> None:
        bus = self._bus
        if bus is None:
            return
        if self._rebase:
            for n in self._nodes:
                n.last_hb_s = n.last_pdo_s = now_s
            self._rebase = False
        for _ in range(self.settings.max_frames_per_poll):
            try:
                msg = bus.recv(timeout=0.0)
            except can.CanError as exc:
                self.health.errors += 1
                self.health.last_error = f"CAN receive failed: {exc}"
                break
            if msg is None:
                break
            self._handle(msg, now_s)
        lost = self._rx_drops.poll(now_s)
        if lost:  # the kernel's, not ours to see frame by frame: counted as dropped, named once
            self.health.dropped += lost
            self.health.last_error = f"CAN receive buffer full: {lost} frames dropped by the kernel"
        self._supervise(now_s)
        right, left = self._nodes
        if right.fresh1 and right.fresh2 and left.fresh1 and left.fresh2:
            self._latest = WheelState(now_s, *self._angles(), *self._rates(), *self._torques())
            for n in self._nodes:
                n.fresh1 = n.fresh2 = False

    def write(self, now_s: float) -> None:
        if self._bus is None:
            return
        for n, tau in zip(self._nodes, self._cmd, strict=True):
            permille = (
                p.torque_to_permille(n.sign * tau, n.rated_mNm, self.settings.gear_ratio)
                if self._active
                else 0
            )
            cw = n.last_cw if n.state == PS.UNKNOWN else p.next_controlword(n.state, self._target, n.last_cw)
            n.last_cw = cw
            self._send(p.rpdo1(n.node_id, cw, permille))
        self._send(p.sync())
        nxt = self._next_hb_s
        if nxt is None or now_s >= nxt:
            self._send(p.heartbeat(self.settings.master_node_id, p.HB_OPERATIONAL))
            nxt = now_s if nxt is None else nxt
            self._next_hb_s = (
                nxt + self._hb_period_s if nxt + self._hb_period_s > now_s else now_s + self._hb_period_s
            )

    # ------------------------------------------------------------------ decoding

    def _handle(self, msg: can.Message, now_s: float | None) -> p.Event | None:
        h = self.health
        if msg.is_error_frame:
            ef = p.decode_error_frame(msg.arbitration_id, bytes(msg.data))
            h.errors += 1
            h.last_error = ef.text
            if ef.bus_off:
                self._latch("CAN bus-off")
            return None
        if msg.is_extended_id or msg.is_remote_frame:
            self.foreign_frames += 1
            return None
        ev = p.decode(msg.arbitration_id, bytes(msg.data), self._by_id)
        if isinstance(ev, p.Foreign):
            self.foreign_frames += 1
            return ev
        if isinstance(ev, p.Malformed):
            h.malformed += 1
            return ev
        h.messages += 1
        if now_s is not None:
            h.last_rx_s = now_s
        n = self._by_id[ev.node]
        if isinstance(ev, p.Tpdo1):
            self._on_tpdo1(n, ev, now_s)
        elif isinstance(ev, p.Tpdo2):
            n.velocity, n.fresh2 = ev.velocity, True
            if now_s is not None:
                n.last_pdo_s = now_s
        elif isinstance(ev, p.Heartbeat):
            self._on_heartbeat(n, ev.state, now_s)
        elif isinstance(ev, p.Emcy) and ev.code != 0:  # 0x0000 = error reset: informational
            h.errors += 1
            h.last_error = f"node {n.node_id} ({n.side}): {ev.text}"
            if not self._starting:
                self._latch(h.last_error)
        return ev

    def _on_tpdo1(self, n: _Node, ev: p.Tpdo1, now_s: float | None) -> None:
        n.statusword, n.state, n.torque, n.fresh1 = (
            ev.statusword,
            p.power_state(ev.statusword),
            ev.torque,
            True,
        )
        n.pos_counts = (
            ev.position if n.raw_pos is None else n.pos_counts + p.wrap_i32(ev.position - n.raw_pos)
        )
        n.raw_pos = ev.position
        if now_s is not None:
            n.last_pdo_s = now_s
        if self._starting:
            return
        what = f"node {n.node_id} ({n.side})"
        if n.state in (PS.FAULT, PS.FAULT_REACTION_ACTIVE):
            self._latch(f"{what} in {n.state} (statusword 0x{ev.statusword:04X})")
        elif self._active and n.state != PS.OPERATION_ENABLED:
            self._latch(f"{what} left operation enabled: {n.state} (statusword 0x{ev.statusword:04X})")

    def _on_heartbeat(self, n: _Node, state: int, now_s: float | None) -> None:
        n.nmt, n.hb_lost = state, False
        if now_s is not None:
            n.last_hb_s = now_s
        if state == p.HB_BOOTUP:
            n.booted = True
            if self._started and not self._starting:
                n.reconfigure = True
                self._latch(f"node {n.node_id} ({n.side}) reset (boot-up message)")
        elif state != p.HB_OPERATIONAL and self._started and not self._starting:
            self._latch(f"node {n.node_id} ({n.side}) left operational (NMT {p.HEARTBEAT_STATES[state]})")

    def _supervise(self, now_s: float) -> None:
        s = self.settings
        for n in self._nodes:
            silent = now_s - n.last_hb_s
            if silent > s.heartbeat_timeout_s and not n.hb_lost:
                n.hb_lost = True
                self.health.timeouts += 1
                self._latch(
                    f"heartbeat lost from node {n.node_id} ({n.side}): silent for {silent * 1e3:.0f} ms"
                )
            if now_s - n.last_pdo_s > s.pdo_timeout_s:
                self._latch(f"no PDO from node {n.node_id} ({n.side}) for {s.pdo_timeout_s * 1e3:.0f} ms")

    def _latch(self, reason: str) -> None:
        if not self._fault:
            self._fault = reason
            self.health.last_error = reason
        self._active = False
        self._cmd = (0.0, 0.0)
        # A fault of one drive: that drive runs its fault reaction (0x605E), the other brakes with it.
        self._target = PS.QUICK_STOP_ACTIVE

    def _angles(self) -> tuple[float, float]:
        cpr, g = self.settings.counts_per_rev, self.settings.gear_ratio
        r, left = self._nodes
        return r.sign * p.counts_to_rad(r.pos_counts, cpr, g), left.sign * p.counts_to_rad(
            left.pos_counts, cpr, g
        )

    def _rates(self) -> tuple[float, float]:
        g = self.settings.gear_ratio
        r, left = self._nodes
        return r.sign * p.velocity_to_radps(r.velocity, self._upr, g), left.sign * p.velocity_to_radps(
            left.velocity, self._upr, g
        )

    def _torques(self) -> tuple[float, float]:
        g = self.settings.gear_ratio
        r, left = self._nodes
        return r.sign * p.permille_to_torque(r.torque, r.rated_mNm, g), left.sign * p.permille_to_torque(
            left.torque, left.rated_mNm, g
        )

    # ------------------------------------------------------------------ sending, start-up

    def _send(self, frame: p.Frame) -> bool:
        bus = self._bus
        if bus is None:
            return False
        try:
            bus.send(
                can.Message(arbitration_id=frame.cob_id, data=frame.data, is_extended_id=False), timeout=0.0
            )
        except can.CanError as exc:  # ENOBUFS (105): the TX queue is full; never raise in the loop
            self.health.dropped += 1
            self.health.last_error = f"CAN send failed (errno {exc.error_code}): {exc}"
            return False
        return True

    def _filters(self) -> list[dict[str, int | bool]]:
        bases = (p.COB_EMCY, p.COB_TPDO1, p.COB_TPDO2, p.COB_SDO_TX, p.COB_HEARTBEAT)
        ids = [b + n.node_id for n in self._nodes for b in bases]
        return [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids]

    def _shutdown_bus(self) -> None:
        bus, self._bus = self._bus, None
        self._active = self._started = False
        self._next_hb_s = None
        if bus is not None:
            try:
                bus.shutdown()
            except (can.CanError, OSError) as exc:
                self.health.last_error = f"CAN shutdown: {exc}"

    def _startup(self) -> None:
        s = self.settings
        deadline = self._transports.monotonic() + s.startup_timeout_s
        self._starting = True
        try:
            for n in self._nodes:
                n.booted = False
                self._send(p.nmt(p.NMT_RESET_COMMUNICATION, n.node_id))
            if not self._pump(deadline, lambda ev: all(n.booted for n in self._nodes)):
                missing = [n.node_id for n in self._nodes if not n.booted]
                self.health.timeouts += 1
                raise DriverTimeout(
                    f"{self.name}: no boot-up from node(s) {missing} after NMT reset communication"
                )
            for n in self._nodes:
                self._configure(n)
            for n in self._nodes:
                n.state, n.last_cw = PS.UNKNOWN, p.CW_DISABLE_VOLTAGE
                self._send(p.nmt(p.NMT_START, n.node_id))
            self._started = True
            self._drive_to(PS.SWITCHED_ON, deadline, False, True)
            for n in self._nodes:
                mode = int.from_bytes(self._sdo_read(n, 0x6061, 0), "little", signed=True)
                if mode != p.MODE_CST:
                    raise DriverOpenError(
                        f"{self.name}: node {n.node_id} runs mode {mode} (0x6061), not 10 (CST)"
                    )
        finally:
            self._starting = False
        self._target = PS.SWITCHED_ON
        self._rebase = True
        for n in self._nodes:
            n.fresh1 = n.fresh2 = False

    def _configure(self, n: _Node) -> None:
        s = self.settings
        decel = p.radps_to_velocity(s.quick_stop_decel_radps2, self._upr, s.gear_ratio)  # per s, per s
        for w in p.configuration_writes(
            n.node_id, s.master_node_id, s.producer_heartbeat_ms, s.consumer_heartbeat_ms, decel
        ):
            self._sdo_write(n, w)
        n.rated_mNm = s.rated_torque_mNm or int.from_bytes(self._sdo_read(n, 0x6076, 0), "little")
        if n.rated_mNm <= 0:
            raise DriverOpenError(f"{self.name}: node {n.node_id} reports rated torque 0 (0x6076)")

    def _drive_to(self, target: PS, deadline: float, heartbeat: bool, raise_on_timeout: bool) -> bool:
        """RPDO/SYNC cycles until both drives report ``target`` (fresh statuswords only)."""
        for n in self._nodes:
            n.state = PS.UNKNOWN
        next_hb = self._transports.monotonic()
        while True:
            if all(p.reached(n.state, target) for n in self._nodes):
                return True
            now = self._transports.monotonic()
            if now >= deadline:  # (as _pump: at the deadline itself it no longer waits)
                if not raise_on_timeout:
                    return False
                self.health.timeouts += 1
                states = ", ".join(f"node {n.node_id}: {n.state}" for n in self._nodes)
                faulted = any(n.state in (PS.FAULT, PS.FAULT_REACTION_ACTIVE) for n in self._nodes)
                err = DriverFault if faulted else DriverTimeout
                last = f"; last error: {self.health.last_error}" if self.health.last_error else ""
                raise err(f"{self.name}: drives did not reach {target} ({states}){last}")
            for n in self._nodes:
                cw = n.last_cw if n.state == PS.UNKNOWN else p.next_controlword(n.state, target, n.last_cw)
                n.last_cw = cw
                self._send(p.rpdo1(n.node_id, cw, 0))
                n.fresh1 = False
            self._send(p.sync())
            if heartbeat and now >= next_hb:
                self._send(p.heartbeat(self.settings.master_node_id, p.HB_OPERATIONAL))
                next_hb = now + self._hb_period_s
            self._pump(min(deadline, now + _CYCLE_S), lambda ev: all(n.fresh1 for n in self._nodes))

    def _pump(self, deadline: float, done: Callable[[p.Event | None], bool]) -> bool:
        """Blocking phases only: handle frames until ``done`` or the deadline."""
        bus = self._bus
        assert bus is not None
        while (remaining := deadline - self._transports.monotonic()) > 0.0:
            try:
                msg = bus.recv(timeout=remaining)
            except can.CanError as exc:
                raise DriverOpenError(f"{self.name}: CAN receive failed: {exc}") from exc
            if msg is None:
                return False
            if done(self._handle(msg, None)):
                return True
        return False

    def _sdo(self, n: _Node, req: p.Frame, idx: int, sub: int, retries: int) -> p.Sdo:
        reply: list[p.Sdo] = []

        def answered(ev: p.Event | None) -> bool:
            if isinstance(ev, p.Sdo) and ev.node == n.node_id and ev.idx == idx and ev.sub == sub:
                reply.append(ev)
            return bool(reply)

        for _ in range(retries + 1):
            self._send(req)
            if self._pump(self._transports.monotonic() + self.settings.sdo_timeout_s, answered):
                return reply[0]
        self.health.timeouts += 1
        raise DriverTimeout(f"{self.name}: node {n.node_id}: no SDO answer for 0x{idx:04X}:{sub}")

    def _sdo_write(self, n: _Node, w: p.SdoWrite, retries: int | None = None) -> None:
        tries = self.settings.sdo_retries if retries is None else retries
        ans = self._sdo(n, p.sdo_download(n.node_id, w.idx, w.sub, w.value, w.size), w.idx, w.sub, tries)
        if ans.kind == "downloaded":
            return
        if ans.kind == "abort" and w.optional and ans.abort_code in (0x06020000, 0x06090011):
            return  # the drive has no such PDO: nothing to disable
        code = (
            f"abort 0x{ans.abort_code:08X} ({p.abort_text(ans.abort_code)})"
            if ans.kind == "abort"
            else ans.kind
        )
        raise DriverOpenError(
            f"{self.name}: node {n.node_id} refused 0x{w.idx:04X}:{w.sub} = 0x{w.value:X}: {code}"
        )

    def _sdo_read(self, n: _Node, idx: int, sub: int) -> bytes:
        ans = self._sdo(n, p.sdo_upload(n.node_id, idx, sub), idx, sub, self.settings.sdo_retries)
        if ans.kind != "uploaded":
            code = f"abort 0x{ans.abort_code:08X} ({p.abort_text(ans.abort_code)})"
            raise DriverOpenError(f"{self.name}: node {n.node_id}: reading 0x{idx:04X}:{sub} failed: {code}")
        return ans.data
