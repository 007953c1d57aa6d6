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
from typing import Any

from wmr.drivers.settings import setting
from wmr.runtime.config.tools import ConfigError, Section

MCL_CURRENT = 1
MCL_FUTURE = 2


def _cpu_numbers(sec: Section, name: str, _default: Any) -> tuple[int, ...]:
    out: list[int] = []
    for i, cpu in enumerate(sec.get_list(name)):
        if isinstance(cpu, bool) or not isinstance(cpu, int) or cpu < 0:
            raise ConfigError(f"{sec.key_path(name)}[{i}]", f"expected a CPU number >= 0, got {cpu!r}")
        out.append(cpu)
    return tuple(out)


@dataclass(frozen=True, slots=True)
class RealtimeConfig:
    """``loop.realtime`` (declared once: wmr.runtime.config.sections reads it in this order)."""

    cpu_affinity: tuple[int, ...] = setting((), parse=_cpu_numbers, doc="CPUs to run on; empty = any CPU")
    sched_fifo_priority: int = setting(
        0, min=0, max=99, doc="0 = leave the scheduler alone; 1..99 = SCHED_FIFO at that priority"
    )
    mlockall: bool = setting(False)
    gc_freeze: bool = setting(
        True, doc="gc.freeze() after start-up and automatic collection off on the hot path"
    )
    gc_collect_interval_s: float = setting(
        0.02, unit="s", gt=0.0, doc="generation-0 collection at a safe point, at most this often"
    )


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


def freeze_heap(*, collect: bool = True) -> None:
    """Move everything allocated so far out of the collector's sight and stop automatic collection.

    ``collect``: a full collection first (tens of ms on the runtime's heap: before the loop's first
    deadline, never inside a tick); without it the freeze alone is a few list splices.
    """
    if collect:
        gc.collect()
    gc.freeze()
    gc.disable()


def restore_gc() -> None:
    gc.enable()
    gc.unfreeze()
