"""Telemetry and remote commands over zenoh: the robot's node, its payloads, and the tools that read them.

- ``config``: the ``telemetry`` config section (``parse_telemetry``) and the zenoh config built from it.
- ``schema``: the JSON payloads (``state_sample`` for the loop) and their JSON Schema.
- ``publisher``: ``TelemetryNode``, the robot side (state, events, status, liveliness, commands).
- ``subscriber``: the operator side (``wmr telemetry``: live view, MCAP recording and plots; ``wmr cmd``).

docs/telemetry.md and docs/security.md describe keys, payloads, rates, TLS and access control.
zenoh is imported lazily, by the functions that need it: importing these modules does not load it.
"""
