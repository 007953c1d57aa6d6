"""Recording at the driver interface: ``wmr run --record`` on the default configuration (fake drivers
fed from the simulated plant) records what the drivers hand the loop, and ``wmr replay`` replays it
through the estimator, controller and supervisor bit for bit (docs/replay.md).

Also: a changed reading diverges; the summary and its counters; a scripted drive fault (quick stop,
reset, re-enable) replays identically; the shipped configs/sim-emulated.yaml records the raw devices
and replays identically; a recording whose /config says another kind than it holds is refused.
"""

from __future__ import annotations

import dataclasses
import json
import os
import struct
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest
from rec_helpers import KEPT, ROOT, WMR
from wmr.runtime.record import driver_calls as dc
from wmr.runtime.record import format as rf

Rewrite = Callable[[str, bytes], bytes]


def _env(tmp: Path) -> dict[str, str]:
    """The runtime's lock in a directory of the test's own (another runtime on the machine is not
    this test's concern)."""
    xdg = tmp / "xdg"
    xdg.mkdir(mode=0o700, exist_ok=True)
    return {**os.environ, "XDG_RUNTIME_DIR": str(xdg)}


def _wmr(tmp: Path, *args: str, timeout: float = 90.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*WMR, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=_env(tmp)
    )


def _rewrite(src: Path, dst: Path, fn: Rewrite) -> None:
    """``src`` copied to ``dst`` with every message's data through ``fn(topic, data)``."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with src.open("rb") as f, dst.open("wb") as out:
        reader = make_reader(f)
        writer = Writer(out)
        writer.start()
        for m in reader.iter_metadata():
            writer.add_metadata(m.name, m.metadata)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic,
                    channel.message_encoding,
                    schemas.get(channel.schema_id, 0),
                    channel.metadata,
                )
            data = fn(channel.topic, message.data)
            writer.add_message(channels[channel.id], message.log_time, data, message.publish_time)
        writer.finish()


def _with_config(**changes: object) -> Rewrite:
    def fn(topic: str, data: bytes) -> bytes:
        if topic != rf.TOPIC_CONFIG:
            return data
        body = json.loads(data)
        body.update(changes)
        return json.dumps(body).encode()

    return fn


@pytest.fixture(scope="module")
def fake_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, object]]:
    """The default configuration (no --config: the embedded configs/sim.yaml, fake drivers) run as a
    real process for 2 s with --record; its JSON summary."""
    tmp = tmp_path_factory.mktemp("fake")
    out = tmp / "run.mcap"
    proc = _wmr(tmp, "run", "--record", str(out), "--duration", "2", "--no-status", "--json")
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out, json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_default_config_recording_replays_identically(fake_run: tuple[Path, dict[str, object]]) -> None:
    out, _ = fake_run
    proc = _wmr(out.parent, "replay", str(out))
    assert proc.returncode == 0, proc.stdout + proc.stderr[-2000:]
    assert "IDENTICAL: every output of" in proc.stdout
    proc = _wmr(out.parent, "replay", str(out), "--json")
    result = json.loads(proc.stdout)
    assert result["identical"] and result["compared_ticks"] == result["ticks_recorded"] > 500, result
    assert result["recording_kind"] == "driver_interface"


def test_the_summary_and_its_counters(fake_run: tuple[Path, dict[str, object]]) -> None:
    from wmr.runtime.record.reader import read_recording

    out, summary = fake_run
    recording = summary["recording"]
    assert isinstance(recording, dict)
    ticks = int(str(summary["ticks"]))
    assert recording["kind"] == "driver_interface" and recording["dropped"] == 0 and recording["gaps"] == 0
    assert recording["ticks"] == ticks and recording["bytes"] == out.stat().st_size
    rec = read_recording(out)
    assert rec.config["recording_kind"] == "driver_interface" and not rec.streams
    assert rec.config["interface"] == {
        "drives": "fake_drives",
        "position": "fake_stargazer",
        "imu": "fake_imu",
        "ranges": "fake_ranges",
        "obstacle": "fake_obstacle",
        "touch": "fake_touch",
    }
    assert sorted(rec.driver_calls) == ["drives", "imu", "obstacle", "position", "ranges", "touch"]
    assert rec.summary is not None
    counts = rec.summary["driver_calls"]
    drives = counts["drives"]
    # A command and a write a tick, more in the start-up (zero torque while waiting for a fix), one of
    # each in the shutdown (and a zero command before a quick stop, which a loaded machine's overruns
    # may cause).
    assert drives["command"] >= drives["write"] > ticks
    assert counts["imu"]["latest"] >= ticks and counts["position"]["take_fix"] >= ticks
    assert all(counts[k]["open"] == counts[k]["activate"] == counts[k]["close"] == 1 for k in counts)
    # Reads are written when they change: a new wheel sample each tick; the 200 Hz IMU's fewer.
    wheel = rec.driver_calls["drives"].reads[dc.LATEST]
    imu = rec.driver_calls["imu"].reads[dc.LATEST]
    assert ticks <= len(wheel) <= drives["latest"]
    assert 100 < len(imu) < 0.7 * len(wheel)  # 200 Hz against the 500 Hz loop (fewer when it misses ticks)
    sent = [it for items in rec.driver_calls["drives"].sent.values() for it in items]
    assert sum(1 for it in sent if it.call == dc.COMMAND) == drives["command"]
    # The file's topics, as Foxglove lists them.
    from mcap.reader import make_reader

    with out.open("rb") as f:
        summary_rec = make_reader(f).get_summary()
    assert summary_rec is not None
    topics = {c.topic for c in summary_rec.channels.values()}
    assert {"/drivers/drives/rx", "/drivers/drives/tx", "/drivers/imu/rx", "/ticks", "/config"} <= topics
    assert not any(t.startswith(("/can/", "/serial/")) for t in topics)


def _changed_wheel_rate(at_tick: int) -> Rewrite:
    """The right wheel's rate of the first wheel sample recorded in tick ``at_tick`` one ulp up."""
    done = []

    def fn(topic: str, data: bytes) -> bytes:
        if topic != "/drivers/drives/rx" or done:
            return data
        items = dc.decode_calls(data)
        for i, it in enumerate(items):
            if it.call == dc.LATEST and it.phase == 1 and it.tick == at_tick and it.values:
                v = list(it.values)
                (bits,) = struct.unpack("<q", struct.pack("<d", v[3]))
                (v[3],) = struct.unpack("<d", struct.pack("<q", bits + 1))
                items[i] = dataclasses.replace(it, values=tuple(v))
                done.append(i)
                return dc.encode_calls(items)
        return data

    return fn


