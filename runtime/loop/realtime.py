"""Optional real-time settings of the loop process: SCHED_FIFO, CPU affinity, mlockall, gc.freeze.

Each is applied when configured and permitted; when not permitted the runtime says so once and keeps
running (a laptop, a container or an unprivileged user is not an error).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
from dataclasses import dataclass

MCL_CURRENT = 1
MCL_FUTURE = 2


@dataclass(frozen=True, slots=True)
class RealtimeConfig:
    sched_fifo_priority: int = 0  # 0 = leave the scheduler alone; 1..99 = SCHED_FIFO at that priority
    cpu_affinity: tuple[int, ...] = ()  # empty = any CPU
    mlockall: bool = False
    gc_freeze: bool = True  # gc.freeze() after start-up and automatic collection off on the hot path
    gc_collect_interval_s: float = 1.0  # generation-0 collection at a safe point, at most this often


def apply_realtime(cfg: RealtimeConfig) -> list[tuple[str, str, str]]:
    """Apply what is configured; returns (setting, 'applied'|'not permitted'|'unavailable', detail)."""
    results: list[tuple[str, str, str]] = []
    if cfg.cpu_affinity:
        try:
            os.sched_setaffinity(0, set(cfg.cpu_affinity))
            results.append(("cpu_affinity", "applied", ",".join(map(str, cfg.cpu_affinity))))
        except OSError as exc:
            results.append(("cpu_affinity", "not permitted", exc.strerror or str(exc)))
    if cfg.sched_fifo_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(cfg.sched_fifo_priority))
            results.append(("sched_fifo", "applied", f"priority {cfg.sched_fifo_priority}"))
        except (OSError, AttributeError) as exc:
            detail = getattr(exc, "strerror", None) or str(exc)
            results.append(("sched_fifo", "not permitted", f"{detail} (needs LimitRTPRIO or CAP_SYS_NICE)"))
    if cfg.mlockall:
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
                err = ctypes.get_errno()
                results.append(("mlockall", "not permitted", f"{os.strerror(err)} (needs LimitMEMLOCK)"))
            else:
                results.append(("mlockall", "applied", "current and future pages"))
        except (OSError, AttributeError) as exc:
            results.append(("mlockall", "unavailable", str(exc)))
    return results


def freeze_heap() -> None:
    """Move everything allocated during start-up out of the collector's sight and stop automatic collection."""
    gc.collect()
    gc.freeze()
    gc.disable()


def restore_gc() -> None:
    gc.enable()
    gc.unfreeze()
