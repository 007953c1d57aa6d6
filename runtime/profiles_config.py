"""The ``trajectory`` and ``slip`` sections (scenarios and the runtime config): kind + parameters,
or ``kind: csv`` with a file relative to the configuration file."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TypeVar

from control.slip import make_slip, parse_slip_csv
from control.trajectories import make_trajectory, parse_trajectory_csv
from control.types import SlipProfile, Trajectory
from runtime.configtools import ConfigError, Section

P = TypeVar("P")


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
        try:
            profile: P = parse_csv(file.read_text(encoding="utf-8"), name=file.stem)
            return profile
        except OSError as exc:
            raise ConfigError(sec.key_path("file"), f"cannot read {file}: {exc.strerror or exc}") from None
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
