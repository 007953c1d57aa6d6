"""The recorder's other paths: a writer that falls behind (drops counted, gaps marked, the replay
compares up to the gap), library errors recorded and raised again, capture directories, refusals."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import can
import pytest
import yaml
from rec_helpers import KEPT, emulated_yaml
from wmr.drivers import transport
from wmr.runtime.cli.main import main
from wmr.runtime.config.runtime_config import RuntimeConfig, load_config
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.loop.sdnotify import SdNotifier
from wmr.runtime.ports import robot_ports
from wmr.runtime.record.export import export_can
from wmr.runtime.record.reader import read_recording
from wmr.runtime.record.recorder import Recorder, start_recording
from wmr.runtime.record.recording import ErrorItem, item_wall_ns
from wmr.runtime.record.replay import replay_file


def _cfg(tmp_path: Path) -> RuntimeConfig:
    path = tmp_path / "emulated.yaml"
    path.write_text(yaml.safe_dump(emulated_yaml()), encoding="utf-8")
    return load_config(path)


def _record(
    path: Path, cfg: RuntimeConfig, seconds: float, recorder: Recorder | None = None, **kw: Any
) -> Recorder:
    rec = recorder if recorder is not None else Recorder(path, cfg, **kw)
    summary = Runtime(cfg, rec.ports(notifier=SdNotifier(None))).run(seconds)
    rec.close(summary.reason)
    return rec


class _StallingRecorder(Recorder):
    """The disk stalls once (0.4 s) while the loop runs: the writer falls behind."""

    stalled = False

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        writer = self.writer
        add = writer.add_message

        def add_message(channel: int, log_time: int, data: bytes) -> None:
            if not self.stalled and writer.ticks > 150:
                self.stalled = True
                time.sleep(0.4)
            add(channel, log_time, data)

        writer.add_message = add_message  # type: ignore[method-assign]


def test_a_writer_that_falls_behind_drops_counts_and_marks_the_gap(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = _cfg(tmp_path)
    path = tmp_path / "gap.mcap"
    # Room for ~60 ms of inputs: a loaded machine's own writer lag fits, the 0.4 s stall does not.
    rec = _StallingRecorder(path, cfg, buffer_items=1200)
    _record(path, cfg, 2.0, rec)  # long enough after the stall for the writer to catch up on a slow machine
    s = rec.close()
    assert rec.stalled
    assert s.dropped > 0 and s.gaps >= 1 and not s.error, s
    assert "inputs dropped" in s.text()
    r = read_recording(path)
    assert r.gaps and sum(int(g["dropped"]) for g in r.gaps) == s.dropped
    gap_tick = r.first_gap_tick()
    # The ticks before the gap are what can be replayed: when the gap lost /ticks messages too, the
    # reader stops at the first missing one (gap_tick == len(r.ticks)).
    assert gap_tick is not None and 100 < gap_tick <= len(r.ticks)
    code = main(["replay", str(path)])
    out = capsys.readouterr().out
    assert code == 0, out  # identical up to the gap
    assert "gap(s)" in out and f"compared up to tick {gap_tick - 1} only" in out
    assert f"every output of {gap_tick} ticks" in out


def test_a_tiny_buffer_loses_the_start_up_and_nothing_can_be_compared(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = _cfg(tmp_path)
    path = tmp_path / "tiny.mcap"
    rec = _record(path, cfg, 0.3, buffer_items=8)
    s = rec.close()
    assert s.dropped > 0 and s.gaps >= 1
    assert main(["replay", str(path)]) == 1
    out = capsys.readouterr().out
    assert "no tick could be compared" in out


class _FlakyBus(can.BusABC):
    """A virtual bus whose TX queue is full on every 40th send (ENOBUFS), as SocketCAN's can be."""

    def __init__(self, inner: can.BusABC) -> None:
        super().__init__(channel="flaky")
        self._inner = inner
        self._n = 0

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self._inner.recv(timeout)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._n += 1
        # Every 40th send once the loop runs: the loop's sends are what this test is about (a send lost
        # in the blocking start-up makes the driver wait out an SDO timeout: test_driver_clock.py).
        if self._n > 400 and self._n % 40 == 0:
            raise can.CanOperationError("Failed to transmit: No buffer space available", error_code=105)
        self._inner.send(msg, timeout)

    def shutdown(self) -> None:
        self._inner.shutdown()
        super().shutdown()


