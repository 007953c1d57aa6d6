"""Two SIGINTs in quick succession (issue 10, item 11): the second one, wherever it lands (the run, the
shutdown, the summary, the interpreter's exit), changes nothing: one commanded stop (zero torque, drives
disabled, drivers closed: Runtime.run's shutdown), the summary, exit 0. Never a KeyboardInterrupt, never
death by the signal (exit -2).

Each run is the simulated robot with telemetry off (no port) and a lock directory of its own, 10 runs
in all, the second signal at a different moment each time.
"""

from __future__ import annotations

import signal
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from e2e_helpers import ROOT, start_run, wait_for

# Seconds between the first and the second SIGINT; "summary": the second one as soon as the first summary
# line is out (the shutdown is over, the process is on its way out: where the default handler used to be
# back in place).
SECOND_AFTER: list[float | str] = [
    0.0,
    0.0,
    0.001,
    0.005,
    0.02,
    0.05,
    "summary",
    "summary",
    "summary",
    "summary",
]


@pytest.fixture(scope="module")
def config(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("sig")
    cfg: dict[str, Any] = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    cfg["loop"]["lock_dir"] = str(d / "locks")
    cfg["telemetry"] = {"enabled": False}
    path = d / "sim.yaml"
    path.write_text(yaml.safe_dump(cfg), encoding="utf-8")
    return path


@pytest.mark.parametrize("second_after", SECOND_AFTER, ids=[str(x) for x in SECOND_AFTER])
def test_a_second_sigint_still_ends_in_a_normal_exit(
    config: Path, tmp_path: Path, second_after: float | str
) -> None:
    proc, sock = start_run(["--config", str(config), "--no-status"], tmp_path, 30.0)
    killer = threading.Timer(60.0, proc.kill)  # bounded: reads below block until the process ends
    killer.start()
    try:
        wait_for(sock)
        time.sleep(0.2)  # driving
        proc.send_signal(signal.SIGINT)
        if second_after == "summary":
            assert proc.stdout is not None and proc.stderr is not None
            first = proc.stdout.readline()
            proc.send_signal(signal.SIGINT)
            # Through the same buffered reader readline() filled (communicate() would bypass it); stderr
            # holds a few log lines, far below a pipe's capacity.
            out = first + proc.stdout.read()
            err = proc.stderr.read()
            proc.wait(timeout=30)
        else:
            assert isinstance(second_after, float)
            time.sleep(second_after)
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=30)
    finally:
        killer.cancel()
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=30)
        sock.close()
    assert proc.returncode == 0, f"exit {proc.returncode}: {err[-1500:]}"
    assert "KeyboardInterrupt" not in err and "Traceback" not in err, err[-1500:]
    assert out.startswith("wmr run: SIGINT received after"), out
    assert "tracking" in out and "safety" in out, "the whole summary was printed"
