"""The VM runner never hangs and says why it could not run: SKIPPED and exit 77 (a failure of
`make test-socketcan` unless WMR_SOCKETCAN_OPTIONAL=1); a command that runs too long is killed (124)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
RUNNER = ROOT / "tests" / "socketcan" / "vm" / "run_in_vm.py"
CACHE = Path(os.environ.get("WMR_VM_CACHE") or ROOT / ".cache" / "socketcan-vm")


def _run(
    *args: str, env: dict[str, str] | None = None, timeout: float = 120
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(RUNNER), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, **(env or {})},
    )


def test_no_cache_folder_is_a_skip_with_the_reason() -> None:
    done = _run("--", "true", env={"WMR_VM_CACHE": "/proc/wmr-no-such-folder/cache"})
    assert done.returncode == 77, done.stdout + done.stderr
    assert "SKIPPED: cannot create the cache folder /proc/wmr-no-such-folder/cache" in done.stdout


def _prepared() -> None:
    if shutil.which("qemu-system-x86_64") is None or not (CACHE / "kernel").exists():
        pytest.skip("the VM is not prepared here (make test-socketcan prepares it)")


def test_a_boot_that_does_not_finish_in_time_is_a_skip_not_a_hang() -> None:
    _prepared()
    t0 = time.monotonic()
    done = _run("--boot-timeout", "0.3", "--", "true")
    assert done.returncode == 77, done.stdout + done.stderr
    assert "SKIPPED: the VM did not boot within 0 s" in done.stdout
    assert time.monotonic() - t0 < 60


def test_a_command_that_runs_too_long_is_killed() -> None:
    _prepared()
    done = _run("--timeout", "10", "--", "sleep", "600", timeout=120)
    assert done.returncode == 124, done.stdout + done.stderr
    assert "did not finish within 10 s: qemu killed" in done.stderr
