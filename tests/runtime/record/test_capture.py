"""Capture directories (runtime/record/capture.py): a candump -L log, serial captures and a manifest.

The good capture is made as docs/replay.md says one is carried off a robot, from the kept 2 s recording
of the emulated robot (configs/sim.yaml with ``sim.devices: emulated``): its CAN traffic exported
in candump form (``export_can``, what ``wmr export-can`` writes), each serial port's chunks as a
timestamped ``(seconds) HEX`` log, the real drivers' settings as the robot's configuration. Its
replay runs the real drivers on the capture's virtual clock. The bad captures are small files
written here; each is a CaptureError naming the file and what was expected.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import pytest
import yaml
from wmr.runtime.record import format as rf
from wmr.runtime.record.capture import (
    CAN_LINE_MAX_BYTES,
    CAN_LOG_MAX_BYTES,
    FORMAT,
    MANIFEST_MAX_BYTES,
    SERIAL_BIN_MAX_BYTES,
    CaptureError,
    load_capture,
    replay_capture,
    replay_capture_dir,
)
from wmr.runtime.record.export import export_can
from wmr.runtime.record.reader import read_recording
from wmr.runtime.record.recording import NOTHING_WAITING, item_wall_ns
from wmr.runtime.record.replay import Replayer, replay_file
from wmr.runtime.record.replay_config import replay_config

ROOT = Path(__file__).resolve().parents[3]
# A 2 s recording of the emulated robot (tests/data/README.md): the same capture every run, where a
# fresh recording on a loaded machine carries that machine's stalls into the capture.
KEPT = ROOT / "tests" / "data" / "emulated-2s.mcap"
SERIAL_KINDS = {"stargazer": "position", "witmotion_imu": "imu"}


# ------------------------------------------------------------------ the good capture


@pytest.fixture(scope="module")
def capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The capture directory of the kept recording (tests that change it work on a copy)."""
    rec = read_recording(KEPT)
    cap = tmp_path_factory.mktemp("capture")
    with (cap / "can.log").open("w", encoding="utf-8") as f:
        written, streams = export_can(rec, f)
    assert written > 100 and sorted(streams) == ["cia402", "sensorboard"]
    serial: dict[str, Any] = {}
    for s in rec.streams.values():
        if s.kind == "serial":
            kind = SERIAL_KINDS[s.owner]
            lines = [f"({item_wall_ns(rec, it) / 1e9:.6f}) {it.data.hex()}" for _, it in s.rx_times]
            (cap / f"{kind}.log").write_text("# a timestamped capture\n" + "\n".join(lines) + "\n", "utf-8")
            serial[kind] = {"file": f"{kind}.log"}
    robot = yaml.safe_load(str(rec.config["yaml"]))
    robot.pop("sim")  # the robot: real drivers, no simulated world
    robot["telemetry"] = {"enabled": False}
    robot["drivers"] = {
        k: {"backend": v["backend"], "settings": v["settings"]} for k, v in rec.config["drivers"].items()
    }
    (cap / "robot.yaml").write_text(yaml.safe_dump(robot), encoding="utf-8")
    manifest = {
        "format": FORMAT,
        "config": "robot.yaml",
        "end_unix_s": rec.tick_log_ns[-1] / 1e9 - 0.05,  # before the recorded shutdown
        "can": {"file": "can.log"},
        "serial": serial,
    }
    (cap / "manifest.yaml").write_text(yaml.safe_dump(manifest), encoding="utf-8")
    return cap


def _copy(capture: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(capture, tmp_path / "capture"))


def _manifest(d: Path) -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load((d / "manifest.yaml").read_text(encoding="utf-8"))
    return data


def _set_manifest(d: Path, data: dict[str, Any]) -> None:
    (d / "manifest.yaml").write_text(yaml.safe_dump(data), encoding="utf-8")


