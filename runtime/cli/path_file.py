"""``wmr cmd ROBOT path FILE``: a path file as the JSON message of ``cmd/path`` (docs/telemetry.md).

CSV (``x,y`` or ``x,y,v`` a line; a header line and ``#`` comments allowed), YAML or JSON (a list of
points, or a mapping with ``points`` / ``poses`` and optional ``speeds`` and ``path_id``). The path id
defaults to the file's name without its suffix. The robot checks the rest (its limits, NaN, the start).
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from wmr.runtime.boundedio import InputFileError, MiB, read_text

MAX_PATH_FILE_BYTES = 16 * MiB


class PathFileError(ValueError):
    """The file cannot be read as a path (the message names the file and the line)."""


def path_message(path: Path) -> str:
    """The cmd/path payload for the path in ``path`` (PathFileError: why not)."""
    try:
        text = read_text(path, MAX_PATH_FILE_BYTES, "path file")
    except InputFileError as exc:
        raise PathFileError(str(exc)) from None
    suffix = path.suffix.lower()
    if suffix == ".csv":
        body: dict[str, Any] = _csv(text, path)
    else:
        body = _structured(text, path, suffix)
    body.setdefault("path_id", path.stem[:64])
    body.setdefault("frame", "map")
    return json.dumps(body, separators=(",", ":"), allow_nan=False)


def _csv(text: str, where: Path) -> dict[str, Any]:
    points: list[list[float]] = []
    speeds: list[float] = []
    for lineno, row in enumerate(csv.reader(io.StringIO(text)), start=1):
        cells = [c.strip() for c in row]
        if not cells or not cells[0] or cells[0].startswith("#"):
            continue
        try:
            values = [float(c) for c in cells]
        except ValueError:
            if not points and lineno == 1:
                continue  # a header line
            raise PathFileError(
                f"{where}:{lineno}: expected x,y or x,y,v numbers, got {','.join(cells)[:60]}"
            ) from None
        if (
            len(values) not in (2, 3)
            or (speeds and len(values) != 3)
            or (points and not speeds and len(values) == 3)
        ):
            raise PathFileError(f"{where}:{lineno}: expected x,y or x,y,v on every line alike")
        points.append(values[:2])
        if len(values) == 3:
            speeds.append(values[2])
    body: dict[str, Any] = {"points": points}
    if speeds:
        body["speeds"] = speeds
    return body


def _structured(text: str, where: Path, suffix: str) -> dict[str, Any]:
    try:
        if suffix == ".json":
            data = json.loads(text)
        else:
            import yaml

            data = yaml.safe_load(text)
    except (ValueError, RecursionError) as exc:
        raise PathFileError(
            f"{where}: not valid {'JSON' if suffix == '.json' else 'YAML'}: {str(exc)[:120]}"
        ) from None
    except Exception as exc:  # yaml.YAMLError
        raise PathFileError(f"{where}: not valid YAML: {str(exc)[:120]}") from None
    if isinstance(data, list):
        return {"points": data}
    if isinstance(data, dict):
        return dict(data)
    raise PathFileError(f"{where}: expected a list of points or a mapping with points")
