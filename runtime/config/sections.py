"""Configuration sections built from their declaration: YAML, a scenario, a live change or a plain dict.

A section is declared once (issue 12), either

- as a frozen dataclass whose fields carry their unit, bounds, choices, doc and default in metadata
  (``wmr.drivers.settings.setting``; a nested section is a ``subsection``): every driver's settings
  and the runtime's own sections (``loop``, ``controller``, ``systemd``, ...), or
- for a plain dataclass that cannot import that mechanism (``wmr.control`` imports only itself and
  numpy: gains, robot parameters), by ``declare(cls, base, key=key(...), ...)`` here: name, type and
  default come from the class (or the ``base`` instance), bounds and unit from the ``key``.

``build(spec, section)`` reads every key in declared order (the first bad key is the one reported),
rejects unknown keys, and constructs the object; a ValueError of the constructor (a cross-field
check of a self-validating class) becomes a ConfigError at the section's path. ``read_key`` reads
one declared key (``keys_of``: a section's keys by name) where a parser still sequences keys itself
(cross-checks between them, a default that depends on another key).
``section_from_dict`` is the same from a plain dict (a recording's JSON), ``section_to_dict`` the
inverse, and ``live_keys`` lists the keys an operator may change while the loop runs.
"""

from __future__ import annotations

import dataclasses
import functools
import typing
from collections.abc import Callable, Mapping
from typing import Any, Generic, TypeVar

from wmr.drivers.errors import DriverError
from wmr.drivers.settings import SettingError, SettingInfo, describe_settings, field_kind
from wmr.runtime.config.tools import MAX_INT_BITS, REQUIRED, ConfigError, Section, show

T = TypeVar("T")


@dataclasses.dataclass(frozen=True, slots=True)
class Spec(Generic[T]):
    """A section's declaration: its class, its keys in reading order, the instance giving defaults."""

    cls: type[T]
    keys: tuple[SettingInfo, ...]
    base: Any = None  # declare(): the defaults (built by dataclasses.replace); None: cls(**values)


@dataclasses.dataclass(frozen=True, slots=True)
class Key:
    """The bounds and unit of one key of a plain dataclass (``declare``)."""

    unit: str = ""
    min: float | None = None
    max: float | None = None
    gt: float | None = None
    lt: float | None = None
    choices: tuple[Any, ...] | None = None
    doc: str = ""
    length: int | None = None
    live: bool = False
    parse: Callable[..., Any] | None = None
    spec: Spec[Any] | None = None  # a nested section's declaration


def key(**bounds: Any) -> Key:
    """``Key(...)``; ``choices`` may be any sequence."""
    if bounds.get("choices") is not None:
        bounds["choices"] = tuple(bounds["choices"])
    return Key(**bounds)


def declare(cls: type[T], base: T | None = None, /, **keys: Key) -> Spec[T]:
    """The declaration of a plain dataclass: the named keys, in this order, defaults from ``base``
    (default ``cls()``); its fields not named keep ``base``'s value."""
    defaults = cls() if base is None else base
    hints = typing.get_type_hints(cls)
    infos = []
    for name, k in keys.items():
        kind = field_kind(hints[name])
        if kind is None:
            raise TypeError(f"{cls.__name__}.{name}: settings fields cannot be {hints[name]!r}")
        bounds = {f.name: getattr(k, f.name) for f in dataclasses.fields(Key)}
        infos.append(SettingInfo(name, kind, getattr(defaults, name), type=hints[name], **bounds))
    return Spec(cls, tuple(infos), defaults)


@functools.cache
def _spec_of_class(cls: type) -> Spec[Any]:
    return Spec(cls, describe_settings(cls))


def spec_of(what: type[T] | Spec[T]) -> Spec[T]:
    """The declaration of a metadata-declared (or plain, unbounded) dataclass, or ``what`` itself."""
    if isinstance(what, Spec):
        return what
    spec: Spec[T] = _spec_of_class(typing.cast(type, what))
    return spec


def keys_of(what: type | Spec[Any]) -> dict[str, SettingInfo]:
    """A section's declared keys by name, for a parser that sequences them itself (``read_key``)."""
    return {info.name: info for info in spec_of(what).keys}


def without_units(spec: Spec[T]) -> Spec[T]:
    """``spec`` with no unit named in its messages (a section whose messages never named one)."""
    return Spec(spec.cls, tuple(info._replace(unit="") for info in spec.keys), spec.base)


def read_key(sec: Section, info: SettingInfo, default: Any = dataclasses.MISSING) -> Any:
    """One key by its declaration (``default``: instead of the declared one)."""
    name = info.name
    if default is dataclasses.MISSING:
        default = info.default
    if info.parse is not None:
        return info.parse(sec, name, default)
    d: Any = REQUIRED if default is dataclasses.MISSING else default
    kind = info.kind
    if kind == "bool":
        return sec.get_bool(name, d)
    if kind == "int":
        return sec.get_int(name, d, min=_int_bound(info.min), max=_int_bound(info.max))
    if kind == "float":
        bounds = {"min": info.min, "max": info.max, "gt": info.gt, "lt": info.lt}
        return sec.get_float(name, d if d is REQUIRED else float(d), unit=info.unit, **bounds)
    if kind == "str":
        return sec.get_str(name, d, choices=info.choices)
    if kind == "enum":
        values = [e.value for e in info.type]
        return info.type(sec.get_str(name, d if d is REQUIRED else d.value, choices=values))
    if info.length is not None:
        return sec.get_floats(name, d, length=info.length, unit=info.unit)
    if kind in ("floats", "ints", "float_rows"):
        return _tuple_value(sec.key_path(name), sec.raw(name, () if d is REQUIRED else d), info.type)
    raise ConfigError(sec.key_path(name), f"unsupported setting type {info.type!r}")