class _FlakyFactory(transport.TransportFactory):
    def open_can_bus(self, interface: str, channel: str, *, owner: str = "", **kwargs: Any) -> can.BusABC:
        bus = super().open_can_bus(interface, channel, owner=owner, **kwargs)
        return _FlakyBus(bus) if owner == "cia402" else bus


def test_send_errors_are_recorded_and_raised_again_at_the_same_sends(tmp_path: Path) -> None:
    cfg = _cfg(tmp_path)
    path = tmp_path / "flaky.mcap"
    _record(path, cfg, 0.8, inner_factory=_FlakyFactory())
    rec = read_recording(path)
    errors = [e for items in rec.streams["cia402"].tx.values() for e in items if isinstance(e, ErrorItem)]
    assert len(errors) > 10
    result = replay_file(path)
    assert result.identical, (result.first, result.mismatches)


def test_a_capture_directory_replays_and_records_a_baseline(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = read_recording(KEPT)
    cap = tmp_path / "capture"
    cap.mkdir()
    with (cap / "can.log").open("w", encoding="utf-8") as f:
        export_can(rec, f)
    kinds = {"stargazer": "position", "witmotion_imu": "imu"}
    serial: dict[str, Any] = {}
    for s in rec.streams.values():
        if s.kind == "serial":
            lines = [f"({item_wall_ns(rec, it) / 1e9:.6f}) {it.data.hex()}" for _, it in s.rx_times]
            (cap / f"{kinds[s.owner]}.log").write_text("\n".join(lines) + "\n", encoding="utf-8")
            serial[kinds[s.owner]] = {"file": f"{kinds[s.owner]}.log"}
    robot = yaml.safe_load(str(rec.config["yaml"]))
    robot.pop("sim")
    robot["telemetry"] = {"enabled": False}
    robot["drivers"] = {
        k: {"backend": v["backend"], "settings": v["settings"]} for k, v in rec.config["drivers"].items()
    }
    (cap / "robot.yaml").write_text(yaml.safe_dump(robot), encoding="utf-8")
    end = rec.tick_log_ns[-1] / 1e9 - 0.05  # before the recorded shutdown (the drives disabled)
    manifest = {
        "format": "wmr-capture/1",
        "config": "robot.yaml",
        "end_unix_s": end,
        "can": {"file": "can.log"},
        "serial": serial,
    }
    (cap / "manifest.yaml").write_text(yaml.safe_dump(manifest), encoding="utf-8")
    baseline = tmp_path / "baseline.mcap"
    assert main(["replay", str(cap), "--record-out", str(baseline)]) == 0
    out = capsys.readouterr().out
    assert "nothing to compare" in out and "RUN" in out and "FAULT" not in out
    assert main(["replay", str(baseline)]) == 0  # the capture's replay, recorded, replays bit for bit
    assert "IDENTICAL" in capsys.readouterr().out
    (cap / "manifest.yaml").write_text("format: wmr-capture/1\n", encoding="utf-8")
    assert main(["replay", str(cap)]) == 2
    assert "config" in capsys.readouterr().err


def test_recording_to_a_bad_path_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "e.yaml"
    cfg.write_text(yaml.safe_dump(emulated_yaml()), encoding="utf-8")
    assert main(["run", "--config", str(cfg), "--record", str(tmp_path / "no" / "such" / "dir.mcap")]) == 2
    assert "--record" in capsys.readouterr().err
    # The fake robot is recorded at its drivers' interface (tests/runtime/record/test_interface_recording.py).
    rec = start_recording(tmp_path / "y.mcap", load_config())
    assert rec.kind == "driver_interface"
    rec.close()


def test_each_runtime_opens_its_devices_through_its_own_transports(tmp_path: Path) -> None:
    """No process-wide factory: a recorded run's buses and ports are recorded, a second runtime's
    in the same process (with the default transports) are not."""
    cfg = _cfg(tmp_path)
    rec = Recorder(tmp_path / "own.mcap", cfg)
    recorded = Runtime(cfg, rec.ports(notifier=SdNotifier(None)))
    plain = Runtime(cfg, robot_ports(cfg, notifier=SdNotifier(None)))
    recorded.run(0.3)
    plain.run(0.3)
    rec.close()
    owners = sorted(s.owner for s in rec.streams)
    assert owners == ["cia402", "sensorboard", "stargazer", "witmotion_imu"], owners
    assert plain.drivers is not None
    assert all(
        not type(getattr(d, "_bus", None)).__name__.startswith("Recording") for d in plain.drivers.all()
    )
