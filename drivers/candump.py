"""candump log files (``candump -l`` / ``-L``): ``(1436509052.249713) can0 123#DEADBEEF``.

Parsing and writing are pure. Accepted per line: a timestamp in parentheses, an interface name, and
a frame ``ID#DATA`` (11-bit ids as 3 hex digits, 29-bit as 8), ``ID#R`` (remote), ``ID##<flags>DATA``
(CAN FD). Error frames (id with the CAN_ERR_FLAG 0x20000000) keep their class bits; the candump text
format carries no more error detail than that. Anything else is a ParseError naming the line.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

CAN_EFF_FLAG = 0x80000000
CAN_RTR_FLAG = 0x40000000
CAN_ERR_FLAG = 0x20000000


@dataclass(frozen=True, slots=True)
class LoggedFrame:
    t_s: float
    channel: str
    arbitration_id: int
    data: bytes
    is_extended: bool = False
    is_remote: bool = False
    is_error: bool = False
    is_fd: bool = False


@dataclass(frozen=True, slots=True)
class ParseError:
    line_no: int
    reason: str
    text: str


def parse_line(line: str, line_no: int = 0) -> LoggedFrame | ParseError | None:
    """One log line; None for blank lines and comments."""
    text = line.strip()
    if not text or text.startswith("#"):
        return None
    parts = text.split()
    if len(parts) < 3:
        return ParseError(line_no, "expected '(time) interface ID#DATA'", text[:200])
    stamp, channel, frame = parts[0], parts[1], parts[2]
    if not (stamp.startswith("(") and stamp.endswith(")")):
        return ParseError(line_no, "timestamp must be in parentheses", text[:200])
    try:
        t_s = float(stamp[1:-1])
    except ValueError:
        return ParseError(line_no, f"bad timestamp {stamp!r}", text[:200])
    if "#" not in frame:
        return ParseError(line_no, "frame needs ID#DATA", text[:200])
    ident, _, payload = frame.partition("#")
    if len(ident) not in (3, 8):
        return ParseError(line_no, f"CAN id must have 3 or 8 hex digits, got {ident!r}", text[:200])
    try:
        can_id = int(ident, 16)
    except ValueError:
        return ParseError(line_no, f"CAN id is not hex: {ident!r}", text[:200])
    extended = len(ident) == 8
    is_error = extended and bool(can_id & CAN_ERR_FLAG)
    if is_error:
        can_id &= ~CAN_ERR_FLAG & 0x1FFFFFFF
    is_fd = payload.startswith("#")
    if is_fd:
        payload = payload[2:]  # skip '#' and the flags nibble
    if payload.upper().startswith("R"):
        return LoggedFrame(t_s, channel, can_id, b"", extended and not is_error, True, is_error, is_fd)
    payload = payload.replace(".", "")
    if len(payload) % 2:
        return ParseError(line_no, "data must be an even number of hex digits", text[:200])
    try:
        data = bytes.fromhex(payload)
    except ValueError:
        return ParseError(line_no, "data is not hex", text[:200])
    if len(data) > (64 if is_fd else 8):
        return ParseError(line_no, f"{len(data)} data bytes is too many", text[:200])
    return LoggedFrame(t_s, channel, can_id, data, extended and not is_error, False, is_error, is_fd)


def parse_log(lines: Iterable[str]) -> Iterator[LoggedFrame | ParseError]:
    for i, line in enumerate(lines, start=1):
        item = parse_line(line, i)
        if item is not None:
            yield item


def format_line(frame: LoggedFrame) -> str:
    """The candump -L form, which can-utils' canplayer reads back."""
    if frame.is_error:
        ident = f"{frame.arbitration_id | CAN_ERR_FLAG:08X}"
    elif frame.is_extended:
        ident = f"{frame.arbitration_id:08X}"
    else:
        ident = f"{frame.arbitration_id:03X}"
    body = "R" if frame.is_remote else frame.data.hex().upper()
    sep = "##0" if frame.is_fd else "#"
    return f"({frame.t_s:.6f}) {frame.channel} {ident}{sep}{body}"
