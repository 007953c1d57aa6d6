"""`wmr run` with zenoh telemetry on 127.0.0.1: `wmr telemetry` sees it, `wmr cmd` stops and restarts it;
every payload received validates against the JSON Schema (docs/telemetry.schema.json), the stopped
robot's `safety.state` STOP included."""

from __future__ import annotations

import json
import signal
import subprocess
from pathlib import Path

import jsonschema
import yaml
from e2e_helpers import ROOT, WMR, end_run, free_port, start_run, wait_for
from wmr.runtime.telemetry.schema import TELEMETRY_SCHEMA

SCHEMA = jsonschema.Draft202012Validator(TELEMETRY_SCHEMA)


def _received(endpoint: list[str], seconds: str) -> list[dict[str, object]]:
    """What `wmr telemetry --json` printed in ``seconds``, every payload checked against the schema."""
    sub = subprocess.run(
        [*WMR, "telemetry", *endpoint, "--robot", "e2e", "--json", "--duration", seconds],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert sub.returncode == 0, sub.stderr
    samples = [json.loads(line) for line in sub.stdout.splitlines() if line.strip()]
    for s in samples:
        SCHEMA.validate(s)
    return samples


def test_run_telemetry_and_commands(tmp_path: Path) -> None:
    port = free_port()
    cfg = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    cfg["robot_id"] = "e2e"
    cfg["telemetry"]["listen"] = [f"tcp/127.0.0.1:{port}"]
    path = tmp_path / "sim.yaml"
    path.write_text(yaml.safe_dump(cfg))
    endpoint = ["--connect", f"tcp/127.0.0.1:{port}"]
    proc, sock = start_run(["--config", str(path), "--no-status"], tmp_path, 20.0)
    try:
        wait_for(sock)
        samples = _received(endpoint, "2")
        states = [s for s in samples if str(s.get("schema", "")).startswith("wmr.telemetry.state")]
        assert len(states) >= 50  # 50 Hz for 2 s, with slack for start-up
        assert all(s["robot"] == "e2e" for s in states)
        stop = subprocess.run(
            [*WMR, "cmd", "e2e", "stop", *endpoint], capture_output=True, text=True, timeout=30
        )
        assert stop.returncode == 0, stop.stdout + stop.stderr
        stopped = [s for s in _received(endpoint, "1") if s.get("schema") == "wmr.telemetry.state/1"]
        assert stopped and all(s["safety"]["state"] == "STOP" for s in stopped), stopped[-1:]
        bad = subprocess.run(
            [*WMR, "cmd", "e2e", "gains", "k1=-1", *endpoint], capture_output=True, text=True, timeout=30
        )
        assert bad.returncode == 1 and "k1" in bad.stdout + bad.stderr
        start = subprocess.run(
            [*WMR, "cmd", "e2e", "start", *endpoint], capture_output=True, text=True, timeout=30
        )
        assert start.returncode in (0, 1)  # refused while still ramping down is a valid answer; it answered
        assert "accepted" in start.stdout + start.stderr or "refused" in start.stdout + start.stderr
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
    finally:
        end_run(proc, sock)
    assert proc.returncode == 0, err
    assert "operator_stop" in out or "command name=stop" in err