def test_load_capture_reads_the_candump_log_and_the_serial_captures(capture: Path) -> None:
    cap = load_capture(capture)
    assert cap.directory == capture and cap.config_path == capture / "robot.yaml"
    can_lines = (capture / "can.log").read_text(encoding="utf-8").splitlines()
    assert len(cap.frames) == len(can_lines) == len(cap.frame_ns)
    assert cap.frame_ns == sorted(cap.frame_ns)
    assert cap.frame_ns[0] == round(cap.frames[0].t_s * 1e9)
    assert {f.arbitration_id for f in cap.frames} >= {0x701, 0x702, 0x181, 0x182}  # boot-up, TPDOs
    assert sorted(cap.serial) == ["imu", "position"]
    for kind, sc in cap.serial.items():
        lines = (capture / f"{kind}.log").read_text(encoding="utf-8").splitlines()[1:]  # the comment
        assert sc.data == b"".join(bytes.fromhex(line.partition(" ")[2]) for line in lines)
        assert len(sc.chunks) == len(lines) and sc.chunks[-1][1] == len(sc.data)
        t0 = sc.chunks[0][0]
        assert sc.available(t0 - 1) == 0 and sc.available(t0) == sc.chunks[0][1]
        assert sc.available(sc.last_ns()) == len(sc.data)
    assert cap.start_ns == min(cap.frame_ns[0], *(s.first_ns() for s in cap.serial.values()))
    assert cap.end_ns == round(_manifest(capture)["end_unix_s"] * 1e9)
    assert cap.start_ns < cap.end_ns < cap.frame_ns[-1]


def test_a_capture_replays_through_the_real_drivers(capture: Path) -> None:
    r = replay_capture_dir(capture)
    assert r.ended == "end of the capture", (r.ended, r.logs[-5:])
    assert r.ticks > 100
    assert r.duration_s == pytest.approx(r.ticks / 500.0)
    cap = load_capture(capture)
    assert r.duration_s <= (cap.end_ns - cap.start_ns) / 1e9 + 0.01  # the virtual clock, not the wall's
    assert r.states.get("RUN", 0) > 0 and "FAULT" not in r.states
    assert sum(r.states.values()) == r.ticks
    assert r.first_run_tick is not None and r.first_run_tick < r.ticks
    assert r.torque_rms_nm > 0.0  # the controller drove the wheels
    assert r.frames_read > 0
    assert sorted(r.serial_bytes) == ["imu", "position"]
    for kind, n in r.serial_bytes.items():
        assert 0 < n <= len(cap.serial[kind].data), kind
    assert r.recording == ""
    assert "logs" not in r.as_dict() and r.as_dict()["ticks"] == r.ticks


def test_record_out_of_a_capture_replay_writes_a_readable_recording(capture: Path, tmp_path: Path) -> None:
    out = tmp_path / "baseline.mcap"
    r = replay_capture_dir(capture, record_out=out)
    assert r.ended == "end of the capture" and r.ticks > 100
    assert str(out) in r.recording and f"{r.ticks} ticks" in r.recording
    rec = read_recording(out)
    assert rec.complete_ticks == len(rec.ticks) == r.ticks
    assert rec.summary is not None and rec.summary["reason"] == "end of the capture"
    assert rec.gaps == []
    assert {s.owner for s in rec.streams.values()} == {"cia402", "sensorboard", "stargazer", "witmotion_imu"}
    assert {k: d["backend"] for k, d in rec.config["drivers"].items()} == {
        "drives": "cia402",
        "position": "stargazer",
        "imu": "witmotion",
        "ranges": "sensorboard",
        "obstacle": "sensorboard",
        "touch": "sensorboard",
    }
    states = [t.state for t in rec.ticks]
    assert states.count("RUN") == r.states["RUN"]
    result = replay_file(out)  # the capture became a regression baseline
    assert result.identical, (result.first, result.mismatches)


