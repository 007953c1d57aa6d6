"""The ``trajectory`` and ``slip`` sections (scenarios and the runtime config): kind + parameters,
or ``kind: csv`` with a file relative to the configuration file (at most ``MAX_CSV_BYTES`` and
``wmr.control.trajectories.MAX_CSV_ROWS`` rows: a device or a huge file is refused, not read to the end)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TypeVar

from wmr.control.slip import make_slip, parse_slip_csv
from wmr.control.trajectories import make_trajectory, parse_trajectory_csv
from wmr.control.types import SlipProfile, Trajectory
from wmr.runtime.config.tools import ConfigError, Section, decode_utf8, read_bounded

P = TypeVar("P")

MAX_CSV_BYTES = 8 << 20  # 8 MiB: 100 000 rows of four numbers fit; /dev/urandom does not


def _parse_profile(
    sec: Section,
    base_dir: Path,
    kind: str,
    make: Callable[[str, Mapping[str, float]], P],
    parse_csv: Callable[..., P],
) -> P:
    if kind == "csv":
        file = base_dir / sec.get_str("file")
        sec.finish()
        text = decode_utf8(read_bounded(file, MAX_CSV_BYTES, "CSV file", sec.key_path("file")), str(file))
        try:
            profile: P = parse_csv(text, name=file.stem)
            return profile
        except ValueError as exc:
            raise ConfigError(f"{file}", str(exc)) from None
    params = {key: sec.get_float(key) for key in sec.keys() if key != "kind"}  # noqa: SIM118 (not a dict)
    sec.finish()
    try:
        return make(kind, params)
    except ValueError as exc:
        raise ConfigError(sec.path, str(exc)) from None


def parse_trajectory(sec: Section, base_dir: Path) -> Trajectory:
    return _parse_profile(sec, base_dir, sec.get_str("kind"), make_trajectory, parse_trajectory_csv)


def parse_slip(sec: Section, base_dir: Path) -> SlipProfile:
    return _parse_profile(sec, base_dir, sec.get_str("kind", "none"), make_slip, parse_slip_csv)
