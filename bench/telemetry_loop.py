"""The loop's tick with telemetry publishing to a subscriber in another process, or with telemetry off.

Usage: ``python -m bench.telemetry_loop [--rate HZ] [--seconds S] [--telemetry on|off] [--json]``

What is measured: ``Runtime(cfg, robot_ports(cfg)).run(S)`` with the embedded configs/sim.yaml (every
driver a fake fed from the simulated plant, ESO-ASMC on the circle) at ``--rate`` (``loop.rate_hz``),
the telemetry node at ``telemetry.rate_hz`` 50 connected to a zenoh peer in a child process (listening
on a free loopback port, up before the loop starts) subscribed to ``wmr/sim/telemetry/**`` (state, odometry, scene; the viewer is
elsewhere, as on the robot). ``--telemetry off`` runs the same loop with the node not opened (the child
still runs, idle): the difference is what telemetry costs the loop, the encoding and the put wherever
they run and the interference of a sender thread on the GIL included.

The figures are the loop's own 1 us histograms (runtime/loop/timing.py): the wake latency (how late
the loop woke after its deadline), the tick (wake to the end of the publish stage) and each stage,
p50 / p99 / p99.9 / max, and the overruns. The child reports what it received (per key) and the state
samples' one-way latency (their ``mono_ns``, CLOCK_MONOTONIC, to the child's reception). The
telemetry node's counters (``TelemetryNode.counters()``) are added when the node was open.

A tick hook (``PhaseProbe``) splits each tick's wake latency and compute by its phase in the
telemetry period: the tick that hands a record over, the tick after it (where a sender thread's GIL
work would show, in the wake), the others. Experiments, for docs/benchmarks.md: ``--switch-interval-us``
(``sys.setswitchinterval`` for the run), ``--sender-yield-us`` (the sender sleeps between a record's
pieces), ``--sender-poll-ms`` (the loop never wakes the sender; it looks every so often).

It prints one JSON object (``--json``) or a short table; it judges nothing (exit 0). The figures of
issue 15 (docs/benchmarks.md, "Telemetry off the loop thread") are runs of this script alternated with
the same script in a worktree of the commit before (``git worktree add``).
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
from array import array
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from wmr.runtime.config.runtime_config import load_config
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.loop.sdnotify import SdNotifier
from wmr.runtime.loop.timing import STAGES, Histogram
from wmr.runtime.ports import robot_ports
from wmr.runtime.telemetry.publisher import TelemetryNode

_CHILD = """
import json, sys, time, zenoh
c = zenoh.Config()
c.insert_json5("mode", '"peer"')
c.insert_json5("listen/endpoints", json.dumps([sys.argv[1]]))
c.insert_json5("scouting/multicast/enabled", "false")
c.insert_json5("scouting/gossip/enabled", "false")
s = zenoh.open(c)  # the robot connects to it (telemetry.connect): up before the loop starts
counts = {}
lat = []
def on(sample):
    now = time.monotonic_ns()
    key = str(sample.key_expr).rsplit("/", 1)[-1]
    counts[key] = counts.get(key, 0) + 1
    if key == "state":
        lat.append(now - json.loads(sample.payload.to_bytes())["mono_ns"])
sub = s.declare_subscriber("wmr/sim/telemetry/**", on)
print("ready", flush=True)
sys.stdin.read()
time.sleep(0.3)
sub.undeclare()
s.close()
lat.sort()
q = lambda p: lat[min(len(lat) - 1, int(len(lat) * p))] / 1e3 if lat else None
print(json.dumps({"counts": counts, "latency_p50_us": q(0.5), "latency_p99_us": q(0.99),
                  "latency_max_us": lat[-1] / 1e3 if lat else None}), flush=True)
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _hist(h: Histogram) -> dict[str, Any]:
    if not h.count:
        return {"count": 0}
    return {
        "p50_us": h.percentile_us(50),
        "p99_us": h.percentile_us(99),
        "p99_9_us": h.percentile_us(99.9),
        "max_us": round(h.max_ns / 1000.0, 1),
        "mean_us": round(h.sum_ns / h.count / 1000.0, 2),
    }


class PhaseProbe:
    """A tick hook: each tick's wake latency and the previous tick's compute time (the loop's own
    histograms' sums, differenced), by the tick's phase in the telemetry period: ``record`` is a tick
    that hands a record over (tick index 0 mod N), ``after`` the tick after it (the sender works
    while the loop sleeps before it), ``other`` the ticks the sender should have left alone. The same
    phases with telemetry off are the yardstick: the difference is the GIL interference."""

    PHASES = ("record", "after", "other")

    def __init__(self, every: int) -> None:
        self.every = every
        self.wake: dict[str, array[int]] = {p: array("q") for p in self.PHASES}
        self.tick: dict[str, array[int]] = {p: array("q") for p in self.PHASES}
        self._w = 0
        self._t = 0

    def _phase(self, k: int) -> str:
        r = k % self.every
        return "record" if r == 0 else "after" if r == 1 else "other"

    def __call__(self, rt: Runtime, now_s: float) -> None:
        st = rt.stats
        w, t = st.wake.sum_ns, st.tick.sum_ns
        k = st.ticks  # this tick's index; telemetry offers on ticks 0, N, 2N, ...
        if k > 1:
            self.wake[self._phase(k)].append(w - self._w)
            self.tick[self._phase(k - 1)].append(t - self._t)
        self._w, self._t = w, t

    def summary(self) -> dict[str, Any]:
        def q(xs: array[int]) -> dict[str, Any]:
            v = sorted(xs)
            if not v:
                return {"count": 0}

            def pick(p: float) -> float:
                return round(v[min(len(v) - 1, int(len(v) * p))] / 1e3, 1)

            return {
                "count": len(v),
                "p50_us": pick(0.5),
                "p99_us": pick(0.99),
                "max_us": round(v[-1] / 1e3, 1),
            }

        return {p: {"wake": q(self.wake[p]), "tick": q(self.tick[p])} for p in self.PHASES}


