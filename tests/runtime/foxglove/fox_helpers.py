"""Shared by the Foxglove tests: every channel of an MCAP file decoded with its declared schema and
encoding (protobuf from the FileDescriptorSet in the schema record, ros1msg with the project's own
decoders, JSON validated with jsonschema against the declared schema), and the Foxglove-safe check."""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jsonschema
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.json_format import MessageToDict
from mcap.reader import make_reader
from wmr.runtime.foxglove.safe_schema import violations
from wmr.runtime.record import driver_calls
from wmr.runtime.record import format as rf

ROS1_DECODERS: dict[str, Callable[[bytes], Any]] = {
    "wmr/Tick": rf.decode_tick,
    "wmr/CanFrames": rf.decode_can_batch,
    "wmr/SerialChunks": rf.decode_serial_batch,
    "wmr/DriverCalls": driver_calls.decode_calls,
}


def protobuf_class(name: str, data: bytes) -> Any:
    """The message class ``name`` from a schema record's FileDescriptorSet."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(data)
    pool = descriptor_pool.DescriptorPool()
    pending = list(fds.file)
    while pending:  # dependencies first, whatever order the set lists them in
        left = []
        for fd in pending:
            try:
                pool.Add(fd)
            except TypeError:
                left.append(fd)
        if len(left) == len(pending):
            raise AssertionError(f"{name}: the FileDescriptorSet does not resolve: {[f.name for f in left]}")
        pending = left
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def decode_all(path: Path) -> dict[str, list[Any]]:
    """topic -> its decoded messages (protobuf as dicts, JSON as parsed); asserts every message decodes
    and validates, and every JSON Schema is Foxglove-safe."""
    out: dict[str, list[Any]] = defaultdict(list)
    classes: dict[int, Any] = {}
    validators: dict[int, jsonschema.Draft202012Validator] = {}
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            assert schema is not None, channel.topic
            topic, enc = channel.topic, schema.encoding
            if enc == "protobuf":
                assert channel.message_encoding == "protobuf", topic
                cls = classes.get(schema.id)
                if cls is None:
                    cls = classes[schema.id] = protobuf_class(schema.name, schema.data)
                msg = cls.FromString(message.data)
                assert msg.ByteSize() == len(message.data), f"{topic}: bytes left over"
                out[topic].append(MessageToDict(msg, preserving_proto_field_name=True))
            elif enc == "ros1msg":
                assert channel.message_encoding == "ros1", topic
                out[topic].append(ROS1_DECODERS[schema.name](message.data))
            elif enc == "jsonschema":
                assert channel.message_encoding == "json", topic
                v = validators.get(schema.id)
                if v is None:
                    declared = json.loads(schema.data)
                    assert violations(declared) == [], f"{topic} ({schema.name}): {violations(declared)}"
                    jsonschema.Draft202012Validator.check_schema(declared)
                    v = validators[schema.id] = jsonschema.Draft202012Validator(declared)
                payload = json.loads(message.data)
                v.validate(payload)
                out[topic].append(payload)
            else:
                raise AssertionError(f"{topic}: schema encoding {enc!r}")
    return dict(out)
