"""Shared by the recording tests (a module of its own: ``conftest`` is a name every test folder uses)."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[3]
KEPT = ROOT / "tests" / "data" / "emulated-2s.mcap"
WMR = [sys.executable, "-m", "wmr.runtime.cli.main"]


def emulated_yaml(base: Path | None = None) -> dict[str, object]:
    """configs/sim.yaml with the real drivers talking to device emulators, telemetry off."""
    data = yaml.safe_load((base or ROOT / "configs" / "sim.yaml").read_text(encoding="utf-8"))
    data["sim"]["devices"] = "emulated"
    data["telemetry"] = {"enabled": False}
    return data


@dataclass
class Recorded:
    path: Path
    stdout: str
    stderr: str
