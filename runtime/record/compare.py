"""What a replay compares, and its result: each tick's outputs bit for bit, the frames and bytes the
drivers sent, how many recorded inputs each driver read; the first divergence and the torque
difference (for a replay through another configuration).

Functions of the recorded and the replayed values only, so that the Replayer (runtime/record/replay.py)
is about running the loop and this module about judging it.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import can
from wmr.runtime.record import format as rf
from wmr.runtime.record.recording import ErrorItem, Mismatch
from wmr.runtime.record.replay_transport import StreamCursor

Note = Callable[[int, str, str, str], None]  # (segment, channel, expected, actual): one mismatch


def bits(x: float) -> bytes:
    return struct.pack("<d", x)


def fmt_float(x: float) -> str:
    return f"{x!r} (0x{bits(x).hex()})"


@dataclass(slots=True)
class ReplayResult:
    path: str
    ticks_recorded: int
    ticks_replayed: int
    compared_ticks: int
    identical: bool
    first: Mismatch | None
    mismatches: dict[str, int]
    wall_s: float
    loop_wall_s: float
    recorded_s: float
    max_dtau_nm: float
    rms_dtau_nm: float
    state_changes: list[tuple[int, str, str]]
    first_state_change: tuple[int, str, str] | None
    notes: list[str]
    ended: str
    logs: list[str]
    other_config: bool
    recording_kind: str = "transport"  # or "driver_interface" (fake drivers: runtime/record/driver_calls.py)

    @property
    def compared_outputs(self) -> str:
        """What an identical replay found identical."""
        sent = "driver calls" if self.recording_kind == "driver_interface" else "frames sent"
        return f"torques, safety state, {sent}"

    @property
    def speed(self) -> float:
        return self.recorded_s / self.loop_wall_s if self.loop_wall_s > 0 else math.inf

    def as_dict(self) -> dict[str, Any]:
        first = None
        if self.first is not None:
            first = {
                "tick": self.first.tick,
                "where": rf.seg_text(self.first.seg),
                "channel": self.first.channel,
                "expected": self.first.expected,
                "actual": self.first.actual,
            }
        return {
            "recording": self.path,
            "identical": self.identical,
            "ticks_recorded": self.ticks_recorded,
            "ticks_replayed": self.ticks_replayed,
            "compared_ticks": self.compared_ticks,
            "first_divergence": first,
            "mismatches": self.mismatches,
            "max_torque_difference_nm": self.max_dtau_nm,
            "rms_torque_difference_nm": self.rms_dtau_nm,
            "safety_state_changed_ticks": len(self.state_changes),
            "first_safety_change": list(self.first_state_change) if self.first_state_change else None,
            "wall_s": round(self.wall_s, 4),
            "loop_wall_s": round(self.loop_wall_s, 4),
            "recorded_s": round(self.recorded_s, 4),
            "speed": round(self.speed, 1) if math.isfinite(self.speed) else None,
            "ended": self.ended,
            "notes": self.notes,
            "other_config": self.other_config,
            "recording_kind": self.recording_kind,
        }


def compare_ticks(
    ticks: list[rf.TickMsg],
    starts: list[tuple[float, int]],
    outputs: list[tuple[float, float, str]],
    until: int,
    note: Note,
    state_changes: list[tuple[int, str, str]],
) -> tuple[float, int, float]:
    """Each replayed tick against the recorded one: doubles bit for bit, states as text.

    Returns the torque differences: (sum of squares, how many, largest)."""
    dtau2 = 0.0
    dtau_n = 0
    dtau_max = 0.0
    n = min(len(outputs), until)
    for k in range(min(len(starts), until)):
        now_s, missed = starts[k]
        t = ticks[k]
        if bits(now_s) != bits(t.now_s):
            note(2 * k + 1, "/ticks now_s", fmt_float(t.now_s), fmt_float(now_s))
        if missed != t.missed_ticks:
            note(2 * k + 1, "/ticks missed_ticks", str(t.missed_ticks), str(missed))
    for k in range(n):
        tau_r, tau_l, state = outputs[k]
        t = ticks[k]
        seg = 2 * k + 1
        if bits(tau_r) != bits(t.tau_r_nm):
            note(seg, "/ticks tau_r_nm", fmt_float(t.tau_r_nm), fmt_float(tau_r))
        if bits(tau_l) != bits(t.tau_l_nm):
            note(seg, "/ticks tau_l_nm", fmt_float(t.tau_l_nm), fmt_float(tau_l))
        if state != t.state:
            note(seg, "/ticks state", t.state, state)
            state_changes.append((k, t.state, state))
        for a, b in ((tau_r, t.tau_r_nm), (tau_l, t.tau_l_nm)):
            d = abs(a - b)
            if d == d:
                dtau2 += d * d
                dtau_max = max(dtau_max, d)
            dtau_n += 1
    return dtau2, dtau_n, dtau_max


def compare_streams(cursors: Iterable[StreamCursor], limit: int, note: Note) -> None:
    """Inputs read and frames or bytes sent, per stream and segment, in the segments before ``limit``
    (the first one that lost inputs)."""
    for c in cursors:
        s = c.s
        for seg, items in s.rx.items():
            if seg >= limit or (seg % 2 == 0 and seg != rf.SEG_STARTUP):
                continue  # after-tick segments (the shutdown) are served, not compared
            used = c.consumed.get(seg, 0)
            if used != len(items):
                note(
                    seg,
                    f"{s.topic_rx} (inputs read)",
                    f"{len(items)} recorded",
                    f"{used} read by the driver",
                )
        segs = set(s.tx) | set(c.sent)
        topic = rf.stream_topic(s.kind, s.key, "tx")
        for seg in sorted(segs):
            if seg >= limit or (seg % 2 == 0 and seg != rf.SEG_STARTUP):
                continue
            exp = s.tx.get(seg, [])
            got = c.sent.get(seg, [])
            for i in range(max(len(exp), len(got))):
                e = tx_text(s.kind, exp[i]) if i < len(exp) else "nothing"
                a = tx_text(s.kind, got[i]) if i < len(got) else "nothing"
                if e != a:
                    note(seg, topic, f"#{i}: {e}", f"#{i}: {a}")
                    break


def channel_rank(channel: str) -> int:
    if channel.startswith("/ticks tau") or channel == "/ticks state":
        return 0
    if channel.startswith("/ticks"):
        return 1
    if channel.endswith("/tx"):
        return 2
    return 3


def tx_text(kind: str, item: Any) -> str:
    if isinstance(item, ErrorItem):
        item = item.frame
        if item is None:
            return "error"
    if kind == "can":
        if isinstance(item, can.Message):
            ident, data, ext = item.arbitration_id, bytes(item.data), item.is_extended_id
            rtr = item.is_remote_frame
        else:
            ident, data, ext, rtr = (
                item.id,
                item.data,
                bool(item.flags & rf.F_EXT),
                bool(item.flags & rf.F_RTR),
            )
        width = 8 if ext else 3
        return f"{ident:0{width}X}#{'R' if rtr else data.hex().upper()}"
    if isinstance(item, rf.SerialItem):
        return item.data.hex()
    return bytes(item).hex()
