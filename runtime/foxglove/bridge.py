"""``wmr foxglove``: the robots' zenoh telemetry served to Foxglove over its WebSocket protocol.

A zenoh client (``FleetSubscriber``: scouting off, endpoint pinned, TLS as ``wmr telemetry``) takes one
robot's or every robot's state, odometry, scene and events; ``RobotMapper`` (runtime/foxglove/messages.py)
turns each into Foxglove's well-known messages, logged on channels of a ``foxglove-sdk`` WebSocket server
(``127.0.0.1:8765`` by default: loopback only unless told). Channels are advertised as a robot's first
sample arrives; the SDK sends a channel's messages only to the clients subscribed to it.

The server speaks the ``foxglove.sdk.v1`` subprotocol; ``@foxglove/ws-protocol`` clients (0.8) offer
``foxglove.websocket.v1`` only, which the SDK refuses (HTTP 400): such a client must offer both
(tests/foxglove_client/client.js does). Foxglove itself connects as it is.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import foxglove
from wmr.runtime.foxglove.messages import ChannelSpec, FleetMapper

if TYPE_CHECKING:
    from foxglove.websocket import WebSocketServer
    from wmr.runtime.telemetry.subscriber import FleetSubscriber, Received

KINDS = ("odom", "scene")  # subscribed beside state and events


class BridgeError(RuntimeError):
    """The WebSocket server could not start (the port is taken, the address is not local)."""


@dataclass(slots=True)
class BridgeCounts:
    received: int = 0
    published: int = 0
    undecodable: int = 0
    robots: list[str] = field(default_factory=list)


class FoxgloveBridge:
    """Drains ``sub`` and logs the mapped messages on a Foxglove WebSocket server at ``host:port``."""

    def __init__(
        self,
        sub: FleetSubscriber,
        host: str = "127.0.0.1",
        port: int = 8765,
        *,
        on_robot: Callable[[str], None] | None = None,
    ) -> None:
        self.sub = sub
        self.host = host
        self.port = port
        self.on_robot = on_robot
        self.counts = BridgeCounts()
        self.mapper = FleetMapper(fleet=sub.sel == "*")  # every robot: a body frame each (R/base_link)
        self._context = foxglove.Context()
        self._channels: dict[str, foxglove.Channel] = {}
        self._server: WebSocketServer | None = None

    def start(self) -> int:
        """Start the server; the port it listens on (BridgeError when it cannot)."""
        try:
            self._server = foxglove.start_server(
                name="wmr-runtime", host=self.host, port=self.port, context=self._context
            )
        except Exception as exc:  # the SDK raises its own error types (a port taken: an OSError's text)
            raise BridgeError(f"cannot serve Foxglove on {self.host}:{self.port}: {exc}") from None
        self.port = self._server.port
        return self.port

    def stop(self) -> None:
        for ch in self._channels.values():
            ch.close()
        self._channels.clear()
        server, self._server = self._server, None
        if server is not None:
            server.stop()

    def _channel(self, spec: ChannelSpec) -> foxglove.Channel:
        ch = self._channels.get(spec.topic)
        if ch is None:
            schema = foxglove.Schema(
                name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data
            )
            ch = foxglove.Channel(
                spec.topic, schema=schema, message_encoding=spec.message_encoding, context=self._context
            )
            self._channels[spec.topic] = ch
        return ch

    def handle(self, rec: Received) -> int:
        """One received sample to its Foxglove messages; how many were logged."""
        if rec.kind not in ("state", "odom", "scene", "events"):
            return 0
        self.counts.received += 1
        try:
            payload = json.loads(rec.payload)
        except ValueError:
            self.counts.undecodable += 1
            return 0
        if not isinstance(payload, dict):
            self.counts.undecodable += 1
            return 0
        robot = str(payload.get("robot") or rec.robot)
        if robot not in self.mapper.robots:
            self.counts.robots.append(robot)
            if self.on_robot is not None:
                self.on_robot(robot)
        outs = self.mapper.map(rec.kind, robot, payload, rec.unix_ns)
        for spec, data in outs:
            self._channel(spec).log(data, log_time=rec.unix_ns)
        self.counts.published += len(outs)
        return len(outs)

    def pump(self, timeout_s: float = 0.05) -> int:
        """Everything received so far (waiting up to ``timeout_s`` for the first): how many were handled."""
        n = 0
        for rec in self.sub.drain(timeout_s):
            self.handle(rec)
            n += 1
        return n

    def run(self, stopped: Callable[[], bool], duration_s: float | None = None) -> None:
        """Pump until ``stopped()`` or ``duration_s``."""
        end = time.monotonic() + duration_s if duration_s is not None else float("inf")
        while not stopped() and time.monotonic() < end:
            self.pump(min(0.05, max(0.0, end - time.monotonic())))
