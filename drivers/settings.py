"""Settings declared once: frozen dataclasses whose bounds, units and docs live in field metadata.

This is the one declaration mechanism of every configuration section (issue 12): a field states its
name and type (the annotation), its default, unit, bounds, choices and doc (``setting``) once, and
every reader works from that: the runtime's config layer builds a section generically from YAML, a
scenario or a plain dict (``wmr.runtime.config.sections``: it reads ``describe_settings`` and names
the key path in its errors), the operator's live changes find their keys by ``live``, and a driver's
settings class checks itself in ``__post_init__`` with ``check_settings``, so a bad value is refused
however it was built.

Why here: this module imports nothing but the standard library and ``wmr.drivers.errors``, so both
``wmr.drivers`` (which never imports ``wmr.runtime``) and ``wmr.runtime`` use it. ``wmr.control``
imports only itself and numpy, so its settings (gains, estimator, robot parameters) stay plain
dataclasses that validate themselves; the runtime declares the bounds and units of their keys
beside them (``wmr.runtime.config.sections.declare``), taking each default from the control class.

Allowed field types: float, int, bool, str, an Enum (read by its values), tuple[float, ...],
tuple[int, ...], tuple[str, ...] and tuple[tuple[float, ...], ...] (lists of points or rectangles),
and, for the runtime's nested sections, a dataclass (kind "section"). Floats must be finite (use 0
or a flag for "none"), ints are not bools, and the bounds of a tuple field apply to each number in it.

Beyond the bounds, ``setting`` takes what a reader needs: ``length`` (a tuple of exactly so many
numbers), ``live`` (an operator may change it while the loop runs) and ``parse`` (a key whose syntax
is none of the kinds: the config layer calls ``parse(section, name, default)`` instead of its own
reader; the drivers never need it).
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
import reprlib
import typing
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

from wmr.drivers.errors import DriverConfigError

#: The metadata keys ``setting`` writes (all present on every setting field).
SETTING_KEYS = ("unit", "min", "max", "gt", "lt", "choices", "doc", "length", "live", "parse")

#: Field kinds, by annotation.
_KINDS: dict[Any, str] = {
    float: "float",
    int: "int",
    bool: "bool",
    str: "str",
    tuple[float, ...]: "floats",
    tuple[float, float]: "floats",
    tuple[int, ...]: "ints",
    tuple[str, ...]: "strs",
    tuple[tuple[float, ...], ...]: "float_rows",
}


def field_kind(hint: Any) -> str | None:
    """The kind of a field annotation (None: not a settings type)."""
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return "enum"
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return "section"
    return _KINDS.get(hint)


class SettingError(DriverConfigError):
    """A setting out of its bounds or of the wrong type; ``field`` is the (indexed) field name and
    ``expected`` what was expected, so the config layer can prefix its own key path."""

    def __init__(self, field: str, expected: str, got: object) -> None:
        super().__init__(f"{field}: expected {expected}, got {_short_repr(got)}")
        self.field = field
        self.expected = expected
        self.got = got


def _short_repr(value: object) -> str:
    """repr() cut to about 60 characters: an error about a hostile value stays one short line."""
    if isinstance(value, int) and value.bit_length() > 128:  # repr() of a huge int may raise
        return "<a huge integer>"
    try:
        text = reprlib.repr(value)
    except Exception:  # an error message must not raise
        text = f"<{type(value).__name__}>"
    return text if len(text) <= 60 else text[:57] + "..."


class SettingInfo(NamedTuple):
    """One setting field, as the config layer needs it."""

    name: str
    kind: str  # "float", "int", "bool", "str", "enum", "floats", "ints", "strs", "float_rows" or "section"
    default: Any
    unit: str
    min: float | None
    max: float | None
    gt: float | None
    lt: float | None
    choices: tuple[Any, ...] | None
    doc: str
    length: int | None = None
    live: bool = False
    parse: Callable[..., Any] | None = None
    type: Any = None  # the annotation (the Enum or the section's dataclass)
    inline: bool = False  # a section whose keys sit in the enclosing mapping
    spec: Any = None  # a section's declaration when its class is a plain dataclass


def setting(
    default: Any,
    *,
    unit: str = "",
    min: float | None = None,
    max: float | None = None,
    gt: float | None = None,
    lt: float | None = None,
    choices: Sequence[Any] | None = None,
    doc: str = "",
    length: int | None = None,
    live: bool = False,
    parse: Callable[..., Any] | None = None,
) -> Any:
    """A dataclass field with its default and its bounds, unit and doc in the metadata."""
    if isinstance(default, list):
        raise TypeError("setting defaults must be immutable: pass a tuple, not a list")
    return dataclasses.field(
        default=default, metadata=_meta(unit, min, max, gt, lt, choices, doc, length, live, parse)
    )


def _meta(
    unit: str,
    min: float | None,
    max: float | None,
    gt: float | None,
    lt: float | None,
    choices: Sequence[Any] | None,
    doc: str,
    length: int | None,
    live: bool,
    parse: Callable[..., Any] | None,
) -> dict[str, Any]:
    return {
        "unit": unit,
        "min": min,
        "max": max,
        "gt": gt,
        "lt": lt,
        "choices": tuple(choices) if choices is not None else None,
        "doc": doc,
        "length": length,
        "live": live,
        "parse": parse,
    }


def subsection(factory: Callable[[], Any], *, doc: str = "", inline: bool = False, spec: Any = None) -> Any:
    """A nested section (a dataclass-typed field), default ``factory()``. ``inline``: its keys sit
    in this section's mapping rather than under the field's name; ``spec``: the declaration to read
    it by when its class is a plain one (``wmr.runtime.config.sections.declare``)."""
    return dataclasses.field(default_factory=factory, metadata={"doc": doc, "inline": inline, "spec": spec})


@functools.cache
def _kinds(cls: type) -> dict[str, str]:
    hints = typing.get_type_hints(cls)
    out: dict[str, str] = {}
    for f in dataclasses.fields(cls):
        kind = field_kind(hints[f.name])
        if kind is None:
            raise TypeError(f"{cls.__name__}.{f.name}: settings fields cannot be {hints[f.name]!r}")
        out[f.name] = kind
    return out


def describe_settings(cls: type) -> tuple[SettingInfo, ...]:
    """The fields of a settings class with their kind, default, bounds, unit and doc."""
    kinds = _kinds(cls)
    hints = typing.get_type_hints(cls)
    return tuple(_info(f, kinds[f.name], hints[f.name]) for f in dataclasses.fields(cls))


def describe_setting(cls: type, name: str) -> SettingInfo:
    """One declared field of a dataclass whose other fields need not be settings (a runtime record
    with a few keys read from a file, e.g. a driver's ``backend`` and ``seed``)."""
    hint = typing.get_type_hints(cls)[name]
    kind = field_kind(hint)
    if kind is None:
        raise TypeError(f"{cls.__name__}.{name}: settings fields cannot be {hint!r}")
    return _info(next(f for f in dataclasses.fields(cls) if f.name == name), kind, hint)


def _info(f: dataclasses.Field[Any], kind: str, hint: Any) -> SettingInfo:
    m = f.metadata
    default: Any = f.default  # dataclasses.MISSING: a required field
    factory: Any = f.default_factory
    if default is dataclasses.MISSING and factory is not dataclasses.MISSING:
        default = factory()
    return SettingInfo(
        f.name,
        kind,
        default,
        m.get("unit", ""),
        m.get("min"),
        m.get("max"),
        m.get("gt"),
        m.get("lt"),
        m.get("choices"),
        m.get("doc", ""),
        m.get("length"),
        bool(m.get("live", False)),
        m.get("parse"),
        hint,
        bool(m.get("inline", False)),
        m.get("spec"),
    )


def check_settings(obj: Any) -> None:
    """Validate a settings instance against its metadata; raise SettingError naming the field.

    Also normalises in place (a frozen dataclass is only written here, from ``__post_init__``):
    ints become floats in float fields and lists become tuples, as YAML gives lists.
    """
    if not dataclasses.is_dataclass(obj) or isinstance(obj, type):
        raise TypeError(f"check_settings needs a dataclass instance, got {obj!r}")
    kinds = _kinds(type(obj))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        checked = _check_value(f.name, kinds[f.name], value, f.metadata)
        if checked is not value:
            object.__setattr__(obj, f.name, checked)


def _check_value(name: str, kind: str, value: Any, meta: typing.Mapping[str, Any]) -> Any:
    unit = meta.get("unit", "")
    if kind == "bool":
        if not isinstance(value, bool):
            raise SettingError(name, "a boolean (true/false)", value)
        return value
    if kind == "str":
        if not isinstance(value, str):
            raise SettingError(name, "a string", value)
        _check_choices(name, value, meta)
        return value
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise SettingError(name, "an integer", value)
        _check_bounds(name, value, meta, unit)
        _check_choices(name, value, meta)
        return value
    if kind == "float":
        return _check_float(name, value, meta, unit)
    if kind in ("enum", "section"):  # the class of a field of these kinds checks itself
        return value
    if kind == "strs":
        if not isinstance(value, (tuple, list)) or not all(isinstance(v, str) for v in value):
            raise SettingError(name, "a list of strings", value)
        return tuple(value)
    if kind == "ints":
        if not isinstance(value, (tuple, list)):
            raise SettingError(name, "a list of integers", value)
        for i, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, int):
                raise SettingError(f"{name}[{i}]", "an integer", v)
            _check_bounds(f"{name}[{i}]", v, meta, unit)
        return value if isinstance(value, tuple) else tuple(value)
    if kind == "floats":
        if not isinstance(value, (tuple, list)):
            raise SettingError(name, "a list of numbers", value)
        items = tuple(_check_float(f"{name}[{i}]", v, meta, unit) for i, v in enumerate(value))
        return value if isinstance(value, tuple) and items == value else items
    # float_rows
    if not isinstance(value, (tuple, list)):
        raise SettingError(name, "a list of lists of numbers", value)
    rows = []
    for i, row in enumerate(value):
        if not isinstance(row, (tuple, list)):
            raise SettingError(f"{name}[{i}]", "a list of numbers", row)
        rows.append(tuple(_check_float(f"{name}[{i}][{j}]", v, meta, unit) for j, v in enumerate(row)))
    out = tuple(rows)
    return value if isinstance(value, tuple) and out == value else out


