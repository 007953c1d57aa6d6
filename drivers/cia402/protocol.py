"""CANopen (CiA 301) and CiA 402 on the wire, as pure functions: no bus, no clock, no python-can.

Frames are ``Frame(cob_id, data)``; the driver and the emulator turn them into can.Message. Every
decoder takes any (cob_id, bytes) and never raises: what is ours but wrong comes back as
``Malformed`` (with the reason), what is not ours as ``Foreign``. All values are little-endian.

Objects used (index, sub, type): 0x6040 controlword u16, 0x6041 statusword u16, 0x6060 modes of
operation i8 (10 = cyclic synchronous torque, CST), 0x6061 display i8, 0x6064 position actual i32,
0x606C velocity actual i32, 0x6071 target torque i16 and 0x6077 torque actual i16 (per mille of the
rated torque 0x6076, u32 mN m), 0x1016:1 consumer heartbeat (u32 node << 16 | ms), 0x1017 producer
heartbeat u16 ms, PDO communication 0x1400/0x1800 and mapping 0x1600/0x1A00.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from enum import StrEnum
from typing import NamedTuple


class Frame(NamedTuple):
    """A standard (11-bit) CAN data frame."""

    cob_id: int
    data: bytes


# ---------------------------------------------------------------- COB-IDs, NMT, SYNC, heartbeat

COB_NMT = 0x000
COB_SYNC = 0x080
COB_EMCY = 0x080  # + node
COB_TPDO1, COB_TPDO2 = 0x180, 0x280  # + node
COB_RPDO1 = 0x200
COB_SDO_TX, COB_SDO_RX = 0x580, 0x600  # server -> client (response), client -> server (request)
COB_HEARTBEAT = 0x700

NMT_START, NMT_STOP, NMT_PRE_OPERATIONAL = 0x01, 0x02, 0x80
NMT_RESET_NODE, NMT_RESET_COMMUNICATION = 0x81, 0x82
NMT_COMMANDS = frozenset({NMT_START, NMT_STOP, NMT_PRE_OPERATIONAL, NMT_RESET_NODE, NMT_RESET_COMMUNICATION})

HB_BOOTUP, HB_STOPPED, HB_OPERATIONAL, HB_PRE_OPERATIONAL = 0x00, 0x04, 0x05, 0x7F
HEARTBEAT_STATES = {HB_BOOTUP: "boot-up", HB_STOPPED: "stopped", HB_OPERATIONAL: "operational",
                    HB_PRE_OPERATIONAL: "pre-operational"}  # fmt: skip


def nmt(cmd: int, node: int) -> Frame:
    """An NMT command to a node (node 0 = all nodes)."""
    if cmd not in NMT_COMMANDS or not 0 <= node <= 127:
        raise ValueError(f"bad NMT command 0x{cmd:02X} to node {node}")
    return Frame(COB_NMT, bytes((cmd, node)))


def sync() -> Frame:
    return Frame(COB_SYNC, b"")


def heartbeat(node: int, state: int) -> Frame:
    return Frame(COB_HEARTBEAT + node, bytes((state,)))


def pdo_cob_id(kind: str, n: int, node: int) -> int:
    """Default COB-ID of TPDOn/RPDOn (n = 1..4) of a node."""
    base = {"tpdo": 0x180, "rpdo": 0x200}[kind]
    return base + (n - 1) * 0x100 + node


# ---------------------------------------------------------------- EMCY

_EMCY_CODES: dict[int, str] = {
    0x0000: "error reset or no error", 0x1000: "generic error",
    0x2310: "continuous overcurrent", 0x2320: "short circuit or earth leakage",
    0x3210: "DC link overvoltage", 0x3220: "DC link undervoltage",
    0x4210: "excess temperature device", 0x4310: "excess temperature drive",
    0x5530: "data storage (non-volatile memory) error", 0x6100: "internal software error",
    0x7121: "motor blocked", 0x7305: "incremental encoder fault", 0x8110: "CAN overrun (objects lost)",
    0x8120: "CAN in error passive mode", 0x8130: "life guard or heartbeat error",
    0x8140: "recovered from bus-off", 0x8210: "PDO not processed: length error",
    0x8220: "PDO length exceeded", 0x8611: "following error", 0x9000: "external error",
}  # fmt: skip
_EMCY_CLASSES: dict[int, str] = {
    0x10: "generic", 0x20: "current", 0x21: "current, device input side", 0x22: "current inside the device",
    0x23: "current, device output side", 0x30: "voltage", 0x31: "mains voltage", 0x32: "voltage inside the device",
    0x33: "output voltage", 0x40: "temperature", 0x41: "ambient temperature", 0x42: "device temperature",
    0x43: "drive temperature", 0x50: "device hardware", 0x55: "data storage", 0x60: "device software",
    0x61: "internal software", 0x62: "user software", 0x63: "data set", 0x70: "additional modules",
    0x71: "motor", 0x73: "sensor", 0x75: "communication", 0x80: "monitoring", 0x81: "CAN communication",
    0x82: "protocol error", 0x86: "positioning controller", 0x90: "external error",
    0xF0: "additional functions", 0xFF: "device specific",
}  # fmt: skip


def emcy_text(code: int) -> str:
    """What an EMCY error code means (the exact code if known, else its CiA 301/402 class)."""
    if code in _EMCY_CODES:
        return _EMCY_CODES[code]
    cls = _EMCY_CLASSES.get(code >> 8) or _EMCY_CLASSES.get(code >> 8 & 0xF0)
    return f"{cls} error" if cls else "unknown error class"


def emcy(node: int, code: int, register: int, manufacturer: bytes = b"") -> Frame:
    return Frame(
        COB_EMCY + node, code.to_bytes(2, "little") + bytes((register,)) + manufacturer[:5].ljust(5, b"\0")
    )


# ---------------------------------------------------------------- SDO (expedited)

SDO_ABORTS: dict[int, str] = {
    0x05030000: "toggle bit not alternated", 0x05040000: "SDO protocol timed out",
    0x05040001: "command specifier not valid or unknown", 0x06010000: "unsupported access to an object",
    0x06010001: "attempt to read a write-only object", 0x06010002: "attempt to write a read-only object",
    0x06020000: "object does not exist in the object dictionary",
    0x06040041: "object cannot be mapped to the PDO",
    0x06040042: "number and length of the mapped objects would exceed the PDO length",
    0x06040043: "general parameter incompatibility", 0x06040047: "general internal incompatibility",
    0x06060000: "access failed due to a hardware error",
    0x06070010: "data type does not match: length of service parameter does not match",
    0x06070012: "data type does not match: length too high", 0x06070013: "data type does not match: length too low",
    0x06090011: "sub-index does not exist", 0x06090030: "value range of parameter exceeded",
    0x06090031: "value of parameter written too high", 0x06090032: "value of parameter written too low",
    0x08000000: "general error", 0x08000020: "data cannot be transferred or stored to the application",
    0x08000021: "data cannot be transferred or stored: local control",
    0x08000022: "data cannot be transferred or stored: present device state",
}  # fmt: skip
_DOWNLOAD_CS = {4: 0x23, 3: 0x27, 2: 0x2B, 1: 0x2F}
_UPLOAD_CS = {4: 0x43, 3: 0x47, 2: 0x4B, 1: 0x4F}


def abort_text(code: int) -> str:
    return SDO_ABORTS.get(code, "unknown abort code")


def _mux(index: int, sub: int) -> bytes:
    return index.to_bytes(2, "little") + bytes((sub,))


def sdo_download(node: int, index: int, sub: int, value: int, size: int) -> Frame:
    """Expedited download (write) of a size-byte value; negative values are two's complement."""
    if size not in _DOWNLOAD_CS:
        raise ValueError(f"expedited SDO carries 1..4 bytes, not {size}")
    raw = (value & ((1 << (8 * size)) - 1)).to_bytes(size, "little")
    return Frame(COB_SDO_RX + node, bytes((_DOWNLOAD_CS[size],)) + _mux(index, sub) + raw.ljust(4, b"\0"))


