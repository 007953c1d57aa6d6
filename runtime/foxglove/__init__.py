"""Foxglove: the robot's telemetry as Foxglove's well-known schemas, live (``wmr foxglove``) and in
recordings (``wmr telemetry --record``, ``wmr run --record``). docs/foxglove.md.

``messages`` maps telemetry payloads to Foxglove messages (one mapping for the live bridge and both
recorders), ``scalars`` the plottable values and their JSON Schema, ``safe_schema`` derives
Foxglove-safe JSON Schemas from runtime/telemetry/schema.py, ``bridge`` serves them over Foxglove's
WebSocket protocol (the ``foxglove-sdk``).
"""
