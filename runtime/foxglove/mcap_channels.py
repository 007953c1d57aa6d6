"""The Foxglove channels of an MCAP file (``wmr telemetry --record``, ``wmr run --record``): the mapped
messages (runtime/foxglove/messages.py) written with their schemas through an ``mcap`` Writer."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from wmr.runtime.foxglove.messages import ChannelSpec, Out


class McapFoxglove:
    """Registers each channel's schema and channel on first use, then writes its messages."""

    def __init__(self, writer: Any, metadata: dict[str, str] | None = None) -> None:
        self._w = writer
        self._meta = metadata or {}
        self._schemas: dict[tuple[str, bytes], int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self.messages = 0
        self.bytes = 0

    def channel(self, spec: ChannelSpec) -> int:
        ch = self._channels.get(spec.topic)
        if ch is None:
            key = (spec.schema_name, spec.schema_data)
            sid = self._schemas.get(key)
            if sid is None:
                sid = self._w.register_schema(spec.schema_name, spec.schema_encoding, spec.schema_data)
                self._schemas[key] = sid
            ch = self._w.register_channel(spec.topic, spec.message_encoding, sid, dict(self._meta))
            self._channels[spec.topic] = ch
        return ch

    def write(self, outs: Iterable[Out], log_time_ns: int) -> int:
        """Write ``outs`` at ``log_time_ns`` (also their publish time); how many."""
        n = 0
        for spec, data in outs:
            ch = self.channel(spec)
            seq = self._seq.get(ch, 0) + 1
            self._seq[ch] = seq
            self._w.add_message(ch, log_time_ns, data, log_time_ns, seq)
            n += 1
            self.bytes += len(data)
        self.messages += n
        return n
