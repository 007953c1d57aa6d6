"""`wmr decode` through the entry point: exit 1 when nothing decoded (stderr says what was read),
every decoded quantity with its unit in its name, heartbeat states by name."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import pytest
from wmr.drivers.cia402 import protocol as co
from wmr.drivers.witmotion.protocol import (
    Acceleration,
    Angle,
    AngularRate,
    Magnetic,
    Quaternion,
    Time,
    encode,
)
from wmr.runtime.cli.main import main

#: Suffixes that say a unit (SI, or the device's raw unit named).
UNIT = re.compile(r".*_(m|rad|s|mps|mps2|radps|nm|c|counts|counts_per_s|permille|bytes)$")
#: Fields that are counts, ids, flags, codes, names or raw bytes: no unit to carry.
UNITLESS = {
    "type", "error", "channel", "id", "data", "node", "n", "cmd", "command", "kind", "idx", "sub",
    "abort_code", "value", "value_data", "pdo_data", "statusword", "controlword", "state", "state_code",
    "code", "register", "manufacturer", "text", "counter", "version", "q0", "q1", "q2", "q3", "yy",
    "month", "day", "hour", "minute", "second", "millisecond", "message", "signals", "markers", "mode",
    "layout", "near_byte", "reason", "raw", "line", "bus_off", "passive", "warning", "restarted",
}  # fmt: skip
#: The sensor board's DBC signals without a unit in the DBC: flags, counters, versions.
DBC_UNITLESS = re.compile(
    r"(OBS_DETECTED|OBS_STATUS|.*_COUNTER|BOARD_HEARTBEAT|BOARD_ERRORS|FW_MAJOR|FW_MINOR|TOUCH_\w+)$"
)


def _decode(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], protocol: str, content: bytes, *extra: str
) -> tuple[int, list[dict[str, Any]], str, Path]:
    f = tmp_path / f"capture.{protocol}"
    f.write_bytes(content)
    code = main(["decode", protocol, str(f), *extra])
    cap = capsys.readouterr()
    return code, [json.loads(line) for line in cap.out.splitlines()], cap.err, f


def _fields_carry_units(rec: dict[str, Any]) -> None:
    for key, value in rec.items():
        if key == "markers":
            for m in value:
                _fields_carry_units(m)
        elif key == "signals":
            for name in value:
                assert name.endswith("_m") or DBC_UNITLESS.match(name), f"DBC signal {name} has no unit"
        else:
            assert key in UNITLESS or UNIT.match(key), f"{rec.get('type')}.{key} = {value!r} has no unit"


# ------------------------------------------------------------------ nothing decoded: exit 1


@pytest.mark.parametrize("protocol", ["stargazer", "imu", "can"])
def test_an_empty_file_decodes_nothing_exit_1(
    protocol: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, recs, err, f = _decode(tmp_path, capsys, protocol, b"")
    assert (code, recs) == (1, [])
    assert f"wmr decode: {f}: nothing decoded: the file is empty (0 bytes read)" in err


@pytest.mark.parametrize(
    ("protocol", "said"),
    [
        ("stargazer", "read 305 bytes, not one StarGazer frame in them (305 bytes skipped"),
        ("imu", "read 305 bytes, not one WitMotion packet in them (305 bytes skipped"),
    ],
)
def test_garbage_decodes_nothing_exit_1_saying_what_was_read(
    protocol: str, said: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, recs, err, f = _decode(tmp_path, capsys, protocol, b"\x00" * 300 + b"hello")
    assert code == 1
    assert all("error" in r for r in recs)
    assert f"wmr decode: {f}: nothing decoded: {said}" in err


def test_a_log_without_frames_decodes_nothing_exit_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, recs, err, f = _decode(tmp_path, capsys, "can", b"hello\nnot (a) frame\n(1.0) can0 zz\n")
    assert code == 1 and len(recs) == 3 and all("error" in r for r in recs)
    assert f"{f}: nothing decoded: read 3 lines (34 bytes), not one candump frame in them" in err
    assert "3 malformed lines or frames reported" in err


def test_one_good_message_among_garbage_is_exit_0(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = encode(AngularRate(0.0, 0.0, 1.0, 25.0))
    code, _recs, err, _ = _decode(tmp_path, capsys, "imu", b"\x55\x52\x00" * 5 + good)
    assert code == 0
    assert "1 messages decoded" in err


# ------------------------------------------------------------------ units in the names


def test_imu_fields_carry_their_units(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    packets = [
        Acceleration(0.1, -0.2, 9.81, 25.0),
        AngularRate(0.0, 0.0, math.radians(90.0), 25.0),
        Angle(0.01, -0.02, math.radians(45.0), 3),
        Magnetic(100, -200, 300, 25.0),
        Quaternion(1.0, 0.0, 0.0, 0.0),
        Time(26, 12, 17, 10, 30, 5, 250),
    ]
    code, recs, _, _ = _decode(tmp_path, capsys, "imu", b"".join(encode(p) for p in packets))
    assert code == 0
    by_type = {r["type"]: r for r in recs}
    assert by_type["Angle"]["yaw_rad"] == pytest.approx(math.radians(45.0), abs=1e-3)
    assert "yaw" not in by_type["Angle"] and "yaw_deg" not in by_type["Angle"]
    assert by_type["AngularRate"]["wz_radps"] == pytest.approx(math.radians(90.0), rel=1e-3)
    assert by_type["Acceleration"]["az_mps2"] == pytest.approx(9.81, abs=0.01)
    assert by_type["Magnetic"]["hx_counts"] == 100
    assert by_type["Time"]["millisecond"] == 250
    for rec in recs:
        _fields_carry_units(rec)


def test_stargazer_fields_carry_their_units(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, recs, _, _ = _decode(tmp_path, capsys, "stargazer", b"~^I2322|-90.00|+17.11|-25.64|171.98`")
    assert code == 0
    marker = recs[0]["markers"][0]
    assert set(marker) == {"type", "id", "angle_rad", "x_m", "y_m", "z_m"}
    for rec in recs:
        _fields_carry_units(rec)


def _line(t: float, frame: co.Frame) -> bytes:
    return f"({t:.6f}) can0 {frame.cob_id:03X}#{frame.data.hex().upper()}\n".encode()


def test_can_fields_carry_their_units(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    frames = [
        co.tpdo1(1, 0x0237, 16384, -120),
        co.tpdo2(1, 8192),
        co.rpdo1(1, 0x000F, 250),
        co.emcy(2, 0x8130, 0x11, b"\x01\x02"),
        co.sdo_upload_reply(1, 0x6076, 0, (10000).to_bytes(4, "little")),
        co.nmt(co.NMT_START, 0),
        co.sync(),
    ]
    log = b"".join(_line(1.0 + i * 1e-3, f) for i, f in enumerate(frames))
    log += b"(1.100000) can0 310#F401D204FFFFB80B\n(1.100100) can0 320#11E803\n"
    code, recs, _, _ = _decode(tmp_path, capsys, "can", log, "--rated-torque-mnm", "10000")
    assert code == 0
    by_type = {r["type"]: r for r in recs}
    tpdo1 = by_type["Tpdo1"]
    assert (tpdo1["position_counts"], tpdo1["torque_permille"]) == (16384, -120)
    assert tpdo1["position_rad"] == pytest.approx(2 * math.pi) and tpdo1["torque_nm"] == pytest.approx(-1.2)
    assert by_type["Tpdo2"]["velocity_counts_per_s"] == 8192
    assert by_type["Tpdo2"]["velocity_radps"] == pytest.approx(math.pi)
    assert by_type["Rpdo"]["torque_permille"] == 250 and by_type["Rpdo"]["controlword"] == 0x000F
    assert by_type["Emcy"]["text"] and by_type["Emcy"]["code"] == 0x8130
    assert by_type["Sdo"]["value"] == 10000 and by_type["Sdo"]["data"] == "4376600010270000"
    assert by_type["NmtCommand"]["command"] == "start"
    board = [r for r in recs if r["type"] == "SensorBoard"]
    assert board[0]["signals"]["US_RANGE_0_m"] == pytest.approx(0.5)
    assert board[1]["signals"]["OBS_DISTANCE_m"] == pytest.approx(1.0)
    assert board[1]["signals"]["OBS_DETECTED"] == 1
    for rec in recs:
        _fields_carry_units(rec)


@pytest.mark.parametrize(
    ("code", "name"), [(0x00, "boot-up"), (0x04, "stopped"), (0x05, "operational"), (0x7F, "pre-operational")]
)
def test_heartbeat_states_by_name(
    code: int, name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = _line(1.0, co.heartbeat(1, code)) + _line(1.1, co.heartbeat(127, code))  # a drive, the master
    exit_code, recs, _, _ = _decode(tmp_path, capsys, "can", log)
    assert exit_code == 0
    assert [(r["type"], r["state"], r["state_code"]) for r in recs] == [("Heartbeat", name, code)] * 2