def sdo_upload(node: int, index: int, sub: int) -> Frame:
    """Upload (read) request."""
    return Frame(COB_SDO_RX + node, b"\x40" + _mux(index, sub) + b"\0\0\0\0")


def sdo_download_ok(node: int, index: int, sub: int) -> Frame:
    return Frame(COB_SDO_TX + node, b"\x60" + _mux(index, sub) + b"\0\0\0\0")


def sdo_upload_reply(node: int, index: int, sub: int, data: bytes) -> Frame:
    return Frame(COB_SDO_TX + node, bytes((_UPLOAD_CS[len(data)],)) + _mux(index, sub) + data.ljust(4, b"\0"))


def sdo_abort(node: int, index: int, sub: int, code: int, *, server: bool = True) -> Frame:
    cob = (COB_SDO_TX if server else COB_SDO_RX) + node
    return Frame(cob, b"\x80" + _mux(index, sub) + code.to_bytes(4, "little"))


class SdoWrite(NamedTuple):
    """One configuration write; ``optional`` ones may be refused because the object does not exist."""

    idx: int
    sub: int
    value: int
    size: int
    optional: bool = False


# ---------------------------------------------------------------- decoded events


class Heartbeat(NamedTuple):
    node: int
    state: int


class Emcy(NamedTuple):
    node: int
    code: int
    register: int
    manufacturer: bytes

    @property
    def text(self) -> str:
        return f"EMCY 0x{self.code:04X} ({emcy_text(self.code)}), error register 0x{self.register:02X}"


