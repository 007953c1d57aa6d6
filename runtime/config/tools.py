"""Reading YAML into typed values with errors that name the key path and what was expected.

Every config object of the runtime is built from a ``Section``: a view of one YAML mapping that knows
its key path, converts and range-checks each value it is asked for, and, on ``finish()``, rejects any
key nobody asked for (unknown keys are errors: a typo must not silently fall back to a default).

Hostile or broken files end in a one-line ConfigError in bounded time and memory: the text is read
up to ``MAX_YAML_BYTES``; the loader refuses duplicate keys, nesting deeper than ``MAX_DEPTH``, more
than ``MAX_NODES`` values (aliases counted as often as they are used: no "billion laughs"),
recursive aliases and integers beyond 64 bits; every echoed value is cut to ``SHOW_CHARS``.
"""

from __future__ import annotations

import difflib
import math
import reprlib
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, Final, TypeVar

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

T = TypeVar("T")

MAX_YAML_BYTES: Final = 1 << 20  # 1 MiB: a config is a few KiB; anything larger is a mistake
MAX_DEPTH: Final = 64  # nesting of mappings and lists (the shipped files use 5)
MAX_NODES: Final = 20_000  # values after alias expansion (the shipped files use < 500)
MAX_INT_BITS: Final = 63  # |int| < 2**63: no setting needs more, and float() of it cannot overflow
SHOW_CHARS: Final = 60  # an echoed value is cut to this
_MAX_PATH_CHARS: Final = 100
_MAX_TEXT_CHARS: Final = 250  # path + message: the CLI's one line stays under 300 characters


def _one_line(text: str, limit: int) -> str:
    """Control characters out, cut to ``limit`` (an error is one short line, whatever the input)."""
    if len(text) > 4 * limit:
        text = text[: 4 * limit]  # cheap first cut: never scan a megabyte key
    clean = "".join(c if c.isprintable() else " " if c in "\t\n\r" else "?" for c in text)
    return clean if len(clean) <= limit else clean[: limit - 3] + "..."


class ConfigError(Exception):
    """A configuration problem: ``path`` is the dotted key path (or file:line), ``message`` what was expected.

    Both are cleaned to one line and cut, so that no input can make the error long.
    """

    exit_code: Final = 2

    def __init__(self, path: str, message: str) -> None:
        path = _one_line(path, _MAX_PATH_CHARS)
        message = _one_line(message, _MAX_TEXT_CHARS - len(path) - 2)
        super().__init__(f"{path}: {message}" if path else message)
        self.path = path
        self.message = message


class _ShortRepr(reprlib.Repr):
    def __init__(self) -> None:
        super().__init__()
        self.maxlevel = 3
        self.maxstring = SHOW_CHARS
        self.maxother = SHOW_CHARS
        self.maxlong = 24

    def repr_int(self, x: int, level: int) -> str:
        # repr() of a huge int is slow and, past sys.get_int_max_str_digits(), raises ValueError.
        if x.bit_length() > 128:
            return f"<an integer of about {int(x.bit_length() * math.log10(2)) + 1} digits>"
        return super().repr_int(x, level)


_short_repr = _ShortRepr()


def show(value: object) -> str:
    """repr() of a value for an error message, never longer than SHOW_CHARS characters."""
    try:
        text = _short_repr.repr(value)
    except Exception:  # a value from YAML cannot get here, but an error message must not raise
        text = f"<{type(value).__name__}>"
    return _one_line(text, SHOW_CHARS)


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Final = _Required()


def read_bounded(path: Path, max_bytes: int, what: str = "file", key: str = "") -> bytes:
    """The bytes of ``path``, refused when longer than ``max_bytes`` (a device or a huge file is
    never read to the end). Errors name ``key`` (the key that gave the file name) or the file."""
    where, pre = (key, f"{path}: ") if key else (str(path), "")
    try:
        with path.open("rb") as f:
            data = f.read(max_bytes + 1)
    except FileNotFoundError:
        raise ConfigError(where, f"cannot read {pre}file not found" if key else "file not found") from None
    except OSError as exc:
        raise ConfigError(where, f"cannot read {pre}{exc.strerror or exc}") from None
    if len(data) > max_bytes:
        raise ConfigError(where, f"{pre}{what} larger than the limit of {max_bytes} bytes")
    return data


