"""The ``trajectory`` and ``slip`` sections (scenarios and the runtime config): kind + parameters."""

from __future__ import annotations

from pathlib import Path

from control.slip import make_slip, parse_slip_csv
from control.trajectories import make_trajectory, parse_trajectory_csv
from control.types import SlipProfile, Trajectory
from runtime.configtools import ConfigError, Section


def _params(sec: Section, exclude: tuple[str, ...]) -> dict[str, float]:
    out: dict[str, float] = {}
    for key in sec.keys():  # noqa: SIM118 (Section is not a dict)
        if key in exclude:
            continue
        out[key] = sec.get_float(key)
    return out


def parse_trajectory(sec: Section, base_dir: Path) -> Trajectory:
    kind = sec.get_str("kind")
    if kind == "csv":
        file = base_dir / sec.get_str("file")
        sec.finish()
        try:
            return parse_trajectory_csv(file.read_text(encoding="utf-8"), name=file.stem)
        except OSError as exc:
            raise ConfigError(sec.key_path("file"), f"cannot read {file}: {exc.strerror or exc}") from None
        except ValueError as exc:
            raise ConfigError(f"{file}", str(exc)) from None
    params = _params(sec, ("kind",))
    sec.finish()
    try:
        return make_trajectory(kind, params)
    except ValueError as exc:
        raise ConfigError(sec.path, str(exc)) from None


def parse_slip(sec: Section, base_dir: Path) -> SlipProfile:
    kind = sec.get_str("kind", "none")
    if kind == "csv":
        file = base_dir / sec.get_str("file")
        sec.finish()
        try:
            return parse_slip_csv(file.read_text(encoding="utf-8"), name=file.stem)
        except OSError as exc:
            raise ConfigError(sec.key_path("file"), f"cannot read {file}: {exc.strerror or exc}") from None
        except ValueError as exc:
            raise ConfigError(f"{file}", str(exc)) from None
    params = _params(sec, ("kind",))
    sec.finish()
    try:
        return make_slip(kind, params)
    except ValueError as exc:
        raise ConfigError(sec.path, str(exc)) from None
