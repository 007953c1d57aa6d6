"""`wmr run` (the simulated robot, zenoh on 127.0.0.1, scouting off) and `wmr foxglove` as real processes;
Foxglove's own protocol client (`@foxglove/ws-protocol` 0.8 on node, tests/foxglove_client/client.js)
subscribes to the pose, path and tf channels and decodes their messages with the schemas the server
advertised (protobuf, through protobufjs from the FileDescriptorSet). Skipped, saying why, where node
or npm is missing or the client's packages cannot be installed (they are installed into a cache
directory once: $WMR_NODE_CACHE, else ~/.cache/wmr-foxglove-client)."""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from e2e_helpers import ROOT, WMR, end_run, free_port, start_run, wait_for

CLIENT = ROOT / "tests" / "foxglove_client"
FILES = ("package.json", "package-lock.json", "client.js")


def client_dir() -> Path:
    """The client with its node_modules, installed once per lock file (skips when it cannot be)."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        pytest.skip("node and npm are needed for Foxglove's ws-protocol client (not found on PATH)")
    lock = hashlib.sha256((CLIENT / "package-lock.json").read_bytes()).hexdigest()[:16]
    base = Path(os.environ.get("WMR_NODE_CACHE") or Path.home() / ".cache" / "wmr-foxglove-client")
    where = base / lock
    where.mkdir(parents=True, exist_ok=True)
    for name in FILES:
        shutil.copyfile(CLIENT / name, where / name)
    if not (where / "node_modules" / "@foxglove" / "ws-protocol").is_dir():
        for cmd in (["ci"], ["install"]):
            try:
                done = subprocess.run(
                    [npm, *cmd, "--no-audit", "--no-fund", "--ignore-scripts"],
                    cwd=where,
                    capture_output=True,
                    text=True,
                    timeout=240,
                )
            except subprocess.TimeoutExpired:
                pytest.skip(f"npm {cmd[0]} of the Foxglove client did not finish within 240 s")
            if done.returncode == 0:
                break
        else:
            pytest.skip(f"npm could not install the Foxglove client's packages: {done.stderr.strip()[-400:]}")
    return where


def wait_port(port: int, timeout_s: float, proc: subprocess.Popen[str]) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise AssertionError(f"wmr foxglove exited {proc.returncode}: {proc.communicate()[1]}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise AssertionError(f"wmr foxglove did not listen on {port} within {timeout_s} s")


def finite(*values: Any) -> bool:
    return all(isinstance(v, int | float) and math.isfinite(v) for v in values)


def test_foxglove_client_decodes_pose_and_path(tmp_path: Path) -> None:
    where = client_dir()
    zport, wport = free_port(), free_port()
    cfg = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    cfg["robot_id"] = "fox"
    cfg["telemetry"]["listen"] = [f"tcp/127.0.0.1:{zport}"]
    path = tmp_path / "sim.yaml"
    path.write_text(yaml.safe_dump(cfg))
    run, sock = start_run(["--config", str(path), "--no-status", "--duration", "60"], tmp_path, 30.0)
    bridge: subprocess.Popen[str] | None = None
    try:
        wait_for(sock)
        args = ["--connect", f"tcp/127.0.0.1:{zport}", "--robot", "fox", "--port", str(wport)]
        bridge = subprocess.Popen(
            [*WMR, "foxglove", *args, "--duration", "50"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        wait_port(wport, 20.0, bridge)
        topics = ["/fox/pose", "/fox/path", "/fox/tf"]
        client = subprocess.run(
            ["node", "client.js", f"ws://127.0.0.1:{wport}", "3", "30", *topics],
            cwd=where,
            capture_output=True,
            text=True,
            timeout=60,
        )
        bridge.send_signal(signal.SIGTERM)
        _, bridge_err = bridge.communicate(timeout=20)
    finally:
        if bridge is not None and bridge.poll() is None:
            bridge.kill()
        run.send_signal(signal.SIGTERM)
        try:
            run.communicate(timeout=20)
        finally:
            end_run(run, sock)
    lines = [json.loads(line) for line in client.stdout.splitlines() if line.startswith("{")]
    assert client.returncode == 0, client.stdout[-2000:] + client.stderr[-2000:]
    assert bridge.returncode == 0, bridge_err
    info = next(x for x in lines if x["op"] == "serverInfo")
    assert info["protocol"] == "foxglove.sdk.v1"  # the subprotocol the SDK accepts (the client offers both)
    advertised = {x["topic"]: x for x in lines if x["op"] == "advertised"}
    assert advertised["/fox/pose"]["schemaName"] == "foxglove.PoseInFrame"
    assert advertised["/fox/path"]["schemaName"] == "foxglove.PosesInFrame"
    assert advertised["/fox/tf"]["schemaName"] == "foxglove.FrameTransform"
    assert {advertised[t]["encoding"] for t in topics} == {"protobuf"}
    assert {"/fox/estimate", "/fox/scene", "/fox/scalars", "/fox/reference"} <= set(advertised)
    msgs: dict[str, list[dict[str, Any]]] = {t: [] for t in topics}
    for x in lines:
        if x["op"] == "message":
            msgs[x["topic"]].append(x["message"])
    assert all(len(m) >= 3 for m in msgs.values()), {t: len(m) for t, m in msgs.items()}
    for m in msgs["/fox/pose"]:
        assert m["frame_id"] == "map"
        p, q = m["pose"]["position"], m["pose"]["orientation"]
        assert finite(p["x"], p["y"], p["z"], q["x"], q["y"], q["z"], q["w"])
        assert math.hypot(p["x"], p["y"]) < 5.0 and p["z"] == 0.0  # on the paper's 1 m circle, planar
        assert q["x"] == 0.0 and q["y"] == 0.0 and abs(math.hypot(q["z"], q["w"]) - 1.0) < 1e-9
        assert m["timestamp"]["seconds"] > 1_600_000_000  # the bridge's wall clock at reception
    for m in msgs["/fox/path"]:
        assert m["frame_id"] == "map" and len(m["poses"]) == 41  # 5 s ahead, every 0.125 s
        for pose in m["poses"]:
            p = pose["position"]
            assert finite(p["x"], p["y"]) and math.hypot(p["x"], p["y"]) < 5.0
    for m in msgs["/fox/tf"]:
        assert (m["parent_frame_id"], m["child_frame_id"]) == ("map", "base_link")
        assert finite(m["translation"]["x"], m["translation"]["y"])