def test_one_changed_reading_diverges(fake_run: tuple[Path, dict[str, object]], tmp_path: Path) -> None:
    out, _ = fake_run
    bad = tmp_path / "changed.mcap"
    _rewrite(out, bad, _changed_wheel_rate(400))
    proc = _wmr(tmp_path, "replay", str(bad))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "DIVERGED at tick 400 on /ticks tau_" in proc.stdout, proc.stdout
    assert "/drivers/drives/tx" in proc.stdout  # the torques written differ too


def test_a_recording_that_says_another_kind_is_refused(
    fake_run: tuple[Path, dict[str, object]], tmp_path: Path
) -> None:
    out, _ = fake_run
    raw = tmp_path / "raw-says-interface.mcap"
    _rewrite(KEPT, raw, _with_config(recording_kind="driver_interface"))
    proc = _wmr(tmp_path, "replay", str(raw))
    assert proc.returncode == 2 and "recording_kind driver_interface" in proc.stderr, proc.stderr
    assert "bus and port streams" in proc.stderr
    fake = tmp_path / "interface-says-raw.mcap"
    _rewrite(out, fake, _with_config(recording_kind="transport"))
    proc = _wmr(tmp_path, "replay", str(fake))
    assert proc.returncode == 2 and "recording_kind transport" in proc.stderr, proc.stderr
    newer = tmp_path / "newer.mcap"
    _rewrite(out, newer, _with_config(recording_kind="telepathy"))
    proc = _wmr(tmp_path, "replay", str(newer))
    assert proc.returncode == 2 and "'telepathy'" in proc.stderr and "update wmr-runtime" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_a_scripted_drive_fault_replays_identically(tmp_path: Path) -> None:
    """An EMCY of one drive (the fake's fault injection, through the recording's wrapper, as a scenario
    event does), then an operator reset and start: the quick stop, the fault reset and the re-enable
    are recorded and replayed."""
    from wmr.runtime.config.runtime_config import load_config
    from wmr.runtime.loop.clock import VirtualClock
    from wmr.runtime.loop.runtime import Runtime
    from wmr.runtime.loop.sdnotify import SdNotifier
    from wmr.runtime.record.reader import read_recording
    from wmr.runtime.record.recorder import start_recording
    from wmr.runtime.record.replay import replay_file
    from wmr.runtime.telemetry.config import TelemetryConfig

    cfg = dataclasses.replace(load_config(), telemetry=TelemetryConfig())
    path = tmp_path / "fault.mcap"
    rec = start_recording(path, cfg, realtime=False)
    clock = VirtualClock()

    def script(rt: Runtime, now_s: float) -> None:
        k = rt.stats.ticks
        if k == 300:
            rt.drivers.drives.inject_fault("EMCY 0x2310 (current, device output side)", wheel=0)  # type: ignore[union-attr]
        elif k == 700:
            rt.commands.put("reset", source="test")
        elif k == 720:
            rt.commands.put("start", source="test")

    rt = Runtime(
        cfg,
        rec.ports(clock=clock, sleep_until=clock.sleep_until, notifier=SdNotifier(None), tick_hooks=[script]),
    )
    summary = rt.run(2.5)
    assert rec.close(summary.reason).dropped == 0
    recording = read_recording(path)
    states = [t.state for t in recording.ticks]
    assert states[310] == "FAULT" and states[-1] in ("RUN", "SLOW"), sorted(set(states))
    sent = {it.call for items in recording.driver_calls["drives"].sent.values() for it in items}
    assert {dc.QUICK_STOP, dc.RESET_FAULT, dc.ACTIVATE} <= sent
    faults = [r.value for r in recording.driver_calls["drives"].reads[dc.FAULT]]
    assert faults[0] == "" and any(f.startswith("EMCY 0x2310") for f in faults)
    result = replay_file(path)
    assert result.identical, (result.first, result.mismatches)
    assert result.compared_ticks == len(recording.ticks)