class Tpdo1(NamedTuple):
    node: int
    statusword: int
    position: int
    torque: int


class Tpdo2(NamedTuple):
    node: int
    velocity: int


class Sdo(NamedTuple):
    """An expedited SDO frame. Client requests: kind "download" (data = the value) or "upload";
    server answers: "downloaded" or "uploaded" (data = the value); either side: "abort"."""

    node: int
    kind: str
    idx: int
    sub: int
    data: bytes = b""
    abort_code: int = 0


class NmtCommand(NamedTuple):
    cmd: int
    node: int


class SyncFrame(NamedTuple):
    counter: int  # -1 when the SYNC has no counter byte


class Rpdo(NamedTuple):
    n: int
    node: int
    data: bytes


class Malformed(NamedTuple):
    cob_id: int
    reason: str


class Foreign(NamedTuple):
    cob_id: int


Event = Heartbeat | Emcy | Tpdo1 | Tpdo2 | Sdo | Malformed | Foreign
Request = NmtCommand | SyncFrame | Rpdo | Sdo | Heartbeat | Malformed | Foreign


def _i(data: bytes, start: int, size: int, signed: bool) -> int:
    return int.from_bytes(data[start : start + size], "little", signed=signed)


def decode_heartbeat(node: int, data: bytes) -> Heartbeat | Malformed:
    if len(data) != 1:
        return Malformed(COB_HEARTBEAT + node, f"heartbeat of {len(data)} bytes (expected 1)")
    state = data[0] & 0x7F  # bit 7 is the node-guarding toggle bit
    if state not in HEARTBEAT_STATES:
        return Malformed(COB_HEARTBEAT + node, f"heartbeat state 0x{data[0]:02X} unknown")
    return Heartbeat(node, state)


def decode_emcy(node: int, data: bytes) -> Emcy | Malformed:
    if len(data) != 8:
        return Malformed(COB_EMCY + node, f"EMCY of {len(data)} bytes (expected 8)")
    return Emcy(node, _i(data, 0, 2, False), data[2], bytes(data[3:8]))


def decode_sdo(node: int, data: bytes, *, request: bool = False) -> Sdo | Malformed:
    """An expedited SDO request (client -> server) or answer (server -> client); segmented and
    block transfers come back Malformed (not supported)."""
    what = "request" if request else "response"
    cob = (COB_SDO_RX if request else COB_SDO_TX) + node
    if len(data) != 8:
        return Malformed(cob, f"SDO {what} of {len(data)} bytes (expected 8)")
    cs, index, sub = data[0], _i(data, 1, 2, False), data[3]
    if cs == 0x80:
        return Sdo(node, "abort", index, sub, abort_code=_i(data, 4, 4, False))
    if cs == (0x40 if request else 0x60):
        return Sdo(node, "upload" if request else "downloaded", index, sub)
    if cs >> 5 == (1 if request else 2) and cs & 0x02:  # expedited, size in n if s is set
        size = 4 - (cs >> 2 & 0x03) if cs & 0x01 else 4
        return Sdo(node, "download" if request else "uploaded", index, sub, bytes(data[4 : 4 + size]))
    return Malformed(cob, f"SDO {what} command 0x{cs:02X} not supported (expedited only)")


def decode_tpdo1(node: int, data: bytes) -> Tpdo1 | Malformed:
    if len(data) != 8:
        return Malformed(COB_TPDO1 + node, f"TPDO1 of {len(data)} bytes (expected 8)")
    return Tpdo1(node, _i(data, 0, 2, False), _i(data, 2, 4, True), _i(data, 6, 2, True))


