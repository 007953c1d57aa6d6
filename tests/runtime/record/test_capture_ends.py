"""A capture replay ends in bounded time however the capture ends (docs/replay.md, "Captures").

The capture is the kept 2 s recording of the emulated robot exported as test_capture.py exports it
(candump log, timestamped serial logs, the real drivers' configuration). Cut short, or ended by its
manifest while the drives are enabled, its replay must end and say what ended it: every replay here
runs in a child process or a thread with a timeout, so one that spins fails instead of hanging.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
from rec_helpers import KEPT, ROOT, WMR
from wmr.drivers.cia402.driver import Cia402Drives
from wmr.drivers.cia402.protocol import PowerState
from wmr.runtime.record import capture_transport
from wmr.runtime.record.capture import FORMAT, CaptureResult, replay_capture_dir
from wmr.runtime.record.export import export_can
from wmr.runtime.record.reader import read_recording
from wmr.runtime.record.recording import item_wall_ns

TIMEOUT_S = 60.0  # a replay here takes about a second; one that spins is stopped here
SERIAL_KINDS = {"stargazer": "position", "witmotion_imu": "imu"}


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, float]:
    """The kept recording as a capture directory, and its first tick's time (s since the epoch)."""
    rec = read_recording(KEPT)
    cap = tmp_path_factory.mktemp("capture")
    with (cap / "can.log").open("w", encoding="utf-8") as f:
        export_can(rec, f)
    serial: dict[str, Any] = {}
    for s in rec.streams.values():
        if s.kind == "serial":
            kind = SERIAL_KINDS[s.owner]
            lines = [f"({item_wall_ns(rec, it) / 1e9:.6f}) {it.data.hex()}\n" for _, it in s.rx_times]
            (cap / f"{kind}.log").write_text("".join(lines), "utf-8")
            serial[kind] = {"file": f"{kind}.log"}
    robot = yaml.safe_load(str(rec.config["yaml"]))
    robot.pop("sim")
    robot["telemetry"] = {"enabled": False}
    robot["drivers"] = {
        k: {"backend": v["backend"], "settings": v["settings"]} for k, v in rec.config["drivers"].items()
    }
    (cap / "robot.yaml").write_text(yaml.safe_dump(robot), encoding="utf-8")
    manifest = {"format": FORMAT, "config": "robot.yaml", "can": {"file": "can.log"}, "serial": serial}
    (cap / "manifest.yaml").write_text(yaml.safe_dump(manifest), encoding="utf-8")
    return cap, rec.tick_log_ns[0] / 1e9


def _variant(base: tuple[Path, float], tmp_path: Path, *, end_after_s: float | None = None) -> Path:
    d = Path(shutil.copytree(base[0], tmp_path / "capture"))
    if end_after_s is not None:
        m = yaml.safe_load((d / "manifest.yaml").read_text(encoding="utf-8"))
        m["end_unix_s"] = base[1] + end_after_s
        (d / "manifest.yaml").write_text(yaml.safe_dump(m), encoding="utf-8")
    return d


def _keep(path: Path, pred: Callable[[int, str], bool]) -> None:
    """Cut a log: keep its lines up to the first for which pred(index, line) fails."""
    kept: list[str] = []
    for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(keepends=True)):
        if not pred(i, line):
            break
        kept.append(line)
    path.write_text("".join(kept), encoding="utf-8")


def _bounded(run: Callable[[], CaptureResult]) -> CaptureResult:
    """run() in a thread; fails if it has not returned in TIMEOUT_S (the thread is left spinning)."""
    out: list[CaptureResult | BaseException] = []

    def target() -> None:
        try:
            out.append(run())
        except BaseException as exc:  # re-raised below, in the test's thread
            out.append(exc)

    thread = threading.Thread(target=target, name="capture-replay", daemon=True)
    thread.start()
    thread.join(TIMEOUT_S)
    assert not thread.is_alive(), f"the capture replay did not end in {TIMEOUT_S:g} s"
    (got,) = out
    if isinstance(got, BaseException):
        raise got
    return got


# ------------------------------------------------------------------ the capture ends while the robot runs


@pytest.mark.parametrize("end_after_s", [0.2, 0.3, 0.7, 1.5])
def test_a_capture_that_ends_with_the_drives_enabled_ends(
    base: tuple[Path, float], tmp_path: Path, end_after_s: float
) -> None:
    """The replay's shutdown disables drives that the capture shows enabled to its last frame: the
    stop is never confirmed and the driver's wait must end at its deadline (it spun in
    ``deactivate`` where its clock landed exactly on the deadline: 0.2, 0.3 and 0.7 s here)."""
    d = _variant(base, tmp_path, end_after_s=end_after_s)
    proc = subprocess.run(
        [*WMR, "replay", str(d), "--json"], cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT_S
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout)
    assert out["ended"] == "end of the capture" and out["stalled"] is False
    assert out["ticks"] >= end_after_s * 500 and out["states"].get("RUN", 0) > 0


# ------------------------------------------------------------------ the capture ends inside a start-up


def _first(path: Path, text: str) -> int:
    return next(i for i, line in enumerate(path.read_text(encoding="utf-8").splitlines()) if text in line)


