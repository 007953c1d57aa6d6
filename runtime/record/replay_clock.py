"""The loop's other recorded inputs in a replay: its clock and the operator commands it took.

With the transports (runtime/record/replay_transport.py) they are all that reaches the stack, so a
replay that serves them as recorded computes the recorded outputs.
"""

from __future__ import annotations

from wmr.runtime.loop.commands import Command, CommandBox
from wmr.runtime.record import format as rf
from wmr.runtime.record.replay_transport import Segments


class ReplayClock:
    """The loop clock of a replay: the recorded values before tick 0, then the recorded tick starts.

    ``advance(tick)`` at the end of a tick: when the recorded loop slept before the next tick, the
    clock reads just before that sleep's deadline until the scheduler sleeps, then the next tick's
    start; when it did not (it was late), the next tick's start at once. So the scheduler skips
    exactly the deadlines it skipped in the recording, however late the recorded wake-up was."""

    def __init__(self, startup_ns: list[int], first_tick_ns: int, config: dict[str, object]) -> None:
        if config.get("tick_clock") != rf.TICK_CLOCK_SCHEDULER and len(startup_ns) >= 2:
            # Recorded by a loop that read its clock again after the scheduler's last read: that
            # read (the log's last value) is tick 0's start, which the scheduler's read now is.
            startup_ns = [*startup_ns[:-2], startup_ns[-1]]
        self._log = startup_ns
        self._i = 0
        self.now_ns = first_tick_ns
        self._after_sleep = 0

    def __call__(self) -> int:
        i = self._i
        if i < len(self._log):
            self._i = i + 1
            return self._log[i]
        return self.now_ns

    def advance(self, t: rf.TickMsg) -> None:
        if t.sleep_ns:
            self.now_ns = t.sleep_ns - 1
            self._after_sleep = t.t_ns
        else:
            self.now_ns = t.t_ns
            self._after_sleep = 0

    def sleep_until(self, deadline_ns: int) -> None:
        if self._after_sleep:
            self.now_ns = self._after_sleep
            self._after_sleep = 0


class ReplayCommandBox(CommandBox):
    """The operator commands the loop took in each recorded tick, taken at the same ticks."""

    def __init__(self, recorded: dict[int, tuple[list[Command], bool]], where: Segments) -> None:
        super().__init__()
        self._recorded = recorded
        self._where = where

    def _take(self) -> tuple[list[Command], bool]:
        got = self._recorded.get(self._where.seg)
        if got is None:
            return [], False
        items, estop = got
        return list(items), estop
