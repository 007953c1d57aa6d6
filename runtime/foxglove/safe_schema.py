"""Foxglove-safe copies of JSON Schemas, and payloads cleaned to match them.

Foxglove's JSON-schema parser (what reads a ``jsonschema`` channel of an MCAP file or a live JSON
channel) switches on each property's ``type``: it throws on a ``$ref``, a ``const`` without a type, a
type array (``["number", "null"]``) or an array of arrays, and wants ``properties`` on an object.
runtime/telemetry/schema.py is written for validators (``$ref`` to a nullable number, ``const`` schema
names); ``foxglove_safe`` derives a copy Foxglove reads and a validator still checks:

- ``$ref`` inlined (local ``#/$defs/...`` references), ``$defs`` dropped;
- ``const`` -> ``enum`` of the one value, with its type; an ``enum`` without a type gets its values' type;
- a type array -> its one non-null type; a property that could be null is no longer required (a
  cleaned payload leaves nulls out: ``strip_nulls``);
- an object without ``properties`` gets an empty one; an array of arrays becomes an array of strings
  (each inner array as JSON text: ``strip_nulls`` does that too, for the paths it is told).
"""

from __future__ import annotations

import copy
import json
from collections.abc import Mapping
from typing import Any

_JSON_TYPES = {bool: "boolean", int: "integer", float: "number", str: "string"}


def _resolve(ref: str, root: Mapping[str, Any]) -> Mapping[str, Any]:
    if not ref.startswith("#/"):
        raise ValueError(f"only local references are inlined, got {ref!r}")
    node: Any = root
    for part in ref[2:].split("/"):
        node = node[part]
    return node  # type: ignore[no-any-return]


def _nullable(s: Mapping[str, Any]) -> bool:
    t = s.get("type")
    return isinstance(t, list) and "null" in t


def _walk(s: Mapping[str, Any], root: Mapping[str, Any]) -> tuple[dict[str, Any], bool]:
    """(the safe copy of ``s``, whether a value of it may be null)."""
    out: dict[str, Any] = {}
    nullable = False
    if "$ref" in s:
        target, nullable = _walk(_resolve(s["$ref"], root), root)
        out.update(target)
    for key, value in s.items():
        if key in ("$ref", "$defs", "$id", "oneOf", "anyOf", "allOf"):
            continue
        if key == "type" and isinstance(value, list):
            types = [t for t in value if t != "null"]
            nullable = nullable or "null" in value
            if len(types) != 1:
                raise ValueError(f"a type array that is not one type or null: {value!r}")
            out["type"] = types[0]
        elif key == "const":
            out["enum"] = [value]
        elif key == "properties":
            props: dict[str, Any] = {}
            optional: set[str] = set()
            for name, sub in value.items():
                props[name], may_be_null = _walk(sub, root)
                if may_be_null:
                    optional.add(name)
            out["properties"] = props
            if "required" in s:
                out["required"] = [r for r in s["required"] if r not in optional]
        elif key == "required":
            out.setdefault("required", list(value))
        elif key in ("items", "additionalProperties") and isinstance(value, Mapping):
            sub, items_null = _walk(value, root)
            nullable = nullable or (key == "items" and items_null)  # strip_nulls leaves such an array out
            if key == "items" and sub.get("type") == "array":
                sub = {"type": "string", "description": "each item as JSON text"}
            out[key] = sub
        else:
            out[key] = copy.deepcopy(value)
    if nullable and out.get("description") == "null when not finite":
        out["description"] = "left out when not finite"
    if "type" not in out and "enum" in out and out["enum"]:
        out["type"] = _JSON_TYPES.get(type(out["enum"][0]), "string")
    if out.get("type") == "object":
        out.setdefault("properties", {})
    return out, nullable


def foxglove_safe(schema: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of ``schema`` without ``$ref``, ``const``, type arrays or arrays of arrays (see above)."""
    out, _ = _walk(schema, schema)
    return out


def violations(schema: Any, path: str = "") -> list[str]:
    """Where ``schema`` is not Foxglove-safe (empty: it is): a ``$ref``, a ``const``, a type array, a
    property or array item without a type, an object without properties, an array of arrays."""
    found: list[str] = []
    if isinstance(schema, Mapping):
        for key, value in schema.items():
            here = f"{path}/{key}"
            if key == "$ref":
                found.append(f"{here}: $ref")
            elif key == "const":
                found.append(f"{here}: const")
            elif key == "type" and not isinstance(value, str):
                found.append(f"{here}: type {value!r} is not one type")
        if schema.get("type") == "object" and not isinstance(schema.get("properties"), Mapping):
            found.append(f"{path}: an object without properties")
        props = schema.get("properties")
        if isinstance(props, Mapping):
            for name, sub in props.items():
                if not isinstance(sub, Mapping) or "type" not in sub:
                    found.append(f"{path}/properties/{name}: no type")
        items = schema.get("items")
        if schema.get("type") == "array":
            if not isinstance(items, Mapping) or "type" not in items:
                found.append(f"{path}/items: no type")
            elif items.get("type") == "array":
                found.append(f"{path}/items: an array of arrays")
        for key, value in schema.items():
            if isinstance(value, Mapping | list):
                found.extend(violations(value, f"{path}/{key}"))
    elif isinstance(schema, list):
        for i, value in enumerate(schema):
            found.extend(violations(value, f"{path}/{i}"))
    return found


def strip_nulls(value: Any) -> Any:
    """A payload as its Foxglove-safe schema describes it: null members of objects left out (a number
    that was not finite), an array holding a null left out whole, arrays of arrays as JSON text."""
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if v is None or (isinstance(v, list) and any(x is None for x in v)):
                continue
            out[str(k)] = strip_nulls(v)
        return out
    if isinstance(value, list):
        return [
            json.dumps(v, separators=(",", ":")) if isinstance(v, list) else strip_nulls(v) for v in value
        ]
    return value
