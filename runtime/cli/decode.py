"""``wmr decode stargazer|imu|can FILE``: every message of a raw capture as one JSON line.

For users checking what their sensor really sends. Decoded fields are in SI units (rad, m, m/s, ...);
malformed input becomes an ``{"error": ...}`` record and decoding goes on; nothing raises. CAN
captures are candump logs (``candump -l`` / ``-L``); frames are decoded as CiA 402 traffic of the
given nodes and, where the sensor board's DBC knows the id, by the DBC.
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


def _read_chunks(path: Path) -> Iterator[tuple[int, bytes]]:
    with path.open("rb") as f:
        offset = 0
        while chunk := f.read(CHUNK):
            yield offset, chunk
            offset += len(chunk)


def decode_stargazer(path: Path) -> Iterator[dict[str, Any]]:
    from wmr.drivers.stargazer.protocol import DecodeError, StarGazerDecoder

    dec = StarGazerDecoder()
    for offset, chunk in _read_chunks(path):
        for msg in dec.feed(chunk):
            rec = _si(_jsonable(msg))
            if isinstance(msg, DecodeError):
                rec = {"error": rec.get("reason", "malformed"), "near_byte": offset, **rec}
            yield rec
    if dec.pending:
        yield {"error": f"capture ends inside a frame ({dec.pending} bytes)", "type": "DecodeError"}


def decode_imu(path: Path) -> Iterator[dict[str, Any]]:
    from wmr.drivers.witmotion.protocol import DecodeError, WitMotionDecoder

    dec = WitMotionDecoder()
    for offset, chunk in _read_chunks(path):
        for pkt in dec.feed(chunk):
            rec = _jsonable(pkt)
            if isinstance(pkt, DecodeError):
                rec = {"error": rec.get("reason", "malformed"), "near_byte": offset, **rec}
            yield rec
    if dec.pending:
        yield {"error": f"capture ends inside a packet ({dec.pending} bytes)", "type": "DecodeError"}


def decode_can(
    path: Path, nodes: tuple[int, ...], master: int, counts_per_rev: int, rated_mnm: int, dbc: str
) -> Iterator[dict[str, Any]]:
    from wmr.drivers.candump import ParseError, parse_log
    from wmr.drivers.cia402 import protocol as co
    from wmr.drivers.sensorboard.dbc import load_database

    try:
        db = load_database(dbc)
    except Exception as exc:  # a bad DBC must not stop the CiA 402 decoding
        yield {"error": f"sensor DBC not loaded: {exc}"}
        db = None
    board_ids = {m.frame_id for m in db.messages} if db is not None else set()
    with path.open("r", encoding="utf-8", errors="replace") as f:
        for item in parse_log(f):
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
                    yield {**base, "type": "SensorBoard", "message": msg.name, "signals": _jsonable(signals)}
                except Exception as exc:
                    yield {**base, "error": f"sensor board frame: {exc}"}
                continue
            event: Any = co.decode(item.arbitration_id, item.data, nodes)
            if isinstance(event, co.Foreign):
                event = co.decode_request(item.arbitration_id, item.data, nodes, master)
            rec = {**base, **_jsonable(event)}
            if isinstance(event, co.Malformed):
                rec["error"] = event.reason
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
    p.add_argument("file", type=Path)
    p.add_argument("--nodes", default="1,2", help="CiA 402 node ids (can), default 1,2")
    p.add_argument("--master", type=int, default=127, help="the master's node id (can)")
    p.add_argument("--counts-per-rev", type=int, default=16384, help="encoder counts per revolution (can)")
    p.add_argument(
        "--rated-torque-mnm", type=int, default=0, help="rated torque 0x6076 in mN m (can; 0: per mille)"
    )
    p.add_argument(
        "--dbc", default="", help="sensor board DBC (can; default the shipped configs/sensors.dbc)"
    )
    p.set_defaults(func=main_decode)


def main_decode(args: argparse.Namespace, out: TextIO | None = None) -> int:
    out = out if out is not None else sys.stdout
    path: Path = args.file
    if not path.is_file():
        print(f"wmr decode: {path}: no such file", file=sys.stderr)
        return 2
    try:
        nodes = tuple(int(n) for n in args.nodes.split(",") if n.strip())
    except ValueError:
        print(f"wmr decode: --nodes must be comma-separated integers, got {args.nodes!r}", file=sys.stderr)
        return 2
    records: Iterator[dict[str, Any]]
    if args.protocol == "stargazer":
        records = decode_stargazer(path)
    elif args.protocol == "imu":
        records = decode_imu(path)
    else:
        records = decode_can(path, nodes, args.master, args.counts_per_rev, args.rated_torque_mnm, args.dbc)
    count = errors = 0
    try:
        for rec in records:
            count += 1
            errors += "error" in rec
            out.write(json.dumps(rec) + "\n")
    except OSError as exc:
        print(f"wmr decode: {path}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    print(f"wmr decode: {count} records, {errors} errors", file=sys.stderr)
    return 0
