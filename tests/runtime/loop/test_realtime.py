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