def test_record_out_replays_identically_when_the_imu_is_silent_after_the_start_up(
    capture: Path, tmp_path: Path
) -> None:
    """The WitMotion driver polls ``in_waiting`` and reads only when something is waiting. The
    start-up is one segment of many polls: without a record of the polls that found nothing, the
    replay served the start-up's IMU reads at its first polls (the latest sample 0.04 s old instead
    of the last poll's), and an IMU that then stays silent for a while went stale in the replay
    only: DIVERGED on /ticks state, recorded RUN, replayed STOP."""
    d = _copy(capture, tmp_path)
    rec = read_recording(KEPT)
    in_startup = sum(1 for seg, _ in rec.streams["witmotion_imu"].rx_times if seg == rf.SEG_STARTUP)
    lines = (d / "imu.log").read_text(encoding="utf-8").splitlines()
    head, chunks = lines[:1], lines[1:]  # the comment, then one chunk a line in the recorded order
    last_s = float(chunks[in_startup - 1][1:].partition(")")[0])
    silent = [c for c in chunks if last_s < float(c[1:].partition(")")[0]) <= last_s + 0.06]
    assert len(silent) >= 5  # the IMU silent for 60 ms after its last start-up chunk
    (d / "imu.log").write_text("\n".join(head + [c for c in chunks if c not in silent]) + "\n", "utf-8")
    out = tmp_path / "baseline.mcap"
    r = replay_capture_dir(d, record_out=out)
    assert r.ended == "end of the capture" and r.ticks > 100, (r.ended, r.logs[-5:])
    result = replay_file(out)
    assert result.identical, (result.first, result.mismatches)

    baseline = read_recording(out)
    startup = baseline.streams["witmotion_imu"].rx[rf.SEG_STARTUP]
    reads = [i for i in startup if isinstance(i, bytes)]
    assert len(reads) == in_startup and NOTHING_WAITING in startup[: startup.index(reads[-1])]
    # The same recording without those polls (as the recorder wrote it before): the replay diverges.
    baseline.streams["witmotion_imu"].rx[rf.SEG_STARTUP] = reads
    old = Replayer(baseline, replay_config(baseline, None)).run()
    assert not old.identical and old.first is not None
    assert (old.first.channel, old.first.expected, old.first.actual) == ("/ticks state", "RUN", "STOP")