def _int_bound(bound: float | None) -> int | None:
    return None if bound is None else int(bound)


def _tuple_value(path: str, raw: Any, ftype: Any) -> tuple[Any, ...]:
    if isinstance(raw, tuple):
        raw = list(raw)
    if not isinstance(raw, list):
        raise ConfigError(path, f"expected a list, got {type(raw).__name__}")
    args = typing.get_args(ftype)
    inner = args[0] if args else Any
    out: list[Any] = []
    for i, item in enumerate(raw):
        if typing.get_origin(inner) is tuple:
            out.append(_tuple_value(f"{path}[{i}]", item, inner))
        elif inner is float:
            # A huge int would overflow float(): the range check is the settings class's, later.
            if isinstance(item, bool) or not isinstance(item, int | float) or _too_big(item):
                raise ConfigError(f"{path}[{i}]", f"expected a number, got {show(item)}")
            out.append(float(item))
        elif inner is int:
            if isinstance(item, bool) or not isinstance(item, int) or _too_big(item):
                raise ConfigError(f"{path}[{i}]", f"expected a whole number, got {show(item)}")
            out.append(item)
        elif inner is str:
            if not isinstance(item, str):
                raise ConfigError(f"{path}[{i}]", f"expected a string, got {show(item)}")
            out.append(item)
        else:
            out.append(item)
    return tuple(out)


def _too_big(item: int | float) -> bool:
    return isinstance(item, int) and item.bit_length() > MAX_INT_BITS


def _sub_spec(info: SettingInfo) -> Spec[Any]:
    return info.spec if isinstance(info.spec, Spec) else spec_of(info.type)


def build(what: type[T] | Spec[T], sec: Section, base: Any = None, *, finish: bool = True) -> T:
    """The section ``sec`` as an instance of the declared class; unknown keys and bad values are
    ConfigErrors naming the key path. ``base``: an instance giving the defaults (nested sections'
    defaults are its attributes); ``finish=False`` leaves the unknown-key check to the caller."""
    spec = spec_of(what)
    base = spec.base if base is None else base
    values: dict[str, Any] = {}
    for info in spec.keys:
        name = info.name
        default = getattr(base, name) if base is not None else info.default
        if info.kind == "section" and info.parse is None:
            sub = _sub_spec(info)
            inner = sec if info.inline else sec.section(name)
            values[name] = build(sub, inner, default, finish=not info.inline)
        elif not sec.has(name) and info.parse is None and default is not dataclasses.MISSING:
            sec.raw(name, None)  # mark as known
            values[name] = default
        else:
            values[name] = read_key(sec, info, default)
    if finish:
        sec.finish()
    try:
        out: T = dataclasses.replace(base, **values) if spec.base is not None else spec.cls(**values)
    except SettingError as exc:
        raise ConfigError(sec.key_path(exc.field), f"expected {exc.expected}, got {show(exc.got)}") from None
    except (ValueError, TypeError, DriverError) as exc:
        raise ConfigError(sec.path, str(exc)) from None
    return out


def build_settings(cls: type[T], sec: Section) -> T:
    """A driver's (or any declared) settings from ``sec`` (the name the callers have used)."""
    return build(cls, sec)


def section_from_dict(what: type[T] | Spec[T], data: Mapping[str, Any] | None, path: str = "") -> T:
    """A section (or a driver's settings) from a plain dict, e.g. a recording's JSON, checked exactly
    like the configuration file; ConfigError names ``path`` + the key. ``what``: the settings class
    (``registry.settings_type(kind, backend)``, ``LoopConfig``, ...) or a ``declare`` spec."""
    return build(what, Section(data, path))


def section_to_dict(obj: Any, what: type | Spec[Any] | None = None) -> dict[str, Any]:
    """The plain mapping ``build`` reads back into ``obj`` (enums by value, nested sections nested)."""
    spec = spec_of(type(obj) if what is None else what)
    out: dict[str, Any] = {}
    for info in spec.keys:
        value = getattr(obj, info.name)
        if info.kind == "section" and info.parse is None:
            sub = section_to_dict(value, _sub_spec(info))
            if info.inline:
                out.update(sub)
            else:
                out[info.name] = sub
        elif info.kind == "enum":
            out[info.name] = value.value
        else:
            out[info.name] = value
    return out


def live_keys(what: type | Spec[Any]) -> dict[str, tuple[str, SettingInfo]]:
    """Keys an operator may change while the loop runs: name -> (its subsection, its declaration)."""
    out: dict[str, tuple[str, SettingInfo]] = {}
    for info in spec_of(what).keys:
        if info.kind != "section":
            continue
        for sub in _sub_spec(info).keys:
            if sub.live:
                if sub.name in out:
                    raise TypeError(f"live key {sub.name} declared in {out[sub.name][0]} and {info.name}")
                out[sub.name] = (info.name, sub)
    return out
