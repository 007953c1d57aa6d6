"""``wmr foxglove``: serve the robots' telemetry to Foxglove (its WebSocket protocol), live.

A zenoh client like ``wmr telemetry`` (the same ``--connect`` and TLS options; scouting off) and a
Foxglove WebSocket server on ``--host:--port`` (127.0.0.1:8765 by default: loopback only). In Foxglove:
Open connection, Foxglove WebSocket, ``ws://127.0.0.1:8765``; docs/foxglove.md has the topics and a
layout (docs/foxglove-layout.json). Exit codes: 0 stopped (Ctrl-C, SIGTERM, ``--duration``), 1 no zenoh
connection or the port cannot be served, 2 usage.
"""

from __future__ import annotations

import argparse
import re
import signal
import sys
from types import FrameType
from typing import Any

from wmr.runtime.cli.arguments import robot_id

_ROBOT = re.compile(r"[A-Za-z0-9_-]{1,64}")


def add_parser(sub: Any, add_connection: Any) -> None:
    p = sub.add_parser(
        "foxglove",
        help="serve the robots' telemetry to Foxglove (WebSocket), live",
        description="Bridge one robot's or every robot's zenoh telemetry to a Foxglove WebSocket server "
        "(well-known schemas: tf, pose, reference, estimate, path, trail, scene, scalars, log; "
        "docs/foxglove.md). In Foxglove: Open connection, Foxglove WebSocket, ws://HOST:PORT.",
    )
    p.add_argument(
        "--robot", type=robot_id, default="all", metavar="ID", help="robot_id to bridge, or 'all' (default)"
    )
    add_connection(p)
    p.add_argument(
        "--host", default="127.0.0.1", metavar="ADDR", help="address to serve on (default 127.0.0.1)"
    )
    p.add_argument("--port", type=int, default=8765, metavar="N", help="port (default 8765; 0: any free one)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument(
        "--timeout", type=float, default=3.0, metavar="S", help="zenoh connection timeout (default 3)"
    )
    p.set_defaults(func=main_foxglove)


def _usage(message: str) -> int:
    print(f"wmr foxglove: {message}", file=sys.stderr)
    return 2


def main_foxglove(args: argparse.Namespace) -> int:
    from wmr.runtime.cli.telemetry import connection

    if args.robot != "all" and not _ROBOT.fullmatch(args.robot):
        return _usage(f"--robot {args.robot!r}: a robot_id is 1-64 of A-Z a-z 0-9 - _ (or 'all')")
    if not 0 <= args.port <= 65535:
        return _usage(f"--port {args.port}: not a port (0-65535)")
    if args.duration is not None and not args.duration > 0:
        return _usage("--duration must be > 0")
    if not args.timeout > 0:
        return _usage("--timeout must be > 0")
    conn = connection(args)
    if isinstance(conn, str):
        return _usage(conn)
    endpoints, _ = conn
    from wmr.runtime.foxglove.bridge import KINDS, BridgeError, FoxgloveBridge
    from wmr.runtime.telemetry.subscriber import FleetSubscriber, TelemetryClientError

    sub = FleetSubscriber(
        endpoints,
        args.robot,
        tls_ca=args.tls_ca,
        tls_cert=args.tls_cert,
        tls_key=args.tls_key,
        timeout_s=args.timeout,
        kinds=KINDS,
    )
    try:
        sub.open()
    except TelemetryClientError as exc:
        print(f"wmr foxglove: {exc}", file=sys.stderr)
        return 1
    bridge = FoxgloveBridge(
        sub,
        args.host,
        args.port,
        on_robot=lambda r: print(f"wmr foxglove: robot {r}: topics /{r}/...", file=sys.stderr, flush=True),
    )
    try:
        port = bridge.start()
    except BridgeError as exc:
        sub.close()
        print(f"wmr foxglove: {exc}", file=sys.stderr)
        return 1
    print(
        f"wmr foxglove: serving ws://{args.host}:{port} (robot {args.robot}, zenoh {', '.join(endpoints)}); "
        "in Foxglove: Open connection, Foxglove WebSocket",
        file=sys.stderr,
        flush=True,
    )
    stop = False

    def on_signal(signum: int, frame: FrameType | None) -> None:
        nonlocal stop
        stop = True

    previous = signal.signal(signal.SIGTERM, on_signal)
    try:
        bridge.run(lambda: stop, args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        bridge.stop()
        sub.close()
    c = bridge.counts
    print(
        f"wmr foxglove: {c.received} samples from {len(c.robots)} robot(s), {c.published} messages served",
        file=sys.stderr,
    )
    return 0