def test_the_shipped_emulated_config_records_the_raw_devices(tmp_path: Path) -> None:
    from importlib.resources import files

    from wmr.runtime.record.reader import read_recording

    shipped = ROOT / "configs" / "sim-emulated.yaml"
    assert (Path(str(files("wmr.configs"))) / "sim-emulated.yaml").is_file()  # packaged with the configs
    check = _wmr(tmp_path, "check-config", str(shipped))
    assert check.returncode == 0 and "drives=emulated" in check.stdout, check.stdout + check.stderr
    out = tmp_path / "run.mcap"
    proc = _wmr(
        tmp_path, "run", "--config", str(shipped), "--record", str(out), "--duration", "2", "--no-status"
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "(at the driver interface)" not in proc.stdout
    rec = read_recording(out)
    assert rec.config["recording_kind"] == "transport" and not rec.driver_calls
    assert {s.owner for s in rec.streams.values()} == {"cia402", "sensorboard", "stargazer", "witmotion_imu"}
    proc = _wmr(tmp_path, "replay", str(out))
    assert proc.returncode == 0 and "IDENTICAL" in proc.stdout, proc.stdout + proc.stderr[-2000:]


def test_export_can_says_a_driver_interface_recording_has_no_bus_traffic(
    fake_run: tuple[Path, dict[str, object]], tmp_path: Path
) -> None:
    out, _ = fake_run
    proc = _wmr(tmp_path, "export-can", str(out), str(tmp_path / "x.log"))
    assert proc.returncode == 2 and "at the driver interface" in proc.stderr, proc.stderr


def test_a_writer_that_falls_behind_marks_the_gap_and_the_replay_compares_up_to_it(tmp_path: Path) -> None:
    """The disk stalls once (0.4 s) while the loop runs on fakes: calls are dropped and counted, the gap
    is marked, and the replay serves and compares what precedes it (identical up to the gap)."""
    import time

    from wmr.runtime.config.runtime_config import load_config
    from wmr.runtime.loop.runtime import Runtime
    from wmr.runtime.loop.sdnotify import SdNotifier
    from wmr.runtime.record.reader import read_recording
    from wmr.runtime.record.recorder import Recorder
    from wmr.runtime.record.replay import replay_file
    from wmr.runtime.telemetry.config import TelemetryConfig

    cfg = dataclasses.replace(load_config(), telemetry=TelemetryConfig())
    path = tmp_path / "gap.mcap"
    # Room for ~100 ms of calls (about 4 items a tick): the start-up and a loaded machine's writer lag
    # fit, the 0.4 s stall does not.
    rec = Recorder(path, cfg, buffer_items=400)
    writer = rec.writer
    add = writer.add_message
    stalled: list[bool] = []

    def add_message(channel: int, log_time: int, data: bytes) -> None:
        if not stalled and writer.ticks > 150:
            stalled.append(True)
            time.sleep(0.4)
        add(channel, log_time, data)

    writer.add_message = add_message  # type: ignore[method-assign]
    summary = Runtime(cfg, rec.ports(notifier=SdNotifier(None))).run(2.0)
    s = rec.close(summary.reason)
    assert stalled and s.dropped > 0 and s.gaps >= 1 and not s.error, s
    r = read_recording(path)
    gap_tick = r.first_gap_tick()
    assert gap_tick is not None and 100 < gap_tick <= len(r.ticks)  # ticks lost in the gap are cut off
    result = replay_file(path)
    assert result.identical and result.compared_ticks == gap_tick, (result.first, result.notes)
    assert any("gap(s)" in n for n in result.notes)


@pytest.mark.parametrize(
    "garbage", [b"", b"\xff" * 7, b"\x01\x00\x00\x00" + b"\x00" * 13 + b"\xff\xff\xff\x7f"]
)
def test_a_malformed_driver_call_message_is_one_line(
    fake_run: tuple[Path, dict[str, object]], tmp_path: Path, garbage: bytes
) -> None:
    out, _ = fake_run
    bad = tmp_path / "bad.mcap"
    _rewrite(out, bad, lambda topic, data: garbage if topic == "/drivers/imu/rx" else data)
    proc = _wmr(tmp_path, "replay", str(bad))
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "/drivers/imu/rx" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
