"""`wmr decode`: one JSON line per message, SI units, error records for bad input, never a traceback."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from wmr.drivers.witmotion.protocol import AngularRate, encode
from wmr.runtime.cli.main import build_parser, main


def _decode(
    tmp_path: Path, protocol: str, content: bytes, *extra: str
) -> tuple[int, list[dict[str, object]]]:
    f = tmp_path / f"capture.{protocol}"
    f.write_bytes(content)
    args = build_parser().parse_args(["decode", protocol, str(f), *extra])
    out = io.StringIO()
    code = args.func(args, out)
    return code, [json.loads(line) for line in out.getvalue().splitlines()]


def test_stargazer_capture_in_si(tmp_path: Path) -> None:
    code, recs = _decode(tmp_path, "stargazer", b"~^I2322|-90.00|+17.11|-25.64|171.98`zz~*DeadZone`~^I1|")
    assert code == 0
    report = recs[0]
    assert report["type"] == "PositionReport"
    marker = report["markers"][0]  # type: ignore[index]
    assert marker["angle_rad"] == pytest.approx(-math.pi / 2)
    assert marker["x_m"] == pytest.approx(0.1711) and marker["y_m"] == pytest.approx(-0.2564)
    assert any("error" in r for r in recs)  # the garbage between frames
    assert recs[-1]["error"].startswith("capture ends inside a frame")  # type: ignore[union-attr]
    assert {"type": "DeadZone"} in recs


def test_imu_capture(tmp_path: Path) -> None:
    good = encode(AngularRate(0.0, 0.0, math.radians(90.0), 25.0))
    code, recs = _decode(tmp_path, "imu", good + b"\x55\x52\x00" + good)
    assert code == 0
    rates = [r for r in recs if r.get("type") == "AngularRate"]
    assert len(rates) == 2
    assert rates[0]["wz_radps"] == pytest.approx(math.radians(90.0), rel=1e-3)


def test_can_capture(tmp_path: Path) -> None:
    log = (
        b"(1.000000) can0 080#\n"
        b"(1.000100) can0 181#2700001000006400\n"
        b"(1.000200) can0 081#1023000000000000\n"
        b"not a frame\n"
        b"(1.000300) can0 310#F401D204FFFFB80B\n"
    )
    code, recs = _decode(tmp_path, "can", log, "--rated-torque-mnm", "10000")
    assert code == 0
    types = [r.get("type") for r in recs]
    assert types[:3] == ["SyncFrame", "Tpdo1", "Emcy"]
    tpdo = recs[1]
    assert tpdo["state"] == "OPERATION_ENABLED"
    assert tpdo["torque_nm"] == pytest.approx(0.1 * 10.0)  # 100 per mille of 10 N m
    assert recs[3]["line"] == 4 and "error" in recs[3]
    assert recs[4]["signals"]["US_RANGE_1_m"] == pytest.approx(1.234)  # type: ignore[index]


def test_missing_file_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["decode", "imu", str(tmp_path / "none.bin")]) == 2
    assert f"{tmp_path / 'none.bin'}: no such file" in capsys.readouterr().err


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=600), protocol=st.sampled_from(["stargazer", "imu", "can"]))
def test_random_bytes_never_raise(tmp_path: Path, data: bytes, protocol: str) -> None:
    code, recs = _decode(tmp_path, protocol, data)
    assert all(isinstance(r, dict) for r in recs)
    assert code == (0 if any("error" not in r for r in recs) else 1)  # 1: nothing decoded
