"""Build a frozen settings dataclass from a YAML section, generically and with key paths in errors.

Drivers (which never import runtime) declare their settings as dataclasses with bounds and units in
field metadata (wmr.drivers.settings.setting); the estimator's settings validate themselves. This module
reads each field by its annotated type, checks the metadata bounds, and turns any ValueError of the
constructor into a ConfigError at the section's path.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, TypeVar

from wmr.drivers.errors import DriverError
from wmr.drivers.settings import SettingError
from wmr.runtime.config.tools import MAX_INT_BITS, ConfigError, Section, show

T = TypeVar("T")


def _read_field(sec: Section, f: dataclasses.Field[Any], ftype: Any) -> Any:
    meta = f.metadata
    default = f.default if f.default is not dataclasses.MISSING else None
    name = f.name
    bounds = {k: meta[k] for k in ("min", "max", "gt", "lt") if meta.get(k) is not None}
    unit = str(meta.get("unit", ""))
    origin = typing.get_origin(ftype)
    if ftype is bool:
        return sec.get_bool(name, default) if default is not None else sec.get_bool(name)
    if ftype is int:
        return (
            sec.get_int(name, default, min=bounds.get("min"), max=bounds.get("max"))
            if default is not None
            else sec.get_int(name, min=bounds.get("min"), max=bounds.get("max"))
        )
    if ftype is float:
        if default is None:
            return sec.get_float(name, unit=unit, **bounds)
        return sec.get_float(name, float(default), unit=unit, **bounds)
    if ftype is str:
        choices = meta.get("choices")
        return (
            sec.get_str(name, default, choices=choices)
            if default is not None
            else sec.get_str(name, choices=choices)
        )
    if origin is tuple:
        args = typing.get_args(ftype)
        raw = sec.raw(name, default if default is not None else ())
        return _tuple_value(sec.key_path(name), raw, args)
    raise ConfigError(sec.key_path(name), f"unsupported setting type {ftype!r}")


def _tuple_value(path: str, raw: Any, args: tuple[Any, ...]) -> tuple[Any, ...]:
    if isinstance(raw, tuple):
        raw = list(raw)
    if not isinstance(raw, list):
        raise ConfigError(path, f"expected a list, got {type(raw).__name__}")
    inner = args[0] if args else Any
    out: list[Any] = []
    for i, item in enumerate(raw):
        if typing.get_origin(inner) is tuple:
            out.append(_tuple_value(f"{path}[{i}]", item, typing.get_args(inner)))
        elif inner is float:
            # A huge int would overflow float(): the range check is the settings class's, later.
            if isinstance(item, bool) or not isinstance(item, int | float) or _too_big(item):
                raise ConfigError(f"{path}[{i}]", f"expected a number, got {show(item)}")
            out.append(float(item))
        elif inner is int:
            if isinstance(item, bool) or not isinstance(item, int) or _too_big(item):
                raise ConfigError(f"{path}[{i}]", f"expected a whole number, got {show(item)}")
            out.append(item)
        else:
            out.append(item)
    return tuple(out)


def _too_big(item: int | float) -> bool:
    return isinstance(item, int) and item.bit_length() > MAX_INT_BITS


def build_settings(cls: type[T], sec: Section) -> T:
    """An instance of the dataclass ``cls`` from ``sec``; unknown keys and bad values are ConfigErrors."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        if not sec.has(f.name) and (
            f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
        ):
            sec.raw(f.name, None)  # mark as known
            continue
        values[f.name] = _read_field(sec, f, hints[f.name])
    sec.finish()
    try:
        return cls(**values)
    except SettingError as exc:
        raise ConfigError(sec.key_path(exc.field), f"expected {exc.expected}, got {show(exc.got)}") from None
    except (ValueError, TypeError, DriverError) as exc:
        raise ConfigError(sec.path, str(exc)) from None