@pytest.mark.parametrize(
    ("cut", "ended"),
    [
        ("can: in the SDO configuration", "cia402: node 1: no SDO answer for 0x1801:2"),
        ("can: before the state machine", "cia402: drives did not reach switched on"),
        ("position: after CalcStop", "no answer to CalcStart after 6 attempt(s)"),
        ("position: nothing", "no answer to CalcStop after 6 attempt(s)"),
    ],
)
def test_a_capture_that_ends_inside_a_drivers_start_up_fails_it(
    base: tuple[Path, float], tmp_path: Path, cut: str, ended: str
) -> None:
    """The capture ends (its last input) inside a driver's blocking start-up: the CiA 402 SDO
    configuration or state machine, the StarGazer's handshake. Each wait ends at its deadline on
    the capture's clock and the start-up fails saying which."""
    d = _variant(base, tmp_path)
    if cut.startswith("can: in the SDO"):
        # The boot-ups, heartbeats and the first 17 SDO answers of node 1 (counted, not a line count:
        # how the bus interleaves the heartbeats is the recording's, not the driver's).
        answers = [
            i
            for i, line in enumerate((d / "can.log").read_text(encoding="utf-8").splitlines())
            if " 581#" in line
        ]
        _keep(d / "can.log", lambda i, line: i <= answers[16])
    elif cut.startswith("can: before"):
        first_tpdo = _first(d / "can.log", " 181#")
        _keep(d / "can.log", lambda i, line: i < first_tpdo)  # configured, no statusword yet
    else:
        _keep(d / "position.log", lambda i, line: cut.endswith("CalcStop") and i < 1)
    r = _bounded(lambda: replay_capture_dir(d))
    assert r.ticks == 0 and r.ended.startswith("StartupError: driver start-up failed: "), r.ended
    assert ended in r.ended and not r.stalled


def test_a_capture_without_imu_samples_runs_and_ends(base: tuple[Path, float], tmp_path: Path) -> None:
    """The WitMotion start-up only writes its configuration (no wait): without a sample the stack
    runs on, the safety stage holds the robot stopped, and the replay ends with the capture."""
    d = _variant(base, tmp_path, end_after_s=0.3)
    _keep(d / "imu.log", lambda i, line: False)
    r = _bounded(lambda: replay_capture_dir(d))
    assert r.ended == "end of the capture" and r.ticks > 100 and not r.stalled
    assert r.serial_bytes["imu"] == 0 and r.states == {"STOP": r.ticks}


# ------------------------------------------------------------------ a wait that never waits


@pytest.mark.parametrize("phase", ["start-up", "shutdown"])
def test_a_busy_wait_on_the_capture_clock_ends_with_the_stall_named(
    base: tuple[Path, float], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, phase: str
) -> None:
    """A driver's wait that neither receives nor sleeps (here CiA 402's state machine with a broken
    receive) never sees its deadline pass on the capture's clock: the clock says so after
    STALL_READS reads, and the replay ends naming the driver and the phase (exit 1)."""
    real_pump = Cia402Drives._pump

    def busy(self: Cia402Drives, deadline: float, done: Callable[[Any], bool]) -> bool:
        in_phase = self._started if phase == "start-up" else self._target == PowerState.OPERATION_ENABLED
        if in_phase and not self._active:
            return False  # at once: neither a receive nor a sleep
        return real_pump(self, deadline, done)

    monkeypatch.setattr(Cia402Drives, "_pump", busy)
    monkeypatch.setattr(capture_transport, "STALL_READS", 5000)
    d = _variant(base, tmp_path, end_after_s=0.3)
    r = _bounded(lambda: replay_capture_dir(d))
    assert r.stalled
    stall = "the drivers' clock stood still at "
    if phase == "start-up":
        assert r.ticks == 0 and r.ended.startswith("StartupError: driver start-up failed: "), r.ended
        assert "cia402's open (_drive_to) stalled in the start-up: " + stall in r.ended
        assert r.ended.count(stall) == 1
    else:
        assert r.ticks > 100
        assert r.ended.startswith(
            "end of the capture; cia402's deactivate (_drive_to) stalled after the end "
        )
        assert any(
            "event=deactivate_failed driver=cia402" in ln and "DriverClockStalled" in ln for ln in r.logs
        )


def test_the_drivers_clock_counts_reads_only_while_nothing_moves(monkeypatch: pytest.MonkeyPatch) -> None:
    """Reads with the clock, a frame or a serial byte moved in between are no stall, however many."""
    monkeypatch.setattr(capture_transport, "STALL_READS", 1000)
    cap = capture_transport.Capture(Path("."), Path("robot.yaml"), [], [], {}, 0, 10**9)
    clock = capture_transport.VirtualTime(0)
    from wmr.runtime.config.runtime_config import load_config

    cfg = load_config(ROOT / "configs" / "sim.yaml")
    factory = capture_transport.CaptureTransportFactory(cap, cfg, clock, lambda: True)
    for _ in range(3 * capture_transport.STALL_READS):
        factory.monotonic()
        factory.sleep(1e-9)
    for _ in range(capture_transport.STALL_READS):
        factory.monotonic()
    with pytest.raises(capture_transport.DriverClockStalled, match="a driver's wait stalled in the run"):
        factory.monotonic()
    assert len(factory.stalls) == 1
    factory.monotonic()  # the count starts again
