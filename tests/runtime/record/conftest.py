"""Fixtures for the recording and replay tests: the emulated robot, recorded once per session.

``emulated_config`` is configs/sim.yaml with ``sim.devices: emulated`` (the real CiA 402, StarGazer,
WitMotion and sensor-board drivers talking to device emulators) and telemetry off (no port opened).
``recorded`` is a 2 s recording of it made through the CLI (``wmr run --record``), in a child process.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import yaml
from rec_helpers import ROOT, WMR, Recorded, emulated_yaml


@pytest.fixture(scope="session")
def emulated_config(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cfg") / "emulated.yaml"
    path.write_text(yaml.safe_dump(emulated_yaml()), encoding="utf-8")
    return path


@pytest.fixture(scope="session")
def recorded(tmp_path_factory: pytest.TempPathFactory, emulated_config: Path) -> Recorded:
    out = tmp_path_factory.mktemp("rec") / "run.mcap"
    proc = subprocess.run(
        [
            *WMR,
            "run",
            "--config",
            str(emulated_config),
            "--duration",
            "2",
            "--no-status",
            "--record",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return Recorded(out, proc.stdout, proc.stderr)
