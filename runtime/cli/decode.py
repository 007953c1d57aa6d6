"""``wmr decode stargazer|imu|can FILE``: every message of a raw capture as one JSON line.

For users checking what their sensor really sends. Decoded fields are in SI units (rad, m, m/s, ...)
and each name says its unit (``yaw_rad``, ``wz_radps``, ``position_counts``, a DBC signal's unit
from the DBC: ``US_RANGE_0_m``); counts, ids and flags are as they are. Malformed input becomes an
``{"error": ...}`` record and decoding goes on; nothing raises. CAN captures are candump logs
(``candump -l`` / ``-L``); frames are decoded as CiA 402 traffic of the given nodes and, where the
sensor board's DBC knows the id, by the DBC. Exit 0 when a message decoded, 1 when none did (the
line on stderr says what was read: bytes, lines, malformed input skipped), 2 for a usage error or
a file that is not there (``<path>: no such file``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

from wmr.runtime.cli.arguments import existing_file, existing_file_name, file_problem

CHUNK = 4096


def _jsonable(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, bytes | bytearray):
        return bytes(value).hex()
    if hasattr(value, "_asdict"):  # a NamedTuple (before the tuple case: it is one)
        return {"type": type(value).__name__, **{k: _jsonable(v) for k, v in value._asdict().items()}}
    if isinstance(value, tuple | list):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {
            "type": type(value).__name__,
            **{f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)},
        }
    if hasattr(value, "name") and hasattr(value, "value"):  # an Enum
        return value.name
    return value


def _si(record: dict[str, Any]) -> dict[str, Any]:
    """Device units to SI by field-name suffix (the StarGazer reports degrees and centimetres)."""
    out: dict[str, Any] = {}
    for key, value in record.items():
        if isinstance(value, dict):
            out[key] = _si(value)
        elif isinstance(value, list):
            out[key] = [_si(v) if isinstance(v, dict) else v for v in value]
        elif key.endswith("_deg") and isinstance(value, int | float):
            out[key[:-4] + "_rad"] = math.radians(value)
        elif key.endswith("_cm") and isinstance(value, int | float):
            out[key[:-3] + "_m"] = value / 100.0
        elif key.endswith("_mm") and isinstance(value, int | float):
            out[key[:-3] + "_m"] = value / 1000.0
        else:
            out[key] = value
    return out


#: Decoded fields renamed to carry their unit (the driver's names are its own): per message type.
_UNITS: dict[str, dict[str, str]] = {
    "Acceleration": {"ax": "ax_mps2", "ay": "ay_mps2", "az": "az_mps2"},
    "AngularRate": {"wx": "wx_radps", "wy": "wy_radps", "wz": "wz_radps"},
    "Angle": {"roll": "roll_rad", "pitch": "pitch_rad", "yaw": "yaw_rad"},
    "Magnetic": {"hx": "hx_counts", "hy": "hy_counts", "hz": "hz_counts"},
    "Time": {"ms": "millisecond"},
    "Tpdo1": {"position": "position_counts", "torque": "torque_permille"},
    "Tpdo2": {"velocity": "velocity_counts_per_s"},
    "SdoWrite": {"size": "size_bytes"},
    "Sdo": {"data": "value_data"},  # the object's bytes (the frame's are ``data``)
    "Rpdo": {"data": "pdo_data"},
}
_NMT_COMMANDS = {0x01: "start", 0x02: "stop", 0x80: "enter pre-operational", 0x81: "reset node",
                 0x82: "reset communication"}  # fmt: skip
#: A DBC unit as a field-name suffix (other units: their letters and digits, '/' as 'p').
_DBC_UNITS = {"m/s": "mps", "m/s^2": "mps2", "rad/s": "radps", "deg/s": "degps", "%": "pct", "°C": "degc"}


def _with_units(record: dict[str, Any]) -> dict[str, Any]:
    names = _UNITS.get(str(record.get("type", "")), {})
    return {names.get(k, k): v for k, v in record.items()}


def _unit_suffix(unit: str) -> str:
    unit = unit.strip()
    if unit in _DBC_UNITS:
        return _DBC_UNITS[unit]
    return "".join(c for c in unit.replace("/", "p") if c.isascii() and c.isalnum())


def _dbc_signals(message: Any, signals: Any) -> dict[str, Any]:
    """A DBC message's decoded signals, each name with its DBC unit (``US_RANGE_0_m``; none: as is),
    in SI where the unit is degrees, centimetres or millimetres."""
    units = {sig.name: _unit_suffix(sig.unit or "") for sig in message.signals}
    out: dict[str, Any] = {}
    for name, value in signals.items():
        suffix = units.get(name, "")
        out[name if not suffix or name.lower().endswith("_" + suffix.lower()) else f"{name}_{suffix}"] = value
    return _si(_jsonable(out))


@dataclasses.dataclass(slots=True)
class ReadStats:
    """What a decode read, for the line on stderr: bytes (and lines of a candump log), records
    written, of them error records (malformed input skipped), bytes left inside a frame at the end."""

    bytes_read: int = 0
    lines_read: int = 0
    records: int = 0
    errors: int = 0
    pending: int = 0
    skipped_bytes: int = 0  # the decoder's: outside any frame or packet (garbage), of dropped ones

    @property
    def decoded(self) -> int:
        return self.records - self.errors


def _read_chunks(path: Path, stats: ReadStats) -> Iterator[tuple[int, bytes]]:
    with path.open("rb") as f:
        offset = 0
        while chunk := f.read(CHUNK):
            stats.bytes_read += len(chunk)
            yield offset, chunk
            offset += len(chunk)


def decode_stargazer(path: Path, stats: ReadStats | None = None) -> Iterator[dict[str, Any]]:
    from wmr.drivers.stargazer.protocol import DecodeError, StarGazerDecoder

    stats = stats if stats is not None else ReadStats()
    dec = StarGazerDecoder()
    for offset, chunk in _read_chunks(path, stats):
        for msg in dec.feed(chunk):
            rec = _si(_jsonable(msg))
            if isinstance(msg, DecodeError):
                rec = {"error": rec.get("reason", "malformed"), "near_byte": offset, **rec}
            yield rec
    stats.skipped_bytes = dec.skipped_bytes
    if dec.pending:
        stats.pending = dec.pending
        yield {"error": f"capture ends inside a frame ({dec.pending} bytes)", "type": "DecodeError"}


def decode_imu(path: Path, stats: ReadStats | None = None) -> Iterator[dict[str, Any]]:
    from wmr.drivers.witmotion.protocol import DecodeError, WitMotionDecoder

    stats = stats if stats is not None else ReadStats()
    dec = WitMotionDecoder()
    for offset, chunk in _read_chunks(path, stats):
        for pkt in dec.feed(chunk):
            rec = _with_units(_jsonable(pkt))
            if isinstance(pkt, DecodeError):
                rec = {"error": rec.get("reason", "malformed"), "near_byte": offset, **rec}
            yield rec
    stats.skipped_bytes = dec.skipped_bytes
    if dec.pending:
        stats.pending = dec.pending
        yield {"error": f"capture ends inside a packet ({dec.pending} bytes)", "type": "DecodeError"}


def _counted_lines(f: TextIO, stats: ReadStats) -> Iterator[str]:
    for line in f:
        stats.lines_read += 1
        stats.bytes_read += len(line.encode("utf-8", errors="replace"))
        yield line


def decode_can(
    path: Path,
    nodes: tuple[int, ...],
    master: int,
    counts_per_rev: int,
    rated_mnm: int,
    dbc: str,
    stats: ReadStats | None = None,
) -> Iterator[dict[str, Any]]:
    from wmr.drivers.candump import ParseError, parse_log
    from wmr.drivers.cia402 import protocol as co
    from wmr.drivers.sensorboard.dbc import load_database

    stats = stats if stats is not None else ReadStats()
    try:
        db = load_database(dbc)
    except Exception as exc:  # a bad DBC must not stop the CiA 402 decoding
        yield {"error": f"sensor DBC not loaded: {exc}"}
        db = None
    board_ids = {m.frame_id for m in db.messages} if db is not None else set()
    with path.open("r", encoding="utf-8", errors="replace") as f:
        for item in parse_log(_counted_lines(f, stats)):
            if isinstance(item, ParseError):
                yield {"error": item.reason, "line": item.line_no, "text": item.text}
                continue
            base = {
                "t_s": item.t_s,
                "channel": item.channel,
                "id": f"0x{item.arbitration_id:03X}",
                "data": item.data.hex(),
            }
            if item.is_error:
                ef = co.decode_error_frame(item.arbitration_id, item.data)
                yield {**base, **_jsonable(ef), "type": "ErrorFrame"}
                continue
            if db is not None and item.arbitration_id in board_ids:
                try:
                    msg = db.get_message_by_frame_id(item.arbitration_id)
                    signals = db.decode_message(item.arbitration_id, item.data, decode_choices=False)
                    yield {
                        **base,
                        "type": "SensorBoard",
                        "message": msg.name,
                        "signals": _dbc_signals(msg, signals),
                    }
                except Exception as exc:
                    yield {**base, "error": f"sensor board frame: {exc}"}
                continue
            event: Any = co.decode(item.arbitration_id, item.data, nodes)
            if isinstance(event, co.Foreign):
                event = co.decode_request(item.arbitration_id, item.data, nodes, master)
            rec = {**base, **_with_units(_jsonable(event))}
            if isinstance(event, co.Malformed):
                rec["error"] = event.reason
            elif isinstance(event, co.Heartbeat):
                rec["state"] = co.HEARTBEAT_STATES.get(event.state, f"0x{event.state:02X}")
                rec["state_code"] = event.state
            elif isinstance(event, co.NmtCommand):
                rec["command"] = _NMT_COMMANDS.get(event.cmd, f"0x{event.cmd:02X}")
            elif isinstance(event, co.Sdo) and event.data:
                rec["value"] = int.from_bytes(event.data, "little")
            elif isinstance(event, co.Rpdo) and event.n == 1 and len(event.data) == 4:
                rec["controlword"] = int.from_bytes(event.data[:2], "little")
                rec["torque_permille"] = int.from_bytes(event.data[2:], "little", signed=True)
                if rated_mnm > 0:
                    rec["torque_nm"] = co.permille_to_torque(rec["torque_permille"], rated_mnm)
            elif isinstance(event, co.Tpdo1):
                rec["state"] = co.power_state(event.statusword).name
                rec["position_rad"] = co.counts_to_rad(event.position, counts_per_rev)
                if rated_mnm > 0:
                    rec["torque_nm"] = co.permille_to_torque(event.torque, rated_mnm)
            elif isinstance(event, co.Tpdo2):
                rec["velocity_radps"] = co.velocity_to_radps(event.velocity, float(counts_per_rev))
            elif isinstance(event, co.Emcy):
                rec["text"] = event.text
            yield rec


# argparse declarations: alike in shape to the other subcommands', not shared logic.
def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "decode",
        help="decode a raw capture, one JSON line per message",
        description="Decode a raw capture of a device's bytes (or a candump log) into JSON lines.",
    )
    p.add_argument("protocol", choices=["stargazer", "imu", "can"])
    p.add_argument("file", type=existing_file, help="the capture (can: a candump -l / -L log)")
    p.add_argument("--nodes", default="1,2", help="CiA 402 node ids (can), default 1,2")
    p.add_argument("--master", type=int, default=127, help="the master's node id (can)")
    p.add_argument("--counts-per-rev", type=int, default=16384, help="encoder counts per revolution (can)")
    p.add_argument(
        "--rated-torque-mnm", type=int, default=0, help="rated torque 0x6076 in mN m (can; 0: per mille)"
    )
    p.add_argument(
        "--dbc",
        type=existing_file_name,
        default=None,
        metavar="FILE",
        help="sensor board DBC (can; default the shipped configs/sensors.dbc)",
    )
    p.set_defaults(func=main_decode)


def nothing_decoded(protocol: str, stats: ReadStats) -> str:
    """Why a decode found no message, from what it read."""
    what = {"stargazer": "StarGazer frame", "imu": "WitMotion packet", "can": "candump frame"}[protocol]
    if stats.bytes_read == 0:
        return "nothing decoded: the file is empty (0 bytes read)"
    read = f"{stats.bytes_read} bytes"
    if protocol == "can":
        read = f"{stats.lines_read} lines ({read})"
    skipped = []
    if protocol != "can":
        skipped.append(f"{stats.skipped_bytes} bytes skipped outside any {what}")
    unit = "lines or frames" if protocol == "can" else "stretches"
    skipped.append(f"{stats.errors - (1 if stats.pending else 0)} malformed {unit} reported")
    if stats.pending:
        skipped.append(f"{stats.pending} bytes at the end inside an unfinished one")
    return f"nothing decoded: read {read}, not one {what} in them ({', '.join(skipped)})"


def main_decode(args: argparse.Namespace, out: TextIO | None = None) -> int:
    """Exit 0 when at least one message decoded, 1 when none did (stderr says what was read), 2 usage."""
    out = out if out is not None else sys.stdout
    path: Path = args.file
    problem = file_problem(path)
    if problem is not None:
        print(f"wmr decode: {problem}", file=sys.stderr)
        return 2
    try:
        nodes = tuple(int(n) for n in args.nodes.split(",") if n.strip())
    except ValueError:
        print(f"wmr decode: --nodes must be comma-separated integers, got {args.nodes!r}", file=sys.stderr)
        return 2
    stats = ReadStats()
    records: Iterator[dict[str, Any]]
    if args.protocol == "stargazer":
        records = decode_stargazer(path, stats)
    elif args.protocol == "imu":
        records = decode_imu(path, stats)
    else:
        dbc = args.dbc or ""
        records = decode_can(path, nodes, args.master, args.counts_per_rev, args.rated_torque_mnm, dbc, stats)
    try:
        for rec in records:
            stats.records += 1
            stats.errors += "error" in rec
            out.write(json.dumps(rec) + "\n")
    except OSError as exc:
        print(f"wmr decode: {path}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    if stats.decoded == 0:
        print(f"wmr decode: {path}: {nothing_decoded(args.protocol, stats)}", file=sys.stderr)
        return 1
    print(f"wmr decode: {stats.decoded} messages decoded, {stats.errors} errors", file=sys.stderr)
    return 0
