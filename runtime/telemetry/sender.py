"""Telemetry off the loop thread: a ring of preallocated tick records the loop fills, and a sender thread
that builds the payloads from them, encodes them and puts them (state, odometry, scene).

*The ring* (single producer: the loop; single consumer: the sender) holds ``capacity`` records of
runtime/telemetry/tick_record.py's layout, made once. ``head`` (records handed over) is written by
the loop only, ``tail`` (records taken) by the sender only; under the GIL each is one atomic store.
The loop ``claim()``s the slot at ``head``, fills it in place and ``publish()``es it by advancing
``head``; it never writes a slot in ``[tail, head)``, so the sender reads a record while the loop
goes on without a lock or a copy. When the ring is full (``head - tail == capacity``: the sender has
fallen that far behind) ``claim()`` returns None and the record is not made: dropped and counted
(``dropped``), newest first, so what the sender sends is never torn.

*The wake-up* is a binary semaphore on a ``threading.Lock`` that only the sender acquires and only the
loop releases: ``publish()`` releases it when it is held (a non-blocking ``sem_post``; it does not
release the GIL), so the loop never waits on it, and the sender, blocked in ``acquire`` (GIL released),
wakes as the loop's tick ends and takes the GIL when the loop sleeps. It runs in the loop's idle time:
at 1 kHz a state and an odometry sample cost the sender ~100 us of the ~900 us the loop sleeps
(docs/benchmarks.md, "Telemetry off the loop thread").

*The scene* (once a second) is handed over as its inputs (``offer_scene``: the path ahead the loop
sampled, the latest wins); the sender builds, encodes and puts it.

``close()`` sends what is queued, stops the thread and joins it within ``timeout_s`` (a sender stuck in
a put is left behind: a daemon thread, its records counted as pending).
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from wmr.runtime.loop.timing import Histogram
from wmr.runtime.telemetry.tick_record import new_record, samples

if TYPE_CHECKING:
    from wmr.runtime.telemetry.publisher import TelemetryNode

#: Records in the ring (a power of two): 1.3 s at the default 50 Hz, 64 ms at a 1 kHz telemetry rate.
RING_CAPACITY = 64
#: The sender wakes at least this often without a record (the scene, a stop).
IDLE_WAKE_S = 0.1
#: A sleep between the pieces of a record's work (the state's put, the odometry's), letting a loop
#: that woke meanwhile take the GIL: 0 = none (docs/benchmarks.md, "Telemetry off the loop thread").
YIELD_S = 0.0

SceneBuilder = Callable[[float, Any], dict[str, Any]]


class TelemetrySender:
    """The ring and its sender thread (module doc). ``node`` puts; ``scene`` builds the scene sample."""

    def __init__(
        self,
        node: TelemetryNode,
        robot: str,
        scene: SceneBuilder | None = None,
        capacity: int = RING_CAPACITY,
        on_error: Callable[[BaseException], None] | None = None,
    ) -> None:
        if capacity < 1 or capacity & (capacity - 1):
            raise ValueError(f"capacity must be a power of two, got {capacity}")
        self.node = node
        self.robot = robot
        self.capacity = capacity
        self._mask = capacity - 1
        self._slots = [new_record() for _ in range(capacity)]
        self.head = 0  # the loop's: records handed over
        self.tail = 0  # the sender's: records taken
        self.dropped = 0  # the loop's: records not made, the ring full
        self.sent = 0  # records whose samples were handed to the node
        self.errors = 0  # a record or a scene that could not be built or put (a bug: logged)
        self.scenes = 0
        self.cost = Histogram("telemetry_sender_record")  # building, encoding and putting one record
        self._scene_builder = scene
        self._scene: tuple[int, float, Any] | None = None  # (seq, t_s, path): the loop's, latest wins
        self._scene_seq = 0
        self._scene_done = 0
        self._on_error = on_error
        self._wake = threading.Lock()
        self._stop = False
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ the loop's side (never waits)

    def claim(self) -> list[Any] | None:
        """The record to fill for this tick, or None when the ring is full (the record is dropped,
        counted). Fill it and ``publish()``; a claimed record not published is reused next time."""
        h = self.head
        if h - self.tail >= self.capacity:
            self.dropped += 1
            return None
        return self._slots[h & self._mask]

    def publish(self) -> None:
        """Hand the claimed record over and wake the sender (never blocks)."""
        self.head += 1
        wake = self._wake
        if wake.locked():  # the sender holds it: waiting, or working; only the loop's thread releases it
            try:  # noqa: SIM105 (the hot path: no context manager)
                wake.release()
            except RuntimeError:  # close() released it from another thread in between: awake anyway
                pass

    def last(self) -> list[Any]:
        """The record published last (the loop's thread: the sender only reads it)."""
        return self._slots[(self.head - 1) & self._mask]

    def offer_scene(self, t_s: float, path: Any) -> None:
        """The scene's inputs (the path ahead, sampled in the loop's thread); the latest one wins."""
        self._scene_seq += 1
        self._scene = (self._scene_seq, t_s, path)
        wake = self._wake
        if wake.locked():
            with contextlib.suppress(RuntimeError):
                wake.release()

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> TelemetrySender:
        if self._thread is None:
            self._stop = False
            self._wake.acquire(blocking=False)  # held: the next publish() wakes the thread
            self._thread = threading.Thread(target=self._run, name="wmr-telemetry-sender", daemon=True)
            self._thread.start()
        return self

    def close(self, timeout_s: float = 1.0) -> bool:
        """Send what is queued, stop, join within ``timeout_s``; True when the thread ended."""
        t, self._thread = self._thread, None
        if t is None:
            return True
        self._stop = True
        with contextlib.suppress(RuntimeError):  # already released: the thread wakes anyway
            self._wake.release()
        t.join(timeout_s)
        return not t.is_alive()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def counters(self) -> dict[str, object]:
        h = self.cost
        return {
            "records": self.head,
            "records_sent": self.sent,
            "records_dropped": self.dropped,
            "records_pending": self.head - self.tail,
            "ring_capacity": self.capacity,
            "sender_errors": self.errors,
            "sender_mean_us": round(h.sum_ns / h.count / 1000.0, 2) if h.count else None,
            "sender_p99_us": h.percentile_us(99) if h.count else None,
            "sender_max_us": round(h.max_ns / 1000.0, 1) if h.count else None,
        }

    # ------------------------------------------------------------------ the sender's thread

    def _run(self) -> None:
        wake = self._wake
        while True:
            wake.acquire(timeout=IDLE_WAKE_S)
            stopping = self._stop
            self.drain()
            self._send_scene()
            if stopping:
                return

    def drain(self) -> int:
        """Send every record handed over (the sender's thread; a test may call it); how many."""
        n = 0
        node, robot, slots, mask, clock = self.node, self.robot, self._slots, self._mask, time.perf_counter_ns
        while True:
            t = self.tail
            if t == self.head:
                return n
            t0 = clock()
            try:
                state, odom = samples(robot, slots[t & mask])
                node.offer_state(state)
                if YIELD_S:
                    time.sleep(YIELD_S)
                if odom is not None:
                    node.offer_odom(odom)
                self.sent += 1
            except Exception as exc:  # a bug building a payload: the record is skipped, never the thread
                self._error(exc)
            self.tail = t + 1  # the slot is the loop's again
            self.cost.record(clock() - t0)
            n += 1
            if YIELD_S:
                time.sleep(YIELD_S)

    def _send_scene(self) -> None:
        sc = self._scene
        if sc is None or sc[0] == self._scene_done or self._scene_builder is None:
            return
        self._scene_done = sc[0]
        try:
            self.node.offer_scene(self._scene_builder(sc[1], sc[2]))
            self.scenes += 1
        except Exception as exc:
            self._error(exc)

    def _error(self, exc: BaseException) -> None:
        self.errors += 1
        if self._on_error is not None:
            with contextlib.suppress(Exception):
                self._on_error(exc)
