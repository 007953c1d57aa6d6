"""`wmr run` with `telemetry.link_loss_stop`: one-shot command clients and viewers come and go without
a word from the robot; the operator that drives it (an operator token, as `wmr teleop` declares) going
away is a lost link: logged, and a controlled stop (issue 14)."""

from __future__ import annotations

import signal
import subprocess
import threading
import time
from pathlib import Path

import yaml
from e2e_helpers import ROOT, WMR, end_run, free_port, start_run, wait_for

ROBOT = "e2e-link"


def test_command_clients_are_no_operator_and_the_operators_loss_stops_the_robot(tmp_path: Path) -> None:
    from wmr.runtime.telemetry.subscriber import declare_operator, open_client

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    cfg = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    cfg["robot_id"] = ROBOT
    cfg["telemetry"]["listen"] = [endpoint]
    cfg["telemetry"]["link_loss_stop"] = True
    config = tmp_path / "sim.yaml"
    config.write_text(yaml.safe_dump(cfg))
    proc, sock = start_run(["--config", str(config), "--no-status", "--duration", "30"], tmp_path, 30.0)
    lines: list[tuple[float, str]] = []

    def read_stderr() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append((time.monotonic(), line.rstrip("\n")))

    reader = threading.Thread(target=read_stderr, daemon=True)
    try:
        reader.start()
        wait_for(sock)
        for args in (["cmd", ROBOT, "reset"], ["cmd", ROBOT, "gains", "k1=-1"], ["cmd", ROBOT, "start"]):
            r = subprocess.run(
                [*WMR, *args, "--connect", endpoint], capture_output=True, text=True, timeout=30
            )
            assert r.returncode in (0, 1), r.stdout + r.stderr
        viewer = subprocess.run(
            [*WMR, "telemetry", "--connect", endpoint, "--robot", ROBOT, "--json", "--duration", "1"],
            capture_output=True,
            text=True,
            timeout=30,
        )
        assert viewer.returncode == 0, viewer.stderr
        time.sleep(1.0)  # a closed session is noticed at once: time for the robot to (wrongly) react
        operator = open_client((endpoint,))
        token = declare_operator(operator, ROBOT)
        time.sleep(1.0)
        closed_at = time.monotonic()
        operator.close()
        assert token is not None
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not any("operator link lost" in x for _, x in lines):
            time.sleep(0.05)
        time.sleep(0.3)
        again = open_client((endpoint,))  # an operator again, and gone again: a second stop
        token = declare_operator(again, ROBOT)
        time.sleep(1.0)
        again.close()
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and sum("operator link lost" in x for _, x in lines) < 2:
            time.sleep(0.05)
        time.sleep(0.3)
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
        reader.join(timeout=10)
    finally:
        end_run(proc, sock)
    assert proc.returncode == 0
    text = "\n".join(x for _, x in lines)
    lost = [(t, x) for t, x in lines if "event=operator_link_lost" in x]
    assert len(lost) == 2, text[-3000:]
    assert lost[0][0] >= closed_at, f"a command client or a viewer counted as the operator: {lost[0][1]}"
    assert all(x.startswith("level=warn event=operator_link_lost robot=e2e-link operator=") for _, x in lost)
    stops = [x for _, x in lines if 'event=command name=stop source="operator link lost" accepted=True' in x]
    assert len(stops) == 2, text[-3000:]  # each loss a controlled stop, logged once
