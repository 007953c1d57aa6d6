"""Timed points (a t column and value columns) as CsvTrajectory and CsvSlip take and parse them."""

from __future__ import annotations

import math
from collections.abc import Sequence

#: Timed points closer than this (s) are refused: a vanishing step is an infinite slope.
MIN_STEP_S = 1e-6
#: Rows a CSV profile may have (a 100 Hz recording of over 16 minutes); more is refused, not read.
MAX_CSV_ROWS = 100_000
_CLIP_CHARS = 60


def check_timed_columns(labels: Sequence[str], cols: Sequence[Sequence[float]]) -> None:
    """Every value finite and the first column, t, increasing by at least MIN_STEP_S (ValueError)."""
    for label, col in zip(labels, cols, strict=True):
        for i, v in enumerate(col):
            if not math.isfinite(v):
                raise ValueError(f"{label}[{i}] must be finite, got {v!r}")
    ts = cols[0]
    for i in range(1, len(ts)):
        if not ts[i] - ts[i - 1] >= MIN_STEP_S:
            raise ValueError(
                f"t must increase by at least {MIN_STEP_S:g} s, got t[{i}]={ts[i]!r} after {ts[i - 1]!r}"
            )


def _clip(line: str) -> str:
    """A bad line as echoed in an error: cut, so that a binary or huge line stays one short line."""
    return repr(line) if len(line) <= _CLIP_CHARS else repr(line[:_CLIP_CHARS]) + "..."


def parse_timed_csv(
    text: str, header: Sequence[str], max_rows: int, min_rows: int, *, say_strictly: bool = False
) -> list[tuple[float, ...]]:
    """The columns of CSV text with the columns ``header`` (t first; the header line optional; blank
    and '#' lines skipped), at least ``min_rows`` rows of them.

    Raises ValueError naming the 1-based line of a bad row, a non-finite value, a t that does not
    increase by MIN_STEP_S (``say_strictly``: one that does not increase at all is "not strictly
    increasing"), or the row past ``max_rows`` (a bad line is echoed cut).
    """
    names = list(header)
    spelled = ",".join(names)
    rows: list[list[float]] = []
    seen_row = False
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        cells = [c.strip() for c in line.split(",")]
        if not seen_row and [c.lower() for c in cells] == names:
            seen_row = True
            continue
        seen_row = True
        if len(cells) != len(names):
            raise ValueError(
                f"line {lineno}: expected {len(names)} columns {spelled}, got {len(cells)}: {_clip(line)}"
            )
        try:
            row = [float(c) for c in cells]
        except ValueError:
            raise ValueError(f"line {lineno}: expected numbers {spelled}, got {_clip(line)}") from None
        if not all(math.isfinite(v) for v in row):
            raise ValueError(f"line {lineno}: values must be finite, got {_clip(line)}")
        if rows:
            t, prev = row[0], rows[-1][0]
            if say_strictly and not t > prev:
                raise ValueError(f"line {lineno}: t must be strictly increasing, got {t!r} after {prev!r}")
            if not t - prev >= MIN_STEP_S:
                raise ValueError(
                    f"line {lineno}: t must increase by at least {MIN_STEP_S:g} s, got {t!r} after {prev!r}"
                )
        if len(rows) >= max_rows:
            raise ValueError(f"line {lineno}: more than the limit of {max_rows} rows")
        rows.append(row)
    if len(rows) < min_rows:
        raise ValueError(f"need at least {min_rows} points, got {len(rows)}")
    return list(zip(*rows, strict=True))