def test_a_capture_without_a_drivers_serial_data_does_not_start(
    capture: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d = _copy(capture, tmp_path)
    m = _manifest(d)
    del m["serial"]["imu"]
    _set_manifest(d, m)
    assert replay_capture(d, as_json=True) == 1  # exit 1: the stack did not start
    out = json.loads(capsys.readouterr().out)
    assert out["ticks"] == 0 and out["states"] == {} and out["first_run_tick"] is None
    assert out["ended"].startswith("StartupError: driver start-up failed: witmotion_imu: cannot open")
    assert "the capture has no serial data for drivers.imu" in out["ended"]


def test_a_raw_serial_capture_is_replayed_by_byte_rate(capture: Path, tmp_path: Path) -> None:
    d = _copy(capture, tmp_path)
    sc = load_capture(d).serial["position"]
    (d / "stargazer.bin").write_bytes(sc.data)
    m = _manifest(d)
    start_s = sc.first_ns() / 1e9
    # The bursts spread evenly at the capture's mean byte rate (at the line rate, 11520 bytes/s, all of
    # it would arrive in the first 65 ms: no fix in time, as docs/replay.md warns).
    rate = len(sc.data) / ((sc.last_ns() - sc.first_ns()) / 1e9)
    m["serial"]["position"] = {"file": "stargazer.bin", "start_unix_s": start_s, "bytes_per_s": rate}
    _set_manifest(d, m)
    raw = load_capture(d).serial["position"]
    assert raw.data == sc.data and raw.chunks == []
    assert raw.ns_per_byte == pytest.approx(1e9 / rate)
    assert raw.available(raw.start_ns - 1) == 0 and raw.available(raw.start_ns) == 1
    assert raw.available(raw.start_ns + 1_000_000_000) == int(rate) + 1
    r = replay_capture_dir(d)
    assert r.ended == "end of the capture" and r.ticks > 100, (r.ended, r.logs[-5:])
    assert r.serial_bytes["position"] > 0


def test_a_config_with_fakes_or_a_sim_section_is_refused(capture: Path, tmp_path: Path) -> None:
    d = _copy(capture, tmp_path)
    data = yaml.safe_load((d / "robot.yaml").read_text(encoding="utf-8"))
    sim = yaml.safe_load((Path(__file__).resolve().parents[3] / "configs" / "sim.yaml").read_text("utf-8"))
    data["drivers"] = sim["drivers"]
    data["sim"] = sim["sim"]
    (d / "robot.yaml").write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(CaptureError) as info:
        replay_capture_dir(d)
    assert str(info.value) == (
        f"{d / 'robot.yaml'}: a capture is replayed through the real drivers (no sim section, no fake backends)"
    )
    data = yaml.safe_load((capture / "robot.yaml").read_text(encoding="utf-8"))
    data["drivers"]["drives"]["settings"]["bitrate"] = "fast"
    (d / "robot.yaml").write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(CaptureError) as info:
        replay_capture_dir(d)
    assert str(info.value).startswith(f"{d / 'robot.yaml'}: ")
    assert "drivers.drives.settings.bitrate" in str(info.value)


# ------------------------------------------------------------------ bad captures (small, hand-made)

CAN_LOG = (
    "(1765620000.000000) can0 701#00\n(1765620000.500000) can0 181#0100\n(1765620001.000000) can0 182#02\n"
)
BASE: dict[str, Any] = {"format": FORMAT, "config": "robot.yaml", "can": {"file": "can.log"}}


def _small(tmp_path: Path, manifest: dict[str, Any] | str | bytes, **files: str | bytes) -> Path:
    d = tmp_path / "cap"
    d.mkdir(exist_ok=True)
    if isinstance(manifest, dict):
        manifest = yaml.safe_dump(manifest)
    if isinstance(manifest, str):
        manifest = manifest.encode("utf-8")
    (d / "manifest.yaml").write_bytes(manifest)
    for name, content in {"can.log": CAN_LOG, **files}.items():
        (d / name.replace("_", ".")).write_bytes(
            content.encode("utf-8") if isinstance(content, str) else content
        )
    return d


def _error(d: Path) -> str:
    with pytest.raises(CaptureError) as info:
        load_capture(d)
    return str(info.value)


def test_a_small_capture_loads(tmp_path: Path) -> None:
    d = _small(tmp_path, {**BASE, "serial": {"imu": {"file": "imu.log"}}}, imu_log="(1765620000.25) 5551\n")
    t_imu = round(1765620000.25 * 1e9)
    cap = load_capture(d)
    assert [f.arbitration_id for f in cap.frames] == [0x701, 0x181, 0x182]
    assert cap.start_ns == 1765620000_000000000 and cap.end_ns == 1765620001_000000000
    assert cap.serial["imu"].data == b"\x55\x51" and cap.serial["imu"].chunks == [(t_imu, 2)]
    m = {
        **BASE,
        "start_unix_s": 1765620000.2,
        "end_unix_s": 1765620000.8,
        "can": {"file": "can.log", "channel": "can1"},
    }
    d = _small(tmp_path, m, can_log=CAN_LOG + "(1765620000.600000) can1 123#00\n")
    cap = load_capture(d)
    assert [f.arbitration_id for f in cap.frames] == [0x123]  # the channel's lines only
    assert (cap.start_ns, cap.end_ns) == (1765620000_200000000, 1765620000_800000000)


def test_missing_files_name_the_file(tmp_path: Path) -> None:
    d = tmp_path / "empty"
    d.mkdir()
    with pytest.raises(CaptureError, match="no manifest.yaml"):
        load_capture(d)
    d = _small(tmp_path, {**BASE, "can": {"file": "nope.log"}})
    assert _error(d) == f"{d / 'nope.log'}: cannot read: No such file or directory"
    d = _small(tmp_path, {**BASE, "serial": {"imu": {"file": "imu.log"}}})
    assert _error(d) == f"{d / 'imu.log'}: cannot read: No such file or directory"
    d = _small(tmp_path, {**BASE, "serial": {"position": {"file": "sg.bin", "start_unix_s": 1765620000.0}}})
    assert _error(d) == f"{d / 'sg.bin'}: cannot read: No such file or directory"
    d = _small(tmp_path, {**BASE, "config": "gone.yaml"})
    with pytest.raises(CaptureError) as info:
        replay_capture_dir(d)
    assert str(d / "gone.yaml") in str(info.value) and "not found" in str(info.value)


M = "manifest.yaml"


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"format": "wmr-capture/2"}, f"{M}: format must be 'wmr-capture/1', got 'wmr-capture/2'"),
        ({"extra": 1, "also": 2}, f"{M}: unknown key(s) 'also, extra'"),
        ({"config": None}, f"{M}: config: the runtime configuration file to replay with is required"),
        ({"config": ""}, f"{M}: config: expected a file name, got ''"),
        ({"can": ["can.log"]}, f"{M}: can: expected {{file: can.log, channel: can0}}"),
        ({"can": {"channel": "can0"}}, f"{M}: can: expected {{file: can.log, channel: can0}}"),
        ({"serial": ["imu.log"]}, f"{M}: serial: expected a mapping of driver kinds (position, imu)"),
        (
            {"serial": {"gps": {"file": "g.log"}}},
            f"{M}: serial.'gps': the serial drivers are position and imu",
        ),
        (
            {"serial": {"imu": "imu.log"}},
            f"{M}: serial.imu: expected {{file: ..., start_unix_s: ..., bytes_per_s: ...}}",
        ),
        (
            {"serial": {"position": {"file": "sg.bin"}}},
            f"{M}: serial.position: a raw capture (.bin) needs start_unix_s (it has no timestamps)",
        ),
        (
            {"serial": {"position": {"file": "sg.bin", "start_unix_s": 1765620000.0, "bytes_per_s": 0}}},
            f"{M}: serial.position.bytes_per_s: expected a rate of 1 to 1e9, got 0",
        ),
        (
            {"serial": {"position": {"file": "sg.bin", "start_unix_s": 1765620000.0, "bytes_per_s": True}}},
            f"{M}: serial.position.bytes_per_s: expected a rate of 1 to 1e9, got True",
        ),
        (
            {"serial": {"position": {"file": "sg.bin", "start_unix_s": "noon"}}},
            f"{M}: serial.position.start_unix_s: expected a time in seconds, got 'noon'",
        ),
        ({"can": None}, f"{M}: no input at all (no can, no serial capture)"),
        ({"end_unix_s": 1765619999.0}, f"{M}: the capture ends before it starts"),
    ],
)
def test_a_bad_manifest_names_the_key_and_what_was_expected(
    tmp_path: Path, change: dict[str, Any], message: str
) -> None:
    d = _small(tmp_path, {**BASE, **change}, sg_bin=b"\x00" * 16)
    assert _error(d) == f"{d}/{message}"