def decode_utf8(data: bytes, origin: str) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(origin, f"not UTF-8 text ({exc.reason} at byte offset {exc.start})") from None


def load_checked(path: Path, parse: Callable[[Any, Path], T]) -> T:
    """Read and parse a configuration or scenario file; an exception a check missed (a hostile value)
    still becomes a one-line ConfigError (exit 2), never a traceback."""
    try:
        return parse(load_yaml_file(path), path)
    except ConfigError:
        raise
    except Exception as exc:
        raise ConfigError(
            str(path), f"internal error reading it ({type(exc).__name__}: {show(str(exc))})"
        ) from exc


def load_yaml_file(path: Path) -> Any:
    """Parse a YAML file; syntax errors become ConfigError with file:line:column."""
    text = decode_utf8(read_bounded(path, MAX_YAML_BYTES, "YAML file"), str(path))
    return load_yaml_text(text, str(path))


def _where(origin: str, mark: Any) -> str:
    return f"{origin}:{mark.line + 1}:{mark.column + 1}" if mark is not None else origin


class _BoundedLoader(yaml.SafeLoader):
    """yaml.SafeLoader with bounds: depth, expanded node count, no recursive aliases, 64-bit ints."""

    def __init__(self, text: str, origin: str) -> None:
        super().__init__(text)
        self.origin = origin
        self._depth = 0
        self._total = 0  # nodes composed so far, an alias counting as the whole subtree it names
        self._sizes: dict[int, int] = {}  # id(node) -> its expanded subtree size, once composed

    def _count(self, n: int, mark: Any) -> None:
        self._total += n
        if self._total > MAX_NODES:
            raise ConfigError(
                _where(self.origin, mark),
                f"more than {MAX_NODES} values (aliases counted each time they are used)",
            )

    def compose_node(self, parent: Node | None, index: Any) -> Node | None:
        event = self.peek_event()  # type: ignore[no-untyped-call]
        if isinstance(event, yaml.AliasEvent):
            node = super().compose_node(parent, index)
            size = self._sizes.get(id(node))
            if size is None:  # the anchored node is still being composed: a cycle
                raise ConfigError(
                    _where(self.origin, event.start_mark), f"recursive alias *{show(event.anchor)[1:-1]}"
                )
            self._count(size, event.start_mark)
            return node
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise ConfigError(_where(self.origin, event.start_mark), f"nested deeper than {MAX_DEPTH} levels")
        self._count(1, event.start_mark)
        before = self._total
        node = super().compose_node(parent, index)
        self._depth -= 1
        self._sizes[id(node)] = self._total - before + 1
        return node

    def construct_object(self, node: Node, deep: bool = False) -> Any:
        if not isinstance(node, ScalarNode):
            return super().construct_object(node, deep)
        try:
            return super().construct_object(node, deep)
        except (ValueError, OverflowError) as exc:  # e.g. a timestamp 2024-13-45, a float "._"
            raise yaml.constructor.ConstructorError(
                None,
                None,
                f"cannot read {show(node.value)} as {node.tag.rsplit(':', 1)[-1]} ({exc})",
                node.start_mark,
            ) from None

    def construct_bounded_int(self, node: ScalarNode) -> int:
        digits = str(node.value).replace("_", "").lstrip("+-")
        value: int = 0 if len(digits) > 40 else super().construct_yaml_int(node)
        if len(digits) > 40 or value.bit_length() > MAX_INT_BITS:
            raise ConfigError(
                _where(self.origin, node.start_mark),
                f"integer of {len(digits)} digits out of range (|n| < 2**{MAX_INT_BITS})",
            )
        return value


_BoundedLoader.add_constructor("tag:yaml.org,2002:int", _BoundedLoader.construct_bounded_int)


