"""Hostile input to ``wmr replay`` (issue 10, item 10): capture directories and recordings that are binary
garbage, devices, huge or cut short end with exit 2 and one short line naming the file and where in
it, never a traceback, in bounded time and memory; a recording with no complete tick is not a pass.

Each case goes through the public entry point: ``wmr.runtime.cli.main.main`` in-process, and for the
unbounded inputs (/dev/urandom, a huge file) ``wmr replay`` in a child process with a timeout and
its address space limited to 500 MB.
"""

from __future__ import annotations

import json
import os
import random
import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from rec_helpers import KEPT, ROOT
from wmr.runtime.cli.main import main
from wmr.runtime.record.capture import CAN_LINE_MAX_BYTES, CAN_LOG_MAX_BYTES, SERIAL_BIN_MAX_BYTES
from wmr.runtime.record.reader import read_recording

LIMIT_AS = 500 * 1024 * 1024


@pytest.fixture(autouse=True)
def _in_tmp_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every test runs in its own tmp_path: the replays name their files relative to it."""
    monkeypatch.chdir(tmp_path)


def _one_line_error(code: int, err: str, *names: str) -> str:
    """Exit 2 and one line under 300 characters on stderr naming each of ``names``; no traceback."""
    assert code == 2, err
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert len(lines[0]) < 300, lines[0]
    assert lines[0].startswith("wmr: "), lines[0]
    for n in names:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def _replay(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(["replay", *args])
    out, err = capsys.readouterr()
    return code, out, err


def _replay_child(*args: str, cwd: Path, timeout_s: float = 30.0) -> tuple[int, str, float]:
    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (LIMIT_AS, LIMIT_AS))

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "wmr.runtime.cli.main", "replay", *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        cwd=cwd,
        env=env,
        preexec_fn=limit,
    )
    return proc.returncode, proc.stderr, time.monotonic() - t0


def _capture(d: Path, manifest: dict[str, object] | bytes | str) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    if isinstance(manifest, dict):
        manifest = yaml.safe_dump(manifest)
    if isinstance(manifest, str):
        manifest = manifest.encode("utf-8")
    (d / "manifest.yaml").write_bytes(manifest)
    return d


CAN_ONLY = {"format": "wmr-capture/1", "config": "robot.yaml", "can": {"file": "can.log"}}


def _random(n: int, seed: int) -> bytes:
    return random.Random(seed).randbytes(n)


# ------------------------------------------------------------------ capture directories


def test_a_binary_manifest_names_the_file_and_the_byte(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _capture(tmp_path / "cap", b"format: wmr-capture/1\n\xff\xfe\x00binary")
    line = _one_line_error(*_replay(capsys, "cap")[::2], "cap/manifest.yaml")
    assert "byte 22" in line and "not UTF-8" in line


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_manifest_of_random_bytes_is_one_line(
    seed: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _capture(tmp_path / "cap", _random(3000, seed))
    _one_line_error(*_replay(capsys, "cap")[::2], "cap/manifest.yaml")


@pytest.mark.parametrize(
    "content, where",
    [
        (b"(1.0) can0 123#00\n\xc3\x28\n", "can.log:2 (byte 18)"),  # invalid UTF-8 on line 2
        (b"(1.0) can0 123#00\n(2.0) can0 " + b"0" * 10_000 + b"\n", "can.log:2 (byte 18)"),
        (b"(inf) can0 123#00\n", "can.log:1"),
        (b"(nan) can0 123#00\n", "can.log:1"),
        (b"(1e300) can0 123#00\n", "can.log:1"),
        (b"(1.0) can0 123#" + b"A" * 200 + b"\n", "can.log:1"),
    ],
    ids=["not-utf8", "long-line", "inf", "nan", "huge-time", "too-much-data"],
)
def test_a_bad_can_log_names_its_line(
    content: bytes,
    where: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    d = _capture(tmp_path / "cap", CAN_ONLY)
    (d / "can.log").write_bytes(content)
    _one_line_error(*_replay(capsys, "cap")[::2], where)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_can_log_of_random_bytes_fails_at_its_first_line(
    seed: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d = _capture(tmp_path / "cap", CAN_ONLY)
    (d / "can.log").write_bytes(_random(2_000_000, seed))
    t0 = time.monotonic()
    line = _one_line_error(*_replay(capsys, "cap")[::2], "cap/can.log:")
    assert time.monotonic() - t0 < 2.0
    assert "byte " in line


def test_a_can_log_larger_than_the_bound_is_refused_unread(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d = _capture(tmp_path / "cap", CAN_ONLY)
    with (d / "can.log").open("wb") as f:
        f.truncate(CAN_LOG_MAX_BYTES + 1)  # sparse: no disk used
    line = _one_line_error(*_replay(capsys, "cap")[::2], "cap/can.log")
    assert "larger than the 64 MiB" in line
    assert CAN_LINE_MAX_BYTES >= 180  # a CAN FD line with 64 data bytes still fits


@pytest.mark.parametrize(
    "manifest, where",
    [
        ({**CAN_ONLY, "start_unix_s": float("inf")}, "start_unix_s"),
        ({**CAN_ONLY, "start_unix_s": 10**400}, "start_unix_s"),
        (
            {
                "format": "wmr-capture/1",
                "config": "r.yaml",
                "serial": {"position": {"file": "s.bin", "start_unix_s": 1.0, "bytes_per_s": 1e-300}},
            },
            "bytes_per_s",
        ),
        ({**CAN_ONLY, 1: 2, "x" * 5000: 3}, "unknown key"),
        ({"format": "x" * 30_000}, "format must be"),
        ({**CAN_ONLY, "can": {"file": "a\0b"}}, "can.file"),
        ({"format": "wmr-capture/1", "config": "r.yaml", "serial": {"y" * 5000: {"file": "a"}}}, "serial."),
        ("format: &a [[1,2,3,4,5,6,7,8,9]]\nx: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]\n", "format must be"),
        (
            "format: wmr-capture/1\nconfig: [&a [1,2,3,4,5,6,7,8], &b [*a,*a,*a,*a,*a,*a,*a,*a], [*b,*b,*b,*b]]\n",
            "config",
        ),
        ("format: wmr-capture/1\n" + "[" * 5000 + "]" * 5000 + "\n", "manifest.yaml"),
        (b"format: wmr-capture/1\nx: " + b"y" * 70_000 + b"\n", "larger than the 64 KiB"),
    ],
    ids=[
        "inf",
        "huge-int",
        "tiny-rate",
        "odd-keys",
        "long-format",
        "nul",
        "long-kind",
        "alias-format",
        "alias-config",
        "deep",
        "big",
    ],
)
def test_hostile_manifests_are_one_line(
    manifest: dict[object, object] | str | bytes,
    where: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    d = _capture(tmp_path / "cap", manifest if not isinstance(manifest, dict) else yaml.safe_dump(manifest))
    (d / "can.log").write_text("(1.0) can0 123#00\n", encoding="utf-8")
    (d / "s.bin").write_bytes(b"\x00" * 100)
    _one_line_error(*_replay(capsys, "cap")[::2], where)


@pytest.mark.parametrize(
    "name, content, where",
    [
        ("imu.log", b"(1.0) 00ff\n\xff\xff\xff\n", "imu.log:2 (byte 11)"),
        ("imu.log", b"(inf) 00ff\n", "imu.log:1"),
        ("imu.log", b"(1.0) " + b"0" * 100_000 + b"\n", "imu.log:1"),
    ],
    ids=["not-utf8", "inf", "long-line"],
)
def test_a_bad_serial_capture_names_its_line(
    name: str,
    content: bytes,
    where: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    d = _capture(
        tmp_path / "cap", {"format": "wmr-capture/1", "config": "r.yaml", "serial": {"imu": {"file": name}}}
    )
    (d / name).write_bytes(content)
    _one_line_error(*_replay(capsys, "cap")[::2], where)


def test_devices_and_huge_files_in_a_capture_end_fast_in_bounded_memory(tmp_path: Path) -> None:
    """The case that read /dev/urandom until MemoryError: now refused at once, under a 500 MB limit."""
    for name, spec in [
        ("can", {"can": {"file": "/dev/urandom"}}),
        ("bin", {"serial": {"position": {"file": "/dev/zero", "start_unix_s": 1.0}}}),
        ("log", {"serial": {"imu": {"file": "/dev/urandom"}}}),
        ("big", {"serial": {"position": {"file": "big.bin", "start_unix_s": 1.0}}}),
    ]:
        d = _capture(tmp_path / name, {"format": "wmr-capture/1", "config": "r.yaml", **spec})
        with (d / "big.bin").open("wb") as f:
            f.truncate(SERIAL_BIN_MAX_BYTES + 1)
        code, err, took = _replay_child(name, cwd=tmp_path)
        line = _one_line_error(code, err)
        assert took < 20.0, (name, took)
        assert ("not a regular file" in line) if name != "big" else ("larger than the 16 MiB" in line)


# ------------------------------------------------------------------ recordings (.mcap)


@pytest.mark.parametrize("seed", range(6))
def test_a_recording_of_random_bytes_is_one_line(
    seed: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rng = random.Random(seed)
    body = rng.randbytes(rng.choice([1, 7, 100, 5000, 300_000]))
    data = (b"\x89MCAP0\r\n" + body) if seed % 2 else body  # half of them with the MCAP magic
    Path("x.mcap").write_bytes(data)
    for args in (["x.mcap"], ["x.mcap", "--partial"]):
        _one_line_error(*_replay(capsys, *args)[::2], "x.mcap")


@pytest.mark.parametrize("fraction", [0.001, 0.01, 0.05, 0.3, 0.77, 0.999])
def test_a_cut_recording_is_one_line_and_partial_replays_what_is_there(
    fraction: float, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = KEPT.read_bytes()
    Path("cut.mcap").write_bytes(data[: int(len(data) * fraction)])
    _one_line_error(*_replay(capsys, "cut.mcap")[::2], "cut.mcap", "byte")
    code, out, err = _replay(capsys, "cut.mcap", "--partial")
    assert "Traceback" not in out + err
    if code == 2:
        _one_line_error(code, err, "cut.mcap")
    elif code == 1:  # a cut so early that no tick has all of its inputs
        assert "NOTHING COMPARED" in out, out
    else:  # what is there replays bit for bit
        assert code == 0 and "IDENTICAL" in out, out
        assert "every output of 0 ticks" not in out


@pytest.mark.parametrize("seed", range(4))
def test_a_corrupted_recording_is_one_line(
    seed: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rng = random.Random(seed)
    data = bytearray(KEPT.read_bytes())
    at = rng.randrange(8, len(data) - 64)
    data[at : at + 32] = rng.randbytes(32)
    Path("bad.mcap").write_bytes(bytes(data))
    _one_line_error(*_replay(capsys, "bad.mcap")[::2], "bad.mcap")


def test_a_device_or_a_huge_random_file_as_recording_ends_fast_in_bounded_memory(tmp_path: Path) -> None:
    (tmp_path / "big.mcap").write_bytes(b"\x89MCAP0\r\n" + os.urandom(64 * 1024))
    with (tmp_path / "big.mcap").open("r+b") as f:
        f.truncate(600 * 1024 * 1024)  # larger than the address space the child may use (sparse)
    for name, expect in [("/dev/urandom", "not a regular file"), ("big.mcap", "big.mcap")]:
        code, err, took = _replay_child(name, cwd=tmp_path)
        _one_line_error(code, err, expect)
        assert took < 20.0, (name, took)


def _first_tick_unfinished(src: Path, dst: Path) -> None:
    """The kept recording up to its first tick, which the run ended in (complete = false): a file
    that holds no complete tick, whatever the chunk layout of the kept file."""
    import dataclasses

    from mcap.reader import make_reader
    from mcap.writer import Writer
    from wmr.runtime.record import format as rf

    with src.open("rb") as f, dst.open("wb") as out:
        writer = Writer(out)
        writer.start()
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic,
                    channel.message_encoding,
                    schemas.get(channel.schema_id, 0),
                    channel.metadata,
                )
            data = message.data
            last = channel.topic == rf.TOPIC_TICKS
            if last:
                data = rf.encode_tick(dataclasses.replace(rf.decode_tick(data), complete=False))
            writer.add_message(channels[channel.id], message.log_time, data, message.publish_time)
            if last:
                break
        writer.finish()


def test_partial_recording_with_no_complete_tick_is_not_a_pass(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """It used to print "IDENTICAL: every output of 0 ticks" and exit 0."""
    cut = Path("cut.mcap")
    _first_tick_unfinished(KEPT, cut)
    assert read_recording(cut, partial=True).ticks
    code, out, err = _replay(capsys, str(cut), "--partial")
    assert code == 1, out + err
    assert "NOTHING COMPARED: the recording holds no complete tick" in out
    assert "IDENTICAL" not in out
    code, out, _ = _replay(capsys, str(cut), "--partial", "--json")
    r = json.loads(out)
    assert code == 1 and r["identical"] is False and r["compared_ticks"] == 0