@pytest.mark.parametrize(
    ("key", "value"), [("start_unix_s", "soon"), ("end_unix_s", [1]), ("start_unix_s", 1e12)]
)
def test_a_bad_start_or_end_names_the_manifest(tmp_path: Path, key: str, value: object) -> None:
    d = _small(tmp_path, {**BASE, key: value})
    message = _error(d)
    assert message.startswith(f"{d / M}: {key}: expected a time in seconds"), message


def test_a_bad_manifest_file_is_an_error_naming_it(tmp_path: Path) -> None:
    d = _small(tmp_path, "format: wmr-capture/1\nconfig: [robot.yaml\n")
    assert _error(d).startswith(f"{d / M}:3:1: not valid YAML: ")
    d = _small(tmp_path, "- a list\n")
    assert _error(d) == f"{d / M}: expected a mapping of keys"
    d = _small(tmp_path, b"format: wmr-capture/1\n\xff\xfe binary\n")
    assert _error(d) == f"{d / M}:2 (byte 22): not UTF-8 text (0xff): a capture manifest is text"
    d = _small(tmp_path, "# padding\n" * (MANIFEST_MAX_BYTES // 10 + 1))
    assert _error(d) == f"{d / M}: 64 KiB is larger than the 64 KiB a capture manifest may be"


@pytest.mark.parametrize(
    ("content", "line", "expected"),
    [
        (
            "(1765620000.1) 5551\n(1765620000.2) 55a",
            2,
            "bad time or hex in '(1765620000.2) 55a'",
        ),  # cut mid-byte
        (
            "(1765620000.1) 5551\n(1765620000.2",
            2,
            "expected '(seconds) HEX', got '(1765620000.2'",
        ),  # cut in the time
        ("(1765620000.1) 5551\n1765620000.2 55\n", 2, "expected '(seconds) HEX', got '1765620000.2 55'"),
        ("(1765620000.1) zz\n", 1, "bad time or hex in '(1765620000.1) zz'"),
        ("(nan) 55\n", 1, "bad time or hex in '(nan) 55'"),
        ("(1e300) 55\n", 1, "bad time or hex in '(1e300) 55'"),
        ("(1765620000.2) 55\n(1765620000.1) 55\n", 2, "time goes backwards"),
    ],
)
def test_a_truncated_or_malformed_serial_log_names_the_line(
    tmp_path: Path, content: str, line: int, expected: str
) -> None:
    d = _small(tmp_path, {**BASE, "serial": {"imu": {"file": "imu.log"}}}, imu_log=content)
    assert _error(d) == f"{d / 'imu.log'}:{line}: {expected}"


def test_a_serial_log_of_binary_bytes_or_endless_lines_is_refused_at_its_first_line(tmp_path: Path) -> None:
    d = _small(tmp_path, {**BASE, "serial": {"imu": {"file": "imu.log"}}}, imu_log=b"\x81\x00\xff" * 10)
    assert _error(d) == (
        f"{d / 'imu.log'}:1 (byte 0): not UTF-8 text (0x81): "
        "a timestamped capture ('(seconds) HEX' lines; raw bytes: .bin) is text"
    )


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ("(1765620000.0) can0 701#00\nnot a candump line\n", ":2: "),
        ("(1765620000.0) can0 701#00\n(nan) can0 181#00\n", ":2: timestamp nan is not a time"),
        ("(1765620000.0) can0 701#00\n(1e11) can0 181#00\n", ":2: timestamp 100000000000.0 is not a time"),
        (
            "(1765620000.0) can0 " + "1" * CAN_LINE_MAX_BYTES + "\n",
            f":1 (byte 0): a line longer than {CAN_LINE_MAX_BYTES} bytes: not a candump log",
        ),
    ],
)
def test_a_bad_candump_log_names_the_line(tmp_path: Path, content: str, expected: str) -> None:
    d = _small(tmp_path, BASE, can_log=content)
    message = _error(d)
    assert message.startswith(f"{d / 'can.log'}{expected}"), message


