"""Real-time settings: applied when permitted, reported (not fatal) when not."""

from __future__ import annotations

import gc
import os

from wmr.runtime.loop.realtime import RealtimeConfig, apply_realtime, freeze_heap, restore_gc


def test_each_setting_reports_an_outcome_and_never_raises() -> None:
    before = os.sched_getaffinity(0)
    try:
        results = apply_realtime(RealtimeConfig(cpu_affinity=(0,), mlockall=True))
    finally:
        os.sched_setaffinity(0, before)
    outcomes = {name: outcome for name, outcome, _ in results}
    assert set(outcomes) == {"cpu_affinity", "mlockall"}
    assert all(o in ("applied", "not permitted", "unavailable") for o in outcomes.values())


def test_impossible_affinity_is_reported_not_raised() -> None:
    results = apply_realtime(RealtimeConfig(cpu_affinity=(4095,)))
    assert results[0][0] == "cpu_affinity" and results[0][1] == "not permitted"


def test_nothing_configured_nothing_done() -> None:
    assert apply_realtime(RealtimeConfig(gc_freeze=False)) == []


def test_gc_freeze_and_restore() -> None:
    freeze_heap()
    try:
        assert not gc.isenabled()
        assert gc.get_freeze_count() > 0
    finally:
        restore_gc()
    assert gc.isenabled()
    assert gc.get_freeze_count() == 0


def test_freeze_without_collecting_runs_no_collection() -> None:
    seen: list[int] = []

    def on_gc(phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            seen.append(info["generation"])

    gc.callbacks.append(on_gc)
    try:
        freeze_heap(collect=False)
        assert not gc.isenabled() and gc.get_freeze_count() > 0
    finally:
        gc.callbacks.remove(on_gc)
        restore_gc()
    assert seen == []


def test_the_full_collection_runs_before_the_first_deadline_and_none_in_a_tick() -> None:
    """The full collection takes tens of ms: inside a tick it was an overrun and missed ticks at every start."""
    import dataclasses

    from wmr.runtime.config.runtime_config import load_config
    from wmr.runtime.loop.clock import VirtualClock
    from wmr.runtime.loop.runtime import Runtime
    from wmr.runtime.loop.sdnotify import SdNotifier
    from wmr.runtime.ports import robot_ports

    cfg = load_config()
    cfg = dataclasses.replace(cfg, telemetry=dataclasses.replace(cfg.telemetry, enabled=False))
    assert cfg.loop.realtime.gc_freeze
    clock = VirtualClock()
    sleeps = 0
    collections: list[tuple[int, int]] = []  # (generation, sleeps to a deadline before it)

    def sleep_until(deadline_ns: int) -> None:
        nonlocal sleeps
        sleeps += 1
        clock.sleep_until(deadline_ns)

    def on_gc(phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            collections.append((info["generation"], sleeps))

    rt = Runtime(cfg, robot_ports(cfg, notifier=SdNotifier(None), clock=clock, sleep_until=sleep_until))
    gc.callbacks.append(on_gc)
    try:
        rt.run(0.5)
    finally:
        gc.callbacks.remove(on_gc)
    full = [s for g, s in collections if g == 2]
    assert full == [0], collections  # one, before the scheduler's first sleep
    young = [s for g, s in collections if g != 2]
    assert young and all(g == 0 for g, s in collections if s > 0)  # the safe points' young collections
    assert gc.isenabled()