def measure(rate_hz: float, seconds: float, telemetry: bool) -> dict[str, Any]:
    endpoint = f"tcp/127.0.0.1:{_free_port()}"  # the child's: the robot connects to it
    cfg = load_config()
    cfg = replace(
        cfg,
        loop=replace(cfg.loop, rate_hz=rate_hz),
        telemetry=replace(
            cfg.telemetry,
            enabled=telemetry,
            listen=(f"tcp/127.0.0.1:{_free_port()}",),
            connect=(endpoint,),
            rate_hz=50.0,
        ),
    )
    nodes: list[TelemetryNode] = []
    close = TelemetryNode.close

    def keep(self: TelemetryNode) -> None:  # the node's counters after it closed (flushed)
        close(self)
        if self not in nodes:
            nodes.append(self)

    TelemetryNode.close = keep  # type: ignore[method-assign]
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, endpoint],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert child.stdout is not None and child.stdin is not None
    try:
        if child.stdout.readline().strip() != "ready":
            raise RuntimeError("the subscriber process did not start")
        probe = PhaseProbe(cfg.telemetry.every(rate_hz))
        rt = Runtime(cfg, robot_ports(cfg, notifier=SdNotifier(None), tick_hooks=[probe]))
        summary = rt.run(seconds)
        out_text, _ = child.communicate("", timeout=20.0)
        received = json.loads(out_text.splitlines()[-1])
    finally:
        TelemetryNode.close = close  # type: ignore[method-assign]
        if child.poll() is None:
            child.kill()
            child.wait(timeout=5.0)
    st = summary.stats
    return {
        "rate_hz": rate_hz,
        "seconds": seconds,
        "telemetry": telemetry,
        "ticks": st.ticks,
        "wake": _hist(st.wake),
        "tick": _hist(st.tick),
        "stages": {name: _hist(st.stages[name]) for name in STAGES},
        "overruns": st.overruns,
        "missed_ticks": st.missed_ticks,
        "phases": probe.summary(),
        "received": received,
        "node": nodes[0].counters() if nodes else None,
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.telemetry_loop", description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=1000.0, help="loop rate in Hz (default 1000)")
    ap.add_argument("--seconds", type=float, default=10.0, help="run length in s (default 10)")
    ap.add_argument("--telemetry", choices=("on", "off"), default="on")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument(
        "--switch-interval-us", type=float, default=None, help="sys.setswitchinterval for the run"
    )
    ap.add_argument("--sender-yield-us", type=float, default=None, help="the sender's sleep between pieces")
    ap.add_argument(
        "--sender-poll-ms", type=float, default=None, help="the sender polls; the loop never wakes it"
    )
    args = ap.parse_args(argv)
    if args.switch_interval_us is not None:
        sys.setswitchinterval(args.switch_interval_us / 1e6)
    if args.sender_yield_us is not None:
        from wmr.runtime.telemetry import sender

        sender.YIELD_S = args.sender_yield_us / 1e6
    if args.sender_poll_ms is not None:  # the loop does not wake the sender: it looks every so often
        from wmr.runtime.telemetry import sender

        def publish(self: sender.TelemetrySender) -> None:
            self.head += 1

        sender.TelemetrySender.publish = publish  # type: ignore[method-assign]
        sender.IDLE_WAKE_S = args.sender_poll_ms / 1e3
    res = measure(args.rate, args.seconds, args.telemetry == "on")
    if args.json:
        print(json.dumps(res), flush=True)
        return 0
    print(f"{res['rate_hz']:g} Hz, {res['seconds']:g} s, telemetry {args.telemetry}: {res['ticks']} ticks, "
          f"overruns {res['overruns']}, missed {res['missed_ticks']}, received {res['received']}")  # fmt: skip
    rows = [("wake", res["wake"]), ("tick", res["tick"])] + [(f"  {n}", res["stages"][n]) for n in STAGES]
    print(f"{'':12} {'p50':>8} {'p99':>8} {'p99.9':>8} {'max':>8} {'mean':>8}")
    for name, h in rows:
        if h.get("count") == 0:
            continue
        print(f"{name:12} {h['p50_us']:8.1f} {h['p99_us']:8.1f} {h['p99_9_us']:8.1f} {h['max_us']:8.1f} "
              f"{h['mean_us']:8.2f}")  # fmt: skip
    for phase, v in res["phases"].items():
        print(f"{phase}: wake {v['wake']}, tick {v['tick']}")
    if res["node"]:
        print("node:", json.dumps(res["node"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
