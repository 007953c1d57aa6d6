"""runtime/loop/locks.py: which locks a configuration takes, where, and what a refusal says."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import pytest
import yaml
from wmr.runtime.config.runtime_config import load_config
from wmr.runtime.loop import locks
from wmr.runtime.loop.locks import LockError, LockHeld, RuntimeLocks, lock_dir, lock_runtime, runtime_locks

ROOT = Path(__file__).resolve().parents[3]


def test_the_simulated_robot_locks_itself_and_no_device(tmp_path: Path) -> None:
    cfg = load_config()
    assert [s.name for s in runtime_locks(cfg)] == ["robot-sim.lock"]


def test_the_robot_locks_its_can_channel_once_and_each_serial_port(tmp_path: Path) -> None:
    raw = yaml.safe_load((ROOT / "configs" / "robot.yaml").read_text())
    raw["telemetry"] = {"enabled": False}
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(raw))
    cfg = load_config(path)
    names = [s.name for s in runtime_locks(cfg)]
    assert names[0] == "robot-wmr-1.lock"
    assert names.count("can-socketcan-can0.lock") == 1  # drives and sensor board share the bus
    assert sum(n.startswith("serial-") for n in names) == 2
    # python-can's virtual interface is in-process: it identifies no device.
    drives = cfg.drivers["drives"]
    virtual = dataclasses.replace(drives, settings=dataclasses.replace(drives.settings, interface="virtual"))
    cfg = dataclasses.replace(cfg, drivers={**cfg.drivers, "drives": virtual})
    assert sum(n.startswith("can-") for n in (s.name for s in runtime_locks(cfg))) == 1  # the sensor board's


def test_a_held_lock_names_the_holder_and_is_free_again_after_release(tmp_path: Path) -> None:
    cfg = load_config()
    cfg = dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, lock_dir=str(tmp_path / "l")))
    held = lock_runtime(cfg)
    try:
        with pytest.raises(LockHeld, match=rf"robot sim is in use by another runtime \(pid {os.getpid()};"):
            lock_runtime(cfg)  # another open file description: flock conflicts within one process too
    finally:
        held.release()
    again = lock_runtime(cfg)
    assert again.held
    again.release()
    assert not again.held


def test_default_directory_order(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    system = tmp_path / "run-wmr"
    monkeypatch.setattr(locks, "SYSTEM_LOCK_DIR", system)
    xdg = tmp_path / "xdg"
    xdg.mkdir(mode=0o700)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(xdg))
    assert lock_dir() == xdg / "wmr"  # no /run/wmr
    system.mkdir()
    assert lock_dir() == system  # the service's runtime directory first: shared with the service
    system.rmdir()
    monkeypatch.delenv("XDG_RUNTIME_DIR")
    monkeypatch.setattr("tempfile.gettempdir", lambda: str(tmp_path))
    assert lock_dir() == tmp_path / f"wmr-locks-{os.getuid()}"
    assert lock_dir(str(tmp_path / "a" / "b")) == tmp_path / "a" / "b"  # configured: created


def test_a_shared_tmp_directory_that_is_not_ours_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(locks, "SYSTEM_LOCK_DIR", tmp_path / "none")
    monkeypatch.delenv("XDG_RUNTIME_DIR", raising=False)
    monkeypatch.setattr("tempfile.gettempdir", lambda: str(tmp_path))
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / f"wmr-locks-{os.getuid()}").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(LockError, match="not a directory owned by"):
        lock_dir()


def test_locks_are_taken_in_order_and_all_released_when_one_is_held(tmp_path: Path) -> None:
    specs = [locks.LockSpec("a.lock", "a"), locks.LockSpec("b.lock", "b")]
    other = RuntimeLocks(tmp_path, specs[1:]).acquire()
    mine = RuntimeLocks(tmp_path, specs)
    with pytest.raises(LockHeld):
        mine.acquire()
    assert not mine.held
    RuntimeLocks(tmp_path, specs[:1]).acquire().release()  # "a" was released on the way out
    other.release()
