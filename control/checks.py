"""Field checks of the frozen parameter dataclasses: one loop, the rule and the message as arguments."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import fields
from typing import Any


def finite_nonnegative(value: Any) -> bool:
    """A finite number >= 0 (an int or a float)."""
    return isinstance(value, float | int) and math.isfinite(value) and value >= 0.0


def check_fields(
    obj: Any, ok: Callable[[Any], bool], rule: str, what: str = "", names: Iterable[str] | None = None
) -> None:
    """ValueError ``{what}{name} must be {rule}, got {value!r}`` for the first field of the dataclass
    ``obj`` (or of ``names``, in that order) whose value fails ``ok``."""
    for name in names if names is not None else [f.name for f in fields(obj)]:
        value = getattr(obj, name)
        if not ok(value):
            raise ValueError(f"{what}{name} must be {rule}, got {value!r}")


def check_finite_init_fields(obj: Any) -> None:
    """Reject NaN/inf in any numeric init field of a dataclass (they would poison the controller silently)."""
    for f in fields(obj):
        value = getattr(obj, f.name) if f.init else None
        if isinstance(value, float | int) and not math.isfinite(value):
            raise ValueError(f"{f.name} must be finite, got {value!r}")