def test_inputs_past_their_bounds_or_not_regular_files_are_refused_unread(tmp_path: Path) -> None:
    d = _small(tmp_path, {**BASE, "serial": {"position": {"file": "sg.bin", "start_unix_s": 1765620000.0}}})
    with (d / "sg.bin").open("wb") as f:  # sparse: refused by its size, never read
        f.truncate(SERIAL_BIN_MAX_BYTES + 1)
    assert _error(d) == f"{d / 'sg.bin'}: 16 MiB is larger than the 16 MiB a raw serial capture may be"
    d = _small(tmp_path, BASE)
    os.truncate(d / "can.log", CAN_LOG_MAX_BYTES + 1)
    assert _error(d) == f"{d / 'can.log'}: 64 MiB is larger than the 64 MiB a candump log may be"
    (d / "can.log").unlink()
    (d / "can.log").mkdir()
    assert (
        _error(d) == f"{d / 'can.log'}: not a regular file (a candump log is a file, not a device or a pipe)"
    )


def test_an_empty_serial_log_does_not_move_the_start_to_the_epoch(tmp_path: Path) -> None:
    d = _small(tmp_path, {**BASE, "serial": {"imu": {"file": "imu.log"}}}, imu_log="# nothing captured\n")
    assert load_capture(d).start_ns == 1765620000_000000000


def test_a_raw_capture_at_the_line_rate_ends_after_its_last_byte(tmp_path: Path) -> None:
    m = {
        "format": FORMAT,
        "config": "robot.yaml",
        "serial": {"position": {"file": "sg.bin", "start_unix_s": 1765620000.0}},
    }
    d = _small(tmp_path, m, sg_bin=b"~^I1|+0.0|+0.0|+0.0|+1.0`" * 100)
    cap = load_capture(d)
    assert cap.end_ns > cap.start_ns


def test_a_raw_captures_last_byte_has_arrived_at_its_last_time(tmp_path: Path) -> None:
    m = {
        **BASE,
        "can": None,
        "serial": {"position": {"file": "sg.bin", "start_unix_s": 1765620000.0, "bytes_per_s": 3}},
    }
    d = _small(tmp_path, m, sg_bin=b"01234")
    raw = load_capture(d).serial["position"]
    assert raw.available(raw.last_ns()) == 5