def _check_float(name: str, value: Any, meta: typing.Mapping[str, Any], unit: str) -> Any:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SettingError(name, f"a number{' in ' + unit if unit else ''}", value)
    if not math.isfinite(value):
        raise SettingError(name, "a finite number", value)
    _check_bounds(name, value, meta, unit)
    _check_choices(name, value, meta)
    return value if isinstance(value, float) else float(value)


def _check_bounds(name: str, value: float, meta: typing.Mapping[str, Any], unit: str) -> None:
    lo, gt, hi, lt = meta.get("min"), meta.get("gt"), meta.get("max"), meta.get("lt")
    if (
        (lo is None or value >= lo)
        and (gt is None or value > gt)
        and (hi is None or value <= hi)
        and (lt is None or value < lt)
    ):
        return
    parts = [f"{op} {_fmt(b)}" for op, b in ((">=", lo), (">", gt), ("<=", hi), ("<", lt)) if b is not None]
    raise SettingError(name, " and ".join(parts) + (f" {unit}" if unit else ""), value)


def _check_choices(name: str, value: object, meta: typing.Mapping[str, Any]) -> None:
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise SettingError(name, "one of " + ", ".join(repr(c) for c in choices), value)


def _fmt(value: object) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return repr(value)


def check_rows(name: str, rows: tuple[tuple[float, ...], ...], width: int, what: str) -> None:
    """Refuse rows of the wrong length (``what`` names the row layout, e.g. "(x0, y0, x1, y1)")."""
    for i, row in enumerate(rows):
        if len(row) != width:
            raise SettingError(f"{name}[{i}]", f"{width} numbers {what}", list(row))
