"""Both kinds of recording carry the Foxglove channels, and every channel of each decodes with its
declared schema and encoding (protobuf from the schema's FileDescriptorSet, ros1msg with the project's
decoders, JSON validated against its JSON Schema, which is Foxglove-safe): a short ``wmr run --record``
of the emulated robot (and of the fake one) that still replays bit for bit, and a short
``wmr telemetry --record`` of a running simulated robot."""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml
from fox_helpers import decode_all
from wmr.runtime.cli.main import main

ROOT = Path(__file__).resolve().parents[3]
WMR = [sys.executable, "-m", "wmr.runtime.cli.main"]
FOXGLOVE_TOPICS = {
    f"/sim/{t}" for t in ("tf", "pose", "reference", "estimate", "path", "trail", "scene", "scalars")
}


def sim_yaml(**changes: Any) -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text(encoding="utf-8"))
    data.update(changes)
    return data


def check_poses(msgs: dict[str, list[Any]]) -> None:
    poses = msgs["/sim/pose"]
    assert len(poses) >= 20
    for p in poses:
        assert p["frame_id"] == "map"
        pos = p["pose"]["position"]
        x, y = float(pos.get("x", 0.0)), float(pos.get("y", 0.0))
        assert math.isfinite(x) and math.isfinite(y) and math.hypot(x, y) < 5.0  # the paper's 1 m circle
    tf = msgs["/sim/tf"][-1]
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("map", "base_link")
    est = msgs["/sim/estimate"][-1]
    assert len(est["pose_covariance"]) == 36 and est["frame_id"] == "map"
    path = msgs["/sim/path"][-1]
    assert path["frame_id"] == "map" and len(path["poses"]) == 41  # 5 s ahead, every 0.125 s
    scalars = msgs["/sim/scalars"]
    assert {"error", "torque", "eso", "gains", "loop", "safety"} <= set(scalars[-1])
    assert {s["safety"].get("state") for s in scalars} <= {"RUN", "SLOW", "STOP", "ESTOP", "FAULT"}
    ents = {e["id"] for e in msgs["/sim/scene"][-1]["entities"]}
    assert {"sim/body", "sim/ultrasonic", "sim/obstacles"} <= ents


@pytest.mark.parametrize("devices", ["emulated", "fake"])
def test_run_record_carries_the_foxglove_channels_and_still_replays(
    devices: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "robot.yaml"
    data = sim_yaml(telemetry={"enabled": False})
    data["sim"]["devices"] = devices
    cfg.write_text(yaml.safe_dump(data), encoding="utf-8")
    out = tmp_path / "run.mcap"
    proc = subprocess.run(
        [*WMR, "run", "--config", str(cfg), "--duration", "1.5", "--no-status", "--record", str(out)],
        capture_output=True,
        text=True,
        timeout=90,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    msgs = decode_all(out)
    assert set(msgs) >= FOXGLOVE_TOPICS, sorted(msgs)
    assert "/ticks" in msgs and "/config" in msgs
    check_poses(msgs)
    ticks = len(msgs["/ticks"])
    assert len(msgs["/sim/pose"]) == pytest.approx(ticks / 10, abs=3)  # the telemetry rate: 50 Hz of 500
    assert main(["replay", str(out)]) == 0
    assert "IDENTICAL" in capsys.readouterr().out


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_telemetry_record_carries_the_foxglove_channels(tmp_path: Path) -> None:
    port = _free_port()
    cfg = tmp_path / "sim.yaml"
    data = sim_yaml(robot_id="sim")
    data["telemetry"]["listen"] = [f"tcp/127.0.0.1:{port}"]
    cfg.write_text(yaml.safe_dump(data), encoding="utf-8")
    notify = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(notify))
    sock.settimeout(30.0)
    run = subprocess.Popen(
        [*WMR, "run", "--config", str(cfg), "--duration", "30", "--no-status"],
        env={**os.environ, "NOTIFY_SOCKET": str(notify)},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    out = tmp_path / "telemetry.mcap"
    try:
        while sock.recv(4096) != b"READY=1":
            pass
        connect = ["--connect", f"tcp/127.0.0.1:{port}"]
        rec = subprocess.run(
            [*WMR, "telemetry", *connect, "--robot", "sim", "--record", str(out), "--duration", "2.5"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert rec.returncode == 0, rec.stderr
    finally:
        run.terminate()
        try:
            run.wait(timeout=20)
        except subprocess.TimeoutExpired:
            run.kill()
        sock.close()
    msgs = decode_all(out)
    assert set(msgs) >= FOXGLOVE_TOPICS, sorted(msgs)
    for key in ("state", "odom", "scene"):
        assert f"wmr/sim/telemetry/{key}" in msgs
    assert "wmr/sim/status" in msgs
    check_poses(msgs)