def decode_tpdo2(node: int, data: bytes) -> Tpdo2 | Malformed:
    if len(data) != 4:
        return Malformed(COB_TPDO2 + node, f"TPDO2 of {len(data)} bytes (expected 4)")
    return Tpdo2(node, _i(data, 0, 4, True))


def decode(cob_id: int, data: bytes, nodes: Collection[int]) -> Event:
    """What a frame from the bus means to the master of these nodes (never raises)."""
    func, node = cob_id & 0x780, cob_id & 0x07F
    if node not in nodes or node == 0 or cob_id > 0x7FF:
        return Foreign(cob_id)
    if func == COB_HEARTBEAT:
        return decode_heartbeat(node, data)
    if func == COB_EMCY:
        return decode_emcy(node, data)
    if func == COB_TPDO1:
        return decode_tpdo1(node, data)
    if func == COB_TPDO2:
        return decode_tpdo2(node, data)
    if func == COB_SDO_TX:
        return decode_sdo(node, data)
    return Foreign(cob_id)


def decode_request(cob_id: int, data: bytes, nodes: Collection[int], master: int) -> Request:
    """What a frame from the bus means to a slave device holding these node ids (never raises)."""
    if cob_id == COB_NMT:
        if len(data) != 2 or data[0] not in NMT_COMMANDS:
            return Malformed(cob_id, f"NMT frame {data.hex()} not understood")
        return NmtCommand(data[0], data[1])
    if cob_id == COB_SYNC:
        return (
            SyncFrame(data[0]) if len(data) == 1 else SyncFrame(-1) if not data else Malformed(cob_id, "SYNC")
        )
    func, node = cob_id & 0x780, cob_id & 0x07F
    if cob_id > 0x7FF:
        return Foreign(cob_id)
    if func == COB_HEARTBEAT and node == master:
        return decode_heartbeat(node, data)
    if node not in nodes or node == 0:
        return Foreign(cob_id)
    if func == COB_SDO_RX:
        return decode_sdo(node, data, request=True)
    if func in (0x200, 0x300, 0x400, 0x500):
        return Rpdo((func - 0x200) // 0x100 + 1, node, bytes(data))
    return Foreign(cob_id)


# ---------------------------------------------------------------- CAN error frames (SocketCAN)

ERR_TX_TIMEOUT, ERR_LOST_ARBITRATION, ERR_CONTROLLER, ERR_PROTOCOL = 0x001, 0x002, 0x004, 0x008
ERR_TRANSCEIVER, ERR_NO_ACK, ERR_BUS_OFF, ERR_BUS_ERROR, ERR_RESTARTED = 0x010, 0x020, 0x040, 0x080, 0x100
_ERR_CLASSES = ((ERR_TX_TIMEOUT, "TX timeout"), (ERR_LOST_ARBITRATION, "lost arbitration"),
                (ERR_CONTROLLER, "controller problem"), (ERR_PROTOCOL, "protocol violation"),
                (ERR_TRANSCEIVER, "transceiver"), (ERR_NO_ACK, "no ACK"), (ERR_BUS_OFF, "bus-off"),
                (ERR_BUS_ERROR, "bus error"), (ERR_RESTARTED, "controller restarted"))  # fmt: skip
_CTRL_BITS = ((0x01, "RX overflow"), (0x02, "TX overflow"), (0x04, "RX warning"), (0x08, "TX warning"),
              (0x10, "RX error passive"), (0x20, "TX error passive"), (0x40, "back to error active"))  # fmt: skip


class ErrorFrame(NamedTuple):
    bus_off: bool
    passive: bool  # error passive (RX or TX)
    warning: bool  # error warning level reached (RX or TX)
    restarted: bool
    text: str


def decode_error_frame(error_class: int, data: bytes) -> ErrorFrame:
    """A SocketCAN error frame: class bits in the arbitration id, details in data[1] (controller)."""
    parts = [name for bit, name in _ERR_CLASSES if error_class & bit]
    ctrl = data[1] if len(data) > 1 and error_class & ERR_CONTROLLER else 0
    parts += [name for bit, name in _CTRL_BITS if ctrl & bit]
    return ErrorFrame(
        bool(error_class & ERR_BUS_OFF),
        bool(ctrl & 0x30),
        bool(ctrl & 0x0C),
        bool(error_class & ERR_RESTARTED),
        "CAN error: " + (", ".join(parts) if parts else f"class 0x{error_class:X}"),
    )


# ---------------------------------------------------------------- CiA 402 power state machine


class PowerState(StrEnum):
    NOT_READY = "not ready to switch on"
    SWITCH_ON_DISABLED = "switch on disabled"
    READY_TO_SWITCH_ON = "ready to switch on"
    SWITCHED_ON = "switched on"
    OPERATION_ENABLED = "operation enabled"
    QUICK_STOP_ACTIVE = "quick stop active"
    FAULT_REACTION_ACTIVE = "fault reaction active"
    FAULT = "fault"
    UNKNOWN = "unknown"


PS = PowerState
#: (mask, value, state), as CiA 402 defines the statusword bits 0-3, 5, 6.
STATUSWORD_PATTERNS: tuple[tuple[int, int, PowerState], ...] = (
    (0x4F, 0x00, PS.NOT_READY), (0x4F, 0x40, PS.SWITCH_ON_DISABLED), (0x6F, 0x21, PS.READY_TO_SWITCH_ON),
    (0x6F, 0x23, PS.SWITCHED_ON), (0x6F, 0x27, PS.OPERATION_ENABLED), (0x6F, 0x07, PS.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, PS.FAULT_REACTION_ACTIVE), (0x4F, 0x08, PS.FAULT),
)  # fmt: skip
SW_VOLTAGE_ENABLED, SW_WARNING, SW_REMOTE = 0x0010, 0x0080, 0x0200

CW_DISABLE_VOLTAGE, CW_QUICK_STOP, CW_SHUTDOWN = 0x0000, 0x0002, 0x0006
CW_SWITCH_ON, CW_ENABLE_OPERATION, CW_FAULT_RESET = 0x0007, 0x000F, 0x0080
MODE_CST = 10
#: States in which a drive applies no torque (a stop target is reached in any of them).
STOPPED = frozenset({PS.SWITCH_ON_DISABLED, PS.READY_TO_SWITCH_ON, PS.SWITCHED_ON, PS.QUICK_STOP_ACTIVE,
                     PS.FAULT, PS.NOT_READY})  # fmt: skip


def power_state(statusword: int) -> PowerState:
    for mask, value, state in STATUSWORD_PATTERNS:
        if statusword & mask == value:
            return state
    return PS.UNKNOWN


def reached(state: PowerState, target: PowerState) -> bool:
    """Whether a drive in ``state`` is where the master wants it (stop targets: any stopped state)."""
    if target in (PS.SWITCH_ON_DISABLED, PS.QUICK_STOP_ACTIVE):
        return state in STOPPED
    return state == target


def next_controlword(state: PowerState, target: PowerState, last_cw: int) -> int:
    """The controlword that moves a drive one step from ``state`` towards ``target`` (master side).

    Targets: SWITCHED_ON, OPERATION_ENABLED, SWITCH_ON_DISABLED (stop by disable voltage) or
    QUICK_STOP_ACTIVE (stop by quick stop). A fault is reset (rising edge of bit 7: the word
    alternates 0x0000 / 0x0080) only on the way up; a stop target leaves a fault alone.
    """
    stop = CW_QUICK_STOP if target == PS.QUICK_STOP_ACTIVE else CW_DISABLE_VOLTAGE
    if target in (PS.SWITCH_ON_DISABLED, PS.QUICK_STOP_ACTIVE):
        return stop
    if state == PS.FAULT:
        return CW_DISABLE_VOLTAGE if last_cw & CW_FAULT_RESET else CW_FAULT_RESET
    if state in (PS.SWITCH_ON_DISABLED, PS.NOT_READY, PS.FAULT_REACTION_ACTIVE, PS.UNKNOWN):
        return CW_SHUTDOWN if state == PS.SWITCH_ON_DISABLED else CW_DISABLE_VOLTAGE
    if state == PS.QUICK_STOP_ACTIVE:
        return CW_DISABLE_VOLTAGE  # back through switch on disabled (transition 12)
    if state == PS.READY_TO_SWITCH_ON:
        return CW_SWITCH_ON
    return CW_ENABLE_OPERATION if target == PS.OPERATION_ENABLED else CW_SWITCH_ON


# ---------------------------------------------------------------- PDOs and their mapping

PDO_INVALID = 0x8000_0000
SYNC_EVERY = 1  # transmission type: synchronous, every SYNC
RPDO1_MAP: tuple[tuple[int, int, int], ...] = ((0x6040, 0, 16), (0x6071, 0, 16))
TPDO1_MAP: tuple[tuple[int, int, int], ...] = ((0x6041, 0, 16), (0x6064, 0, 32), (0x6077, 0, 16))
TPDO2_MAP: tuple[tuple[int, int, int], ...] = ((0x606C, 0, 32),)


def map_entry(index: int, sub: int, bits: int) -> int:
    return index << 16 | sub << 8 | bits


def rpdo1(node: int, controlword: int, torque_permille: int) -> Frame:
    return Frame(COB_RPDO1 + node, (controlword & 0xFFFF).to_bytes(2, "little")
                 + (torque_permille & 0xFFFF).to_bytes(2, "little"))  # fmt: skip


def tpdo1(node: int, statusword: int, position: int, torque_permille: int) -> Frame:
    data = (statusword & 0xFFFF).to_bytes(2, "little") + (position & 0xFFFF_FFFF).to_bytes(4, "little")
    return Frame(COB_TPDO1 + node, data + (torque_permille & 0xFFFF).to_bytes(2, "little"))


def tpdo2(node: int, velocity: int) -> Frame:
    return Frame(COB_TPDO2 + node, (velocity & 0xFFFF_FFFF).to_bytes(4, "little"))


def pdo_mapping_writes(
    kind: str, n: int, node: int, entries: Sequence[tuple[int, int, int]], transmission_type: int = SYNC_EVERY
) -> list[SdoWrite]:
    """The SDO writes that map a PDO (CiA 301 order): invalidate the COB-ID (bit 31), set the
    transmission type, clear the mapping (sub0 = 0), write the entries, set the count, re-validate."""
    if sum(bits for _, _, bits in entries) > 64 or not 1 <= n <= 4:
        raise ValueError(f"{kind}{n}: a PDO holds at most 64 bits")
    comm = (0x1400 if kind == "rpdo" else 0x1800) + n - 1
    mapping = comm + 0x200
    cob = pdo_cob_id(kind, n, node)
    return [
        SdoWrite(comm, 1, cob | PDO_INVALID, 4),
        SdoWrite(comm, 2, transmission_type, 1),
        SdoWrite(mapping, 0, 0, 1),
        *(SdoWrite(mapping, i + 1, map_entry(*e), 4) for i, e in enumerate(entries)),
        SdoWrite(mapping, 0, len(entries), 1),
        SdoWrite(comm, 1, cob, 4),
    ]


#: 0x605A and 0x605E written at start-up: 2 = ramp on 0x6085, then switch on disabled / fault.
QUICK_STOP_RAMP_THEN_DISABLE = 2


def configuration_writes(
    node: int, master: int, producer_ms: int, consumer_ms: int, quick_stop_decel: int | None = None
) -> list[SdoWrite]:
    """Everything the driver writes to a drive in pre-operational, in order. ``quick_stop_decel``
    (0x606C units/s^2): the quick stop ramp, with option codes 0x605A and 0x605E set to use it."""
    quick_stop = (
        [
            SdoWrite(0x605A, 0, QUICK_STOP_RAMP_THEN_DISABLE, 2),
            SdoWrite(0x605E, 0, QUICK_STOP_RAMP_THEN_DISABLE, 2),
            SdoWrite(0x6085, 0, quick_stop_decel, 4),
        ]
        if quick_stop_decel is not None
        else []
    )
    unused = [
        SdoWrite(0x1400 + n - 1, 1, pdo_cob_id("rpdo", n, node) | PDO_INVALID, 4, True) for n in (2, 3, 4)
    ]
    unused += [
        SdoWrite(0x1800 + n - 1, 1, pdo_cob_id("tpdo", n, node) | PDO_INVALID, 4, True) for n in (3, 4)
    ]
    return [
        SdoWrite(0x1017, 0, producer_ms, 2),
        *pdo_mapping_writes("rpdo", 1, node, RPDO1_MAP),
        *pdo_mapping_writes("tpdo", 1, node, TPDO1_MAP),
        *pdo_mapping_writes("tpdo", 2, node, TPDO2_MAP),
        *unused,
        SdoWrite(0x6060, 0, MODE_CST, 1),
        *quick_stop,
        SdoWrite(0x1016, 1, master << 16 | consumer_ms, 4),
    ]


# ---------------------------------------------------------------- scaling

I16_MIN, I16_MAX = -0x8000, 0x7FFF
I32_MIN, I32_MAX = -0x8000_0000, 0x7FFF_FFFF
_TWO_PI = 2.0 * math.pi


def _sat(value: float, lo: int, hi: int) -> int:
    if math.isnan(value):
        return 0
    return lo if value <= lo else hi if value >= hi else round(value)


def wrap_i32(value: int) -> int:
    return (value + 0x8000_0000) % 0x1_0000_0000 - 0x8000_0000


def torque_to_permille(tau_nm: float, rated_mNm: int, gear_ratio: float = 1.0) -> int:
    """Wheel torque (N m) -> target torque (per mille of the motor's rated torque), saturated to
    i16; NaN gives 0. The gear divides: the motor delivers tau / gear_ratio."""
    return _sat(tau_nm / gear_ratio * 1e6 / rated_mNm, I16_MIN, I16_MAX)


def permille_to_torque(permille: int, rated_mNm: int, gear_ratio: float = 1.0) -> float:
    return permille * rated_mNm * 1e-6 * gear_ratio


def counts_to_rad(counts: int, counts_per_rev: int, gear_ratio: float = 1.0) -> float:
    """Motor encoder counts -> wheel angle (rad)."""
    return counts * _TWO_PI / (counts_per_rev * gear_ratio)


def rad_to_counts(rad: float, counts_per_rev: int, gear_ratio: float = 1.0) -> int:
    """Wheel angle -> motor counts, wrapped to i32 as a drive's position actual wraps."""
    return wrap_i32(math.floor(rad * counts_per_rev * gear_ratio / _TWO_PI))


def velocity_to_radps(units: int, units_per_rev_per_s: float, gear_ratio: float = 1.0) -> float:
    """Velocity actual (units_per_rev_per_s units = one motor rev/s) -> wheel rate (rad/s)."""
    return units * _TWO_PI / (units_per_rev_per_s * gear_ratio)


def radps_to_velocity(radps: float, units_per_rev_per_s: float, gear_ratio: float = 1.0) -> int:
    return _sat(radps * units_per_rev_per_s * gear_ratio / _TWO_PI, I32_MIN, I32_MAX)


# ---------------------------------------------------------------- bus load


def frame_bits(n_bytes: int) -> int:
    """Worst-case bits of a standard data frame with n data bytes (stuffing, 3-bit intermission)."""
    return 47 + 8 * n_bytes + (34 + 8 * n_bytes - 1) // 4


def cycle_bits(n_drives: int) -> int:
    """One control cycle: SYNC, then per drive RPDO1 (4 bytes), TPDO1 (8) and TPDO2 (4)."""
    return frame_bits(0) + n_drives * (frame_bits(4) + frame_bits(8) + frame_bits(4))


def bus_load(rate_hz: float, bitrate: int, n_drives: int = 2, *, heartbeat_ms: float = 0.0) -> float:
    """Worst-case bus load (fraction of the bitrate) of the cycle at rate_hz, plus the heartbeats of
    the drives and the master every heartbeat_ms (0: left out, about 1 % at 20 ms and 1 Mbit/s)."""
    bits = cycle_bits(n_drives) * rate_hz
    if heartbeat_ms > 0.0:
        bits += (n_drives + 1) * frame_bits(1) * 1000.0 / heartbeat_ms
    return bits / bitrate


def check_bus_load(
    rate_hz: float, bitrate: int, n_drives: int = 2, *, limit: float = 0.8, heartbeat_ms: float = 0.0
) -> float:
    """The bus load, or ValueError when it exceeds ``limit`` (SDO, EMCY and retries need headroom)."""
    load = bus_load(rate_hz, bitrate, n_drives, heartbeat_ms=heartbeat_ms)
    if load > limit:
        raise ValueError(
            f"CAN bus load {load:.0%} at {rate_hz:g} Hz on {bitrate / 1000:g} kbit/s with {n_drives} drives "
            f"exceeds {limit:.0%} ({cycle_bits(n_drives)} bits per cycle, worst-case stuffing): "
            "lower the loop rate or raise the bitrate"
        )
    return load
