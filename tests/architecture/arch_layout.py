"""The checkout as the architecture tests see it: its root and the folders installed under ``wmr``."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: Top-level folder -> its installed package name (pyproject.toml's package-dir).
FOLDERS = {
    "configs": "wmr.configs",
    "control": "wmr.control",
    "drivers": "wmr.drivers",
    "runtime": "wmr.runtime",
}
