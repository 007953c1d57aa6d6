"""Reading YAML into typed values with errors that name the key path and what was expected.

Every config object of the runtime is built from a ``Section``: a view of one YAML mapping that knows
its key path, converts and range-checks each value it is asked for, and, on ``finish()``, rejects any
key nobody asked for (unknown keys are errors: a typo must not silently fall back to a default).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Final

import yaml


class ConfigError(Exception):
    """A configuration problem: ``path`` is the dotted key path (or file:line), ``message`` what was expected."""

    exit_code: Final = 2

    def __init__(self, path: str, message: str) -> None:
        super().__init__(f"{path}: {message}" if path else message)
        self.path = path
        self.message = message


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Final = _Required()


def load_yaml_file(path: Path) -> Any:
    """Parse a YAML file; syntax errors become ConfigError with file:line:column."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(str(path), "file not found") from None
    except OSError as exc:
        raise ConfigError(str(path), f"cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(str(path), f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    return load_yaml_text(text, str(path))


def load_yaml_text(text: str, origin: str) -> Any:
    try:
        return yaml.safe_load(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f"{origin}:{mark.line + 1}:{mark.column + 1}" if mark is not None else origin
        raise ConfigError(where, f"YAML syntax error: {exc.problem}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(origin, f"YAML error: {exc}") from None


def _type_name(value: object) -> str:
    if value is None:
        return "nothing (null)"
    name = type(value).__name__
    article = "an" if name[:1] in "aeiou" else "a"
    return {
        dict: "a mapping",
        list: "a list",
        str: "a string",
        bool: "a boolean",
        int: "an integer",
        float: "a number",
    }.get(type(value), f"{article} {name}")


class Section:
    """One mapping of the YAML tree, read key by key."""

    def __init__(self, data: object, path: str = "") -> None:
        if data is None:
            data = {}
        if not isinstance(data, Mapping):
            raise ConfigError(path or "<top>", f"expected a mapping of keys, got {_type_name(data)}")
        for key in data:
            if not isinstance(key, str):
                raise ConfigError(path or "<top>", f"keys must be strings, got {key!r}")
        self._data: Mapping[str, Any] = data
        self.path = path
        self._read: set[str] = set()

    def key_path(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def has(self, key: str) -> bool:
        return key in self._data

    def keys(self) -> list[str]:
        return list(self._data)

    def raw(self, key: str, default: Any = REQUIRED) -> Any:
        self._read.add(key)
        if key not in self._data or (self._data[key] is None and default is not REQUIRED):
            if default is REQUIRED:
                raise ConfigError(self.key_path(key), "is required")
            return default
        return self._data[key]

    def get_float(
        self,
        key: str,
        default: float | _Required = REQUIRED,
        *,
        min: float | None = None,
        max: float | None = None,
        gt: float | None = None,
        lt: float | None = None,
        unit: str = "",
    ) -> float:
        value = self.raw(key, default)
        path = self.key_path(key)
        if isinstance(value, bool) or not isinstance(value, int | float):
            what = f"a number in {unit}" if unit else "a number"
            raise ConfigError(path, f"expected {what}, got {_type_name(value)} {value!r}")
        out = float(value)
        if not math.isfinite(out):
            raise ConfigError(path, f"expected a finite number, got {value!r}")
        _check_range(path, out, min, max, gt, lt, unit)
        return out

    def get_int(
        self,
        key: str,
        default: int | _Required = REQUIRED,
        *,
        min: int | None = None,
        max: int | None = None,
    ) -> int:
        value = self.raw(key, default)
        path = self.key_path(key)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(path, f"expected a whole number, got {_type_name(value)} {value!r}")
        _check_range(path, float(value), min, max, None, None, "")
        return value

    def get_bool(self, key: str, default: bool | _Required = REQUIRED) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise ConfigError(
                self.key_path(key), f"expected true or false, got {_type_name(value)} {value!r}"
            )
        return value

    def get_str(
        self, key: str, default: str | _Required = REQUIRED, *, choices: Iterable[str] | None = None
    ) -> str:
        value = self.raw(key, default)
        path = self.key_path(key)
        if not isinstance(value, str):
            raise ConfigError(path, f"expected a string, got {_type_name(value)} {value!r}")
        if choices is not None:
            allowed = list(choices)
            if value not in allowed:
                raise ConfigError(path, f"expected one of {', '.join(allowed)}; got {value!r}")
        return value

    def get_floats(
        self, key: str, default: tuple[float, ...] | _Required = REQUIRED, *, length: int, unit: str = ""
    ) -> tuple[float, ...]:
        value = self.raw(key, default)
        path = self.key_path(key)
        if isinstance(value, tuple):
            value = list(value)
        if not isinstance(value, list) or len(value) != length:
            raise ConfigError(
                path,
                f"expected a list of {length} numbers{f' in {unit}' if unit else ''}, "
                f"got {_type_name(value)} {value!r}",
            )
        out = []
        for i, item in enumerate(value):
            if isinstance(item, bool) or not isinstance(item, int | float) or not math.isfinite(float(item)):
                raise ConfigError(f"{path}[{i}]", f"expected a finite number, got {item!r}")
            out.append(float(item))
        return tuple(out)

    def section(self, key: str) -> Section:
        """A sub-mapping (empty when the key is absent)."""
        return Section(self.raw(key, {}), self.key_path(key))

    def get_list(self, key: str) -> list[Any]:
        value = self.raw(key, [])
        if not isinstance(value, list):
            raise ConfigError(self.key_path(key), f"expected a list, got {_type_name(value)}")
        return value

    def expect(self, allowed: Iterable[str]) -> None:
        """Reject unknown keys up front (a typo is reported before the errors it would cause)."""
        known = list(allowed)
        for key in self._data:
            if key not in known:
                raise ConfigError(
                    self.key_path(key), f"unknown key; allowed here: {', '.join(sorted(known))}"
                )

    def finish(self) -> None:
        """Reject keys that were never read."""
        unknown = [k for k in self._data if k not in self._read]
        if unknown:
            allowed = sorted(self._read)
            hint = f"; allowed here: {', '.join(allowed)}" if allowed else ""
            raise ConfigError(self.key_path(unknown[0]), f"unknown key{hint}")


def _check_range(
    path: str, value: float, lo: float | None, hi: float | None, gt: float | None, lt: float | None, unit: str
) -> None:
    u = f" {unit}" if unit else ""
    if lo is not None and value < lo:
        raise ConfigError(path, f"expected >= {lo:g}{u}, got {value:g}")
    if hi is not None and value > hi:
        raise ConfigError(path, f"expected <= {hi:g}{u}, got {value:g}")
    if gt is not None and value <= gt:
        raise ConfigError(path, f"expected > {gt:g}{u}, got {value:g}")
    if lt is not None and value >= lt:
        raise ConfigError(path, f"expected < {lt:g}{u}, got {value:g}")
