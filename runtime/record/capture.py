"""Replay from captures made without ``wmr run --record``: a ``candump -l`` log and serial captures.

A capture directory (docs/replay.md, "Captures"):

    capture/
      manifest.yaml      what is where, and when it starts
      can.log            ``candump -l can0`` (or ``-L``) on the robot's bus, started before ``wmr run``
      stargazer.bin      raw bytes of the StarGazer's TX line (a tap), no timestamps
      imu.log            or a timestamped serial capture: one ``(seconds) HEX`` line per chunk

    # manifest.yaml
    format: wmr-capture/1
    config: robot.yaml             # the configuration the robot ran (relative to this directory)
    start_unix_s: 1765620000.0     # optional: when to start (default: the first frame or byte)
    end_unix_s: 1765620030.0       # optional: when to stop (default: the last frame or byte)
    can:
      file: can.log
      channel: can0                # optional: the interface lines to take (default: all)
    serial:                        # by driver kind: position, imu
      position: {file: stargazer.bin, start_unix_s: 1765620000.0, bytes_per_s: 11520}
      imu: {file: imu.log}

What such a replay can and cannot do. It has no recorded outputs and no recorded ticks: it runs the
real drivers and the whole stack on a virtual clock that starts at ``start_unix_s``, and each input
arrives at its timestamp: a frame is returned by ``recv()`` once the clock has passed its time
(a blocking ``recv(timeout)`` moves the clock to the next frame, or by the timeout), serial bytes
likewise. A CAN log carries the time of every frame (the kernel's), so the drives' and the board's
traffic arrives as it did; for the drives to start, the log must hold their boot-up and the SDO
answers (start candump before the runtime). Raw serial captures carry no timestamps at all: they
can only be replayed **by byte rate** (byte i at ``start_unix_s + i / bytes_per_s``, default the
line rate, baud / 10): a sensor that sends in bursts (the StarGazer at 10 Hz, the IMU at 200 Hz)
has its bursts spread evenly, so fixes and samples arrive at invented times. Use timestamped serial
captures where you can. Nothing is compared (there is nothing to compare against): the replay
reports what the stack did (ticks, safety states, torques). ``--record-out FILE.mcap`` records that
run as a wmr recording, which ``wmr replay FILE.mcap`` then reproduces bit for bit (a baseline).

The inputs, the virtual clock and the buses and ports serving them (the drivers' own clock
included): runtime/record/capture_transport.py.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wmr.drivers.candump import LoggedFrame, ParseError, parse_line
from wmr.drivers.errors import DriverError
from wmr.runtime.boundedio import InputFileError, MiB, read_bytes, read_text, short, text_lines
from wmr.runtime.log import Log
from wmr.runtime.ports import robot_ports
from wmr.runtime.record.capture_transport import Capture, CaptureTransportFactory, SerialCapture, VirtualTime

FORMAT = "wmr-capture/1"
# Bounds on what a capture's files may be (docs/replay.md): memory and time stay bounded whatever they hold.
MANIFEST_MAX_BYTES = 64 * 1024
CAN_LOG_MAX_BYTES = 64 * MiB  # ~1.5 million frames: about 8 minutes of the robot's bus
CAN_LINE_MAX_BYTES = 256  # a CAN FD line of 64 data bytes is about 170
SERIAL_BIN_MAX_BYTES = 16 * MiB  # 24 minutes of the StarGazer at 11520 bytes/s
SERIAL_LOG_MAX_BYTES = 64 * MiB
SERIAL_LINE_MAX_BYTES = 64 * 1024
MAX_UNIX_S = 1e11  # a timestamp past the year 5000 is not one


class CaptureError(Exception):
    """The capture directory cannot be replayed (exit 2); the message says what and where."""


# ---------------------------------------------------------------------------------------- inputs


def _read_yaml(path: Path) -> dict[str, Any]:
    import yaml

    try:
        data = yaml.safe_load(read_text(path, MANIFEST_MAX_BYTES, "capture manifest"))
    except InputFileError as exc:
        raise CaptureError(str(exc)) from None
    except yaml.MarkedYAMLError as exc:
        m = exc.problem_mark
        where = f"{path}:{m.line + 1}:{m.column + 1}" if m is not None else str(path)
        raise CaptureError(f"{where}: not valid YAML: {short(exc.problem)}") from None
    except (yaml.YAMLError, RecursionError) as exc:
        raise CaptureError(f"{path}: not valid YAML: {type(exc).__name__}") from None
    if not isinstance(data, dict):
        raise CaptureError(f"{path}: expected a mapping of keys")
    return data


def _seconds(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | float) or not -MAX_UNIX_S < value < MAX_UNIX_S:
        raise CaptureError(f"{where}: expected a time in seconds, got {short(value)}")
    return round(float(value) * 1e9)


def _line_rate_bytes_per_s(config_path: Path, kind: str) -> float:
    """A raw capture's byte rate when the manifest gives none: the serial line's, 8N1 (ten bit times
    a byte), at the baud rate the capture's configuration gives its driver (else the driver's default)."""
    import yaml
    from wmr.drivers import registry

    baud: Any = None
    try:
        cfg = yaml.safe_load(read_text(config_path, MANIFEST_MAX_BYTES * 16, "configuration"))
        settings = cfg["drivers"][kind]["settings"]
        baud = settings.get("baudrate") if isinstance(settings, dict) else None
    except (InputFileError, yaml.YAMLError, KeyError, TypeError):
        pass  # the configuration's own errors are reported when the replay reads it
    if isinstance(baud, bool) or not isinstance(baud, int) or baud <= 0:
        backend = {"position": "stargazer", "imu": "witmotion"}[kind]
        baud = registry.settings_type(kind, backend)().baudrate
    return float(baud) / 10.0


def _file_in(directory: Path, name: str, where: str) -> Path:
    if not name or "\0" in name or len(name) > 1024:
        raise CaptureError(f"{where}: expected a file name, got {short(name)}")
    return directory / name


def _serial_log(path: Path) -> tuple[bytes, list[tuple[int, int]]]:
    out = bytearray()
    chunks: list[tuple[int, int]] = []
    last = -1
    what = "timestamped capture ('(seconds) HEX' lines; raw bytes: .bin)"
    for i, line in text_lines(path, SERIAL_LOG_MAX_BYTES, SERIAL_LINE_MAX_BYTES, what):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        stamp, _, payload = s.partition(" ")
        if not (stamp.startswith("(") and stamp.endswith(")")):
            raise CaptureError(f"{path}:{i}: expected '(seconds) HEX', got {s[:60]!r}")
        try:
            t = _seconds(float(stamp[1:-1]), "")
            data = bytes.fromhex(payload.strip())
        except (ValueError, CaptureError):
            raise CaptureError(f"{path}:{i}: bad time or hex in {s[:60]!r}") from None
        if t < last:
            raise CaptureError(f"{path}:{i}: time goes backwards")
        last = t
        out += data
        chunks.append((t, len(out)))
    return bytes(out), chunks


def load_capture(directory: Path) -> Capture:
    manifest_path = directory / "manifest.yaml"
    if not manifest_path.is_file():
        raise CaptureError(f"{directory}: no manifest.yaml (a capture directory needs one: docs/replay.md)")
    m = _read_yaml(manifest_path)
    if m.get("format") != FORMAT:
        raise CaptureError(f"{manifest_path}: format must be {FORMAT!r}, got {short(m.get('format'))}")
    unknown = {str(k) for k in m} - {"format", "config", "start_unix_s", "end_unix_s", "can", "serial"}
    if unknown:
        raise CaptureError(f"{manifest_path}: unknown key(s) {short(', '.join(sorted(unknown)))}")
    cfg_name = m.get("config")
    if not isinstance(cfg_name, str):
        raise CaptureError(
            f"{manifest_path}: config: the runtime configuration file to replay with is required"
        )
    config_path = _file_in(directory, cfg_name, f"{manifest_path}: config")
    frames: list[LoggedFrame] = []
    frame_ns: list[int] = []
    can_sec = m.get("can")
    if can_sec is not None:
        if not isinstance(can_sec, dict) or not isinstance(can_sec.get("file"), str):
            raise CaptureError(f"{manifest_path}: can: expected {{file: can.log, channel: can0}}")
        path = _file_in(directory, can_sec["file"], f"{manifest_path}: can.file")
        channel = can_sec.get("channel")
        try:
            for i, line in text_lines(path, CAN_LOG_MAX_BYTES, CAN_LINE_MAX_BYTES, "candump log"):
                item = parse_line(line, i)
                if isinstance(item, ParseError):
                    raise CaptureError(f"{path}:{i}: {item.reason}: {item.text[:60]!r}")
                if item is None or (channel is not None and item.channel != channel):
                    continue
                if not -MAX_UNIX_S < item.t_s < MAX_UNIX_S:
                    raise CaptureError(f"{path}:{i}: timestamp {short(item.t_s)} is not a time")
                frames.append(item)
        except InputFileError as exc:
            raise CaptureError(str(exc)) from None
        frames.sort(key=lambda f: f.t_s)
        frame_ns = [round(f.t_s * 1e9) for f in frames]
    serial: dict[str, SerialCapture] = {}
    ser_sec = m.get("serial") or {}
    if not isinstance(ser_sec, dict):
        raise CaptureError(f"{manifest_path}: serial: expected a mapping of driver kinds (position, imu)")
    for kind, spec in ser_sec.items():
        if kind not in ("position", "imu"):
            raise CaptureError(
                f"{manifest_path}: serial.{short(kind)}: the serial drivers are position and imu"
            )
        where = f"{manifest_path}: serial.{kind}"
        if not isinstance(spec, dict) or not isinstance(spec.get("file"), str):
            raise CaptureError(f"{where}: expected {{file: ..., start_unix_s: ..., bytes_per_s: ...}}")
        path = _file_in(directory, spec["file"], f"{where}.file")
        if path.suffix == ".bin":
            try:
                raw = read_bytes(path, SERIAL_BIN_MAX_BYTES, "raw serial capture")
            except InputFileError as exc:
                raise CaptureError(str(exc)) from None
            start = spec.get("start_unix_s", m.get("start_unix_s"))
            if start is None:
                raise CaptureError(f"{where}: a raw capture (.bin) needs start_unix_s (it has no timestamps)")
            rate = spec.get("bytes_per_s")
            if rate is None:
                rate = _line_rate_bytes_per_s(config_path, kind)
            elif isinstance(rate, bool) or not isinstance(rate, int | float) or not 1 <= rate <= 1e9:
                raise CaptureError(f"{where}.bytes_per_s: expected a rate of 1 to 1e9, got {short(rate)}")
            serial[kind] = SerialCapture(raw, _seconds(start, f"{where}.start_unix_s"), 1e9 / float(rate))
        else:
            try:
                data, chunks = _serial_log(path)
            except InputFileError as exc:
                raise CaptureError(str(exc)) from None
            serial[kind] = SerialCapture(data, chunks=chunks)
    starts = frame_ns[:1] + [t for s in serial.values() if (t := s.first_ns()) is not None]
    ends = frame_ns[-1:] + [t for s in serial.values() if (t := s.last_ns()) is not None]
    if not starts:
        raise CaptureError(f"{manifest_path}: no input at all (no can, no serial capture)")
    start_ns = (
        _seconds(m["start_unix_s"], f"{manifest_path}: start_unix_s") if "start_unix_s" in m else min(starts)
    )
    end_ns = _seconds(m["end_unix_s"], f"{manifest_path}: end_unix_s") if "end_unix_s" in m else max(ends)
    if end_ns <= start_ns:
        raise CaptureError(f"{manifest_path}: the capture ends before it starts")
    return Capture(directory, config_path, frames, frame_ns, serial, start_ns, end_ns)


# ---------------------------------------------------------------------------------------- replay


@dataclass(slots=True)
class CaptureResult:
    directory: str
    ticks: int
    duration_s: float
    wall_s: float
    ended: str
    states: dict[str, int]
    first_run_tick: int | None
    torque_rms_nm: float
    frames_read: int
    serial_bytes: dict[str, int]
    logs: list[str]
    recording: str = ""
    stalled: bool = False  # a driver's wait stalled on the capture's clock (ended says where)

    def as_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d.pop("logs")
        return d


def replay_capture_dir(
    directory: Path, *, other: Path | None = None, realtime: bool = False, record_out: Path | None = None
) -> CaptureResult:
    from wmr.runtime.config.runtime_config import load_config
    from wmr.runtime.config.tools import ConfigError
    from wmr.runtime.loop.runtime import Runtime, StartupError
    from wmr.runtime.loop.sdnotify import SdNotifier
    from wmr.runtime.record.replay_config import PACING_SETTINGS
    from wmr.runtime.telemetry.config import TelemetryConfig

    cap = load_capture(directory)
    path = other if other is not None else cap.config_path
    try:
        cfg = load_config(path)
    except ConfigError as exc:
        raise CaptureError(f"{path}: {exc}") from None
    fakes = [k for k, d in cfg.drivers.items() if d.backend == "fake"]
    if fakes or cfg.sim is not None:
        raise CaptureError(
            f"{path}: a capture is replayed through the real drivers (no sim section, no fake backends)"
        )
    drivers = {}
    for kind, d in cfg.drivers.items():
        pacing = PACING_SETTINGS.get((kind, d.backend), ())
        s = dataclasses.replace(d.settings, **{n: 0.0 for n in pacing}) if pacing else d.settings
        drivers[kind] = dataclasses.replace(d, settings=s)
    from wmr.runtime.loop.realtime import RealtimeConfig

    cfg = dataclasses.replace(
        cfg,
        drivers=drivers,
        telemetry=TelemetryConfig(),
        loop=dataclasses.replace(cfg.loop, realtime=RealtimeConfig()),
    )
    clock = VirtualTime(cap.start_ns)
    state = {"started": False}
    factory = CaptureTransportFactory(cap, cfg, clock, lambda: state["started"])
    states: dict[str, int] = {}
    first_run: list[int] = []
    tau2 = [0.0, 0]
    wall0 = time.monotonic_ns()

    def on_start(runtime: Runtime, now_s: float) -> None:
        state["started"] = True
        if clock.now_ns >= cap.end_ns:
            clock.ended = True
            runtime.request_stop("end of the capture")
        if realtime:
            from wmr.runtime.loop.clock import sleep_until_ns

            sleep_until_ns(wall0 + (clock.now_ns - cap.start_ns))

    def on_end(tick: int, now_s: float, tau_r: float, tau_l: float, st: str) -> None:
        states[st] = states.get(st, 0) + 1
        if st in ("RUN", "SLOW") and not first_run:
            first_run.append(tick)
        tau2[0] += tau_r * tau_r + tau_l * tau_l
        tau2[1] += 2

    logs = io.StringIO()
    given: dict[str, Any] = {
        "notifier": SdNotifier(None),
        "tick_hooks": [on_start],
        "tick_observers": [on_end],
        "log": Log(logs),  # the stack's lines are the result's, not mixed into ours
    }
    rec = None
    if record_out is not None:
        from wmr.runtime.record.recorder import Recorder

        rec = Recorder(record_out, cfg, realtime=False, inner_factory=factory)
        ports = rec.ports(clock=clock, sleep_until=clock.sleep_until, **given)
    else:
        ports = robot_ports(cfg, transports=factory, clock=clock, sleep_until=clock.sleep_until, **given)
    rt = Runtime(cfg, ports)
    ended = ""
    t0 = time.perf_counter()
    try:
        summary = rt.run(None)
        ended = summary.reason
    except (StartupError, DriverError) as exc:
        ended = f"{type(exc).__name__}: {exc}"
    wall = time.perf_counter() - t0
    if factory.stalls and factory.stalls[0] not in ended:  # (a start-up error already says it)
        ended = f"{ended}; {factory.stalls[0]}"
    rec_text = ""
    if rec is not None:
        rec_text = rec.close(ended).text()
    ticks = sum(states.values())
    return CaptureResult(
        str(directory),
        ticks,
        ticks / cfg.loop.rate_hz,
        wall,
        ended,
        states,
        first_run[0] if first_run else None,
        math.sqrt(tau2[0] / tau2[1]) if tau2[1] else 0.0,
        sum(b.received for b in factory.buses),
        {k: s._pos for k, s in factory.serials.items()},
        [line for line in logs.getvalue().splitlines() if line],
        rec_text,
        bool(factory.stalls),
    )


def replay_capture(
    directory: Path, *, other: Path | None = None, realtime: bool = False, as_json: bool = False,
    record_out: Path | None = None,
) -> int:  # fmt: skip
    """``wmr replay DIR``: exit 0 when the stack ran to the end of the capture, 1 when it did not start
    or a driver's wait stalled on the capture's clock."""
    r = replay_capture_dir(directory, other=other, realtime=realtime, record_out=record_out)
    ok = r.ticks > 0 and not r.stalled and not r.ended.startswith(("StartupError", "Driver"))
    if as_json:
        print(json.dumps(r.as_dict()))
        return 0 if ok else 1
    states = ", ".join(f"{k} {v}" for k, v in sorted(r.states.items())) or "none"
    print(
        f"replay of capture {r.directory}: {r.ticks} ticks ({r.duration_s:.3f} s) in {r.wall_s:.3f} s; "
        f"ended: {r.ended}"
    )
    print("  nothing to compare (a capture has no recorded outputs); what the stack did:")
    first_run = "never" if r.first_run_tick is None else r.first_run_tick
    print(f"  safety states (ticks): {states}; first RUN tick: {first_run}")
    print(
        f"  torque RMS {r.torque_rms_nm:.4g} N m; CAN frames read {r.frames_read}; serial bytes read {r.serial_bytes}"
    )
    if r.recording:
        print(f"  {r.recording}")
    if not ok:
        for line in r.logs[-5:]:
            print(f"  log: {line}", file=sys.stderr)
    return 0 if ok else 1