def _check_duplicate_keys(root: Node, origin: str) -> None:
    """A key twice in one mapping is an error (PyYAML keeps the last silently, which resets the
    rest of a section to its defaults when a block is pasted twice)."""
    visited: set[int] = set()
    stack: list[tuple[Node, str]] = [(root, "")]
    while stack:
        node, path = stack.pop()
        if id(node) in visited:  # an alias: checked where it was anchored
            continue
        visited.add(id(node))
        if isinstance(node, MappingNode):
            first: dict[tuple[str, str], int] = {}
            for key, value in node.value:
                name = str(key.value) if isinstance(key, ScalarNode) else "?"
                key_path = f"{path}.{name}" if path else name
                if isinstance(key, ScalarNode):
                    line = key.start_mark.line + 1
                    ident = (key.tag, str(key.value))
                    if ident in first:
                        raise ConfigError(
                            key_path, f"duplicate key at {origin}:{line} (first at line {first[ident]})"
                        )
                    first[ident] = line
                stack.append((value, key_path))
        elif isinstance(node, SequenceNode):
            stack.extend((item, f"{path}[{i}]") for i, item in enumerate(node.value))


def load_yaml_text(text: str, origin: str) -> Any:
    """Parse YAML text with the bounds of this module; every failure is a one-line ConfigError."""
    if len(text) > MAX_YAML_BYTES:
        raise ConfigError(origin, f"YAML text larger than the limit of {MAX_YAML_BYTES} characters")
    loader: _BoundedLoader | None = None
    try:
        loader = _BoundedLoader(text, origin)  # the reader checks the characters here already
        node = loader.get_single_node()
        if node is None:
            return None
        _check_duplicate_keys(node, origin)
        return loader.construct_document(node)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        kind = "YAML error" if isinstance(exc, yaml.constructor.ConstructorError) else "YAML syntax error"
        raise ConfigError(_where(origin, mark), f"{kind}: {exc.problem or exc.context}") from None
    except yaml.reader.ReaderError as exc:
        char = exc.character
        what = f"character #x{char:04x}" if isinstance(char, int) else f"byte {show(char)}"
        raise ConfigError(origin, f"unacceptable {what} at character offset {exc.position}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(origin, f"YAML error: {exc}") from None
    finally:
        if loader is not None:
            loader.dispose()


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
                raise ConfigError(path or "<top>", f"keys must be strings, got {show(key)}")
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
            raise ConfigError(path, f"expected {what}, got {_type_name(value)} {show(value)}")
        try:
            out = float(value)
        except OverflowError:  # an int beyond a float's range (the loader stops most earlier)
            out = math.inf
        if not math.isfinite(out):
            raise ConfigError(path, f"expected a finite number, got {show(value)}")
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
            raise ConfigError(path, f"expected a whole number, got {_type_name(value)} {show(value)}")
        if value.bit_length() > MAX_INT_BITS:
            raise ConfigError(path, f"expected a whole number below 2**{MAX_INT_BITS}, got {show(value)}")
        _check_range(path, float(value), min, max, None, None, "")
        return value

    def get_bool(self, key: str, default: bool | _Required = REQUIRED) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise ConfigError(
                self.key_path(key), f"expected true or false, got {_type_name(value)} {show(value)}"
            )
        return value

    def get_str(
        self, key: str, default: str | _Required = REQUIRED, *, choices: Iterable[str] | None = None
    ) -> str:
        value = self.raw(key, default)
        path = self.key_path(key)
        if not isinstance(value, str):
            raise ConfigError(path, f"expected a string, got {_type_name(value)} {show(value)}")
        if choices is not None:
            allowed = list(choices)
            if value not in allowed:
                raise ConfigError(path, f"expected one of {', '.join(allowed)}; got {show(value)}")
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
                f"got {_type_name(value)} {show(value)}",
            )
        out = []
        for i, item in enumerate(value):
            if isinstance(item, bool) or not isinstance(item, int | float) or not _finite(item):
                raise ConfigError(f"{path}[{i}]", f"expected a finite number, got {show(item)}")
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
                raise ConfigError(self.key_path(key), _unknown_key(key, known))

    def finish(self) -> None:
        """Reject keys that were never read."""
        unknown = [k for k in self._data if k not in self._read]
        if unknown:
            raise ConfigError(self.key_path(unknown[0]), _unknown_key(unknown[0], self._read))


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


def _finite(value: int | float) -> bool:
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


def _unknown_key(key: str, allowed: Iterable[str]) -> str:
    known = sorted(allowed)
    close = difflib.get_close_matches(key[:SHOW_CHARS], known, n=1)
    hint = f"; did you mean {close[0]}?" if close else ""
    return f"unknown key{hint}; allowed here: {', '.join(known)}" if known else "unknown key"
