"""No exception from any stage ends the run without the zero-torque shutdown (issue 10, item 4).

Faults are injected into the simulated robot's loop (virtual clock, telemetry off) at 0.5 s of motion,
from a start-of-tick hook, the estimator, the controller and the publish stage; then one more inside
the shutdown itself. Each time the fake drives must have been sent zero torque, then disabled, and
every driver closed; through `wmr run` the process reports one line and exits 1.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
from wmr.control.estimator import PoseEstimator
from wmr.drivers.sim.world import SimWorld
from wmr.runtime.cli.main import main
from wmr.runtime.config.runtime_config import RuntimeConfig, load_config
from wmr.runtime.loop.clock import VirtualClock
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.ports import sim_host, virtual_time_ports

ROOT = Path(__file__).resolve().parents[3]
FAULT_AT_S = 0.5


class Boom(Exception):
    pass


def _cfg() -> RuntimeConfig:
    cfg = load_config()
    return dataclasses.replace(cfg, telemetry=dataclasses.replace(cfg.telemetry, enabled=False))


class DriveJournal:
    """What the runtime did to the drivers, in order: ("command", r, l), ("write",), ("deactivate", name), ..."""

    def __init__(self, rt: Runtime) -> None:
        self.calls: list[tuple[Any, ...]] = []
        assert rt.drivers is not None
        drives = rt.drivers.drives
        command, write = drives.command, drives.write

        def journal_command(r: float, left: float) -> None:
            self.calls.append(("command", r, left))
            command(r, left)

        def journal_write(now_s: float) -> None:
            self.calls.append(("write",))
            write(now_s)

        drives.command = journal_command  # type: ignore[method-assign,assignment]
        drives.write = journal_write  # type: ignore[method-assign]
        for d in rt.drivers.all():
            self._wrap(d, "deactivate")
            self._wrap(d, "close")

    def _wrap(self, d: Any, name: str) -> None:
        inner = getattr(d, name)

        def wrapped() -> None:
            self.calls.append((name, d.name))
            inner()

        setattr(d, name, wrapped)


def _runtime() -> tuple[Runtime, dict[str, DriveJournal]]:
    clock = VirtualClock()
    cfg = _cfg()
    host = sim_host(cfg)
    assert host is not None
    ports = virtual_time_ports(cfg, host, clock)
    rt = Runtime(cfg, ports)
    journals: dict[str, DriveJournal] = {}

    def start_journal(r: Runtime, now_s: float) -> None:
        if "j" not in journals:
            journals["j"] = DriveJournal(r)

    rt.hooks.append(start_journal)
    return rt, journals


def _assert_safe_shutdown(rt: Runtime, journal: DriveJournal) -> None:
    calls = journal.calls
    first_deactivate = next(i for i, c in enumerate(calls) if c[0] == "deactivate")
    # The last torque before anything was disabled: zero, and written.
    last_command = max(i for i, c in enumerate(calls[:first_deactivate]) if c[0] == "command")
    assert calls[last_command][1:] == (0.0, 0.0), calls[last_command]
    assert ("write",) in calls[last_command:first_deactivate]
    assert rt.drivers is not None
    names = [d.name for d in rt.drivers.all()]
    assert sorted(c[1] for c in calls if c[0] == "deactivate") == sorted(names)
    assert sorted(c[1] for c in calls if c[0] == "close") == sorted(names)
    assert max(i for i, c in enumerate(calls) if c[0] == "deactivate") < min(
        i for i, c in enumerate(calls) if c[0] == "close"
    )
    assert not rt.drivers.drives.enabled
    world = getattr(rt.plant, "world", None)  # the SimHost behind the fakes (made by the ports)
    assert isinstance(world, SimWorld) and world.torque == (0.0, 0.0)
    assert all(not getattr(d, "opened", False) for d in rt.drivers.all())


def _inject(stage: str) -> Callable[[Runtime, float], None]:
    """A hook that, at FAULT_AT_S, makes ``stage`` raise Boom (from then on)."""

    def boom(*_: object, **__: object) -> Any:
        raise Boom(f"injected into {stage}")

    def hook(rt: Runtime, now_s: float) -> None:
        if now_s - rt.motion_start_s < FAULT_AT_S:
            return
        if stage == "hook":
            boom()
        elif stage == "estimator":
            rt.estimator.predict = boom  # type: ignore[method-assign]
        elif stage == "controller":
            rt.controller.update = boom  # type: ignore[method-assign]
        elif stage == "publish":
            rt.tick_observers.append(boom)

    return hook


@pytest.mark.parametrize("stage", ["hook", "estimator", "controller", "publish"])
def test_an_exception_in_a_stage_still_shuts_down_with_zero_torque(stage: str) -> None:
    rt, journals = _runtime()
    rt.hooks.append(_inject(stage))
    with pytest.raises(Boom):
        rt.run(duration_s=3.0)
    assert rt.stats.ticks > 100, "it was running"
    _assert_safe_shutdown(rt, journals["j"])
    assert rt.stop_reason.startswith("internal error: Boom")


def test_a_step_of_the_shutdown_that_raises_does_not_skip_the_others(
    capsys: pytest.CaptureFixture[str],
) -> None:
    rt, _ = _runtime()
    rt.hooks.append(_inject("hook"))

    broken: list[bool] = []

    def break_imu(r: Runtime, now_s: float) -> None:
        if broken:
            return
        broken.append(True)
        assert r.drivers is not None and r.drivers.imu is not None
        imu = r.drivers.imu
        deactivate = imu.deactivate

        def refuse_once() -> None:  # once: the fake's close deactivates too
            imu.deactivate = deactivate  # type: ignore[method-assign]
            raise OSError("imu gone")

        imu.deactivate = refuse_once  # type: ignore[method-assign]

    rt.hooks.insert(1, break_imu)
    with pytest.raises(Boom):
        rt.run(duration_s=3.0)
    assert rt.drivers is not None
    assert (
        not rt.drivers.drives.enabled
        and isinstance(w := getattr(rt.plant, "world", None), SimWorld)
        and w.torque == (0.0, 0.0)
    )
    assert all(not getattr(d, "opened", False) for d in rt.drivers.all())
    assert "event=deactivate_failed" in capsys.readouterr().err


def test_an_interrupt_inside_the_shutdown_waits_until_every_step_is_done() -> None:
    """A KeyboardInterrupt (a caller without wmr's signal handlers) in the middle of the shutdown."""
    rt, journals = _runtime()

    def stop_then_interrupt(r: Runtime, now_s: float) -> None:
        if now_s - r.motion_start_s < FAULT_AT_S:
            return
        assert r.drivers is not None and r.drivers.position is not None
        deactivate = r.drivers.position.deactivate

        def interrupted() -> None:
            deactivate()
            raise KeyboardInterrupt

        r.drivers.position.deactivate = interrupted  # type: ignore[method-assign]
        r.request_stop("test stop")

    rt.hooks.append(stop_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        rt.run(duration_s=3.0)
    _assert_safe_shutdown(rt, journals["j"])


def test_wmr_run_reports_a_crash_in_one_line_and_exits_1(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg: dict[str, Any] = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    cfg["loop"]["lock_dir"] = str(tmp_path / "locks")
    cfg["loop"]["realtime"]["gc_freeze"] = False
    cfg["telemetry"] = {"enabled": False}
    path = tmp_path / "sim.yaml"
    path.write_text(yaml.safe_dump(cfg), encoding="utf-8")
    runtimes: list[Runtime] = []
    journals: list[DriveJournal] = []
    open_devices = Runtime._open

    def open_and_keep(self: Runtime) -> None:
        runtimes.append(self)
        open_devices(self)

    predict = PoseEstimator.predict
    calls = {"n": 0}

    def predict_then_fail(self: PoseEstimator, *args: Any) -> Any:
        calls["n"] += 1
        if calls["n"] == 2:
            journals.append(DriveJournal(runtimes[0]))
        if calls["n"] > 200:
            raise ZeroDivisionError("injected into the estimator")
        return predict(self, *args)

    monkeypatch.setattr(Runtime, "_open", open_and_keep)
    monkeypatch.setattr(PoseEstimator, "predict", predict_then_fail)
    code = main(["run", "--config", str(path), "--duration", "5", "--no-status"])
    out, err = capsys.readouterr()
    assert code == 1
    assert out == "", "no summary for a crashed run"
    mine = [ln for ln in err.splitlines() if ln.startswith("wmr run:")]
    assert mine == [
        "wmr run: internal error: ZeroDivisionError('injected into the estimator') "
        "(zero torque sent, drives disabled)"
    ], err
    # The traceback is logged, on one structured line (for the journal), never printed raw.
    assert all(ln.startswith(("level=", "wmr run:")) for ln in err.splitlines()), err
    assert "event=run_crashed" in err and "injected into the estimator" in err
    _assert_safe_shutdown(runtimes[0], journals[0])
