"""The runtime configuration of a replay: the recorded one (or another, for ``--config``) with the
recorded drivers and their settings, no simulated world, no telemetry, no real-time scheduling.

The drivers always come from the recording: the inputs were made by them, whatever the other
configuration says.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from wmr.runtime.config.runtime_config import DriverConfig, RuntimeConfig
from wmr.runtime.record.recording import Recording


class ReplayConfigError(Exception):
    """The configuration to replay with cannot be built (exit 2)."""


def settings_from_json(kind: str, backend: str, settings: dict[str, Any]) -> Any:
    """A recorded driver's settings, checked exactly as the configuration file's (one declaration)."""
    from wmr.drivers import registry
    from wmr.runtime.config.sections import section_from_dict

    try:
        return section_from_dict(registry.settings_type(kind, backend), settings, f"drivers.{kind}.settings")
    except Exception as exc:
        raise ReplayConfigError(
            f"recorded settings of drivers.{kind} ({backend}) do not load: {exc}"
        ) from None


# Settings that only pace writes to a device (nothing is sent anywhere in a replay): zero them.
PACING_SETTINGS = {("position", "stargazer"): ("byte_pause_s",), ("imu", "witmotion"): ("config_gap_s",)}


def replay_drivers(rec: Recording) -> dict[str, DriverConfig]:
    """The recorded drivers. A recording at the driver interface keeps its fakes' settings (as a
    description: the replay serves the recorded calls, runtime/record/replay_drivers.py)."""
    from wmr.runtime.record.driver_calls import DRIVER_INTERFACE, recording_kind

    out: dict[str, DriverConfig] = {}
    drivers = rec.config.get("drivers")
    if not isinstance(drivers, dict):
        raise ReplayConfigError("the recording has no driver settings")
    interface = recording_kind(rec.config) == DRIVER_INTERFACE
    for kind, d in drivers.items():
        backend = str(d.get("backend", ""))
        if backend == "fake" and not interface:
            raise ReplayConfigError(
                f"drivers.{kind} is a fake backend in a recording of the buses and ports (recording_kind "
                "transport): nothing was recorded for it (fakes read the simulated plant); a run on fakes "
                "is recorded at the driver interface (recording_kind driver_interface)"
            )
        settings = settings_from_json(kind, backend, dict(d.get("settings", {})))
        pacing = PACING_SETTINGS.get((kind, backend), ())
        if pacing:
            settings = dataclasses.replace(settings, **{name: 0.0 for name in pacing})
        out[kind] = DriverConfig(kind, backend, settings, int(d.get("seed", 0)))
    return out


def replay_config(rec: Recording, other: Path | None = None) -> RuntimeConfig:
    """The runtime configuration of the replay: the recorded one (or ``other``), the recorded drivers,
    no simulated world, no real-time scheduling settings."""
    import yaml
    from wmr.runtime.config.runtime_config import load_config, parse_config
    from wmr.runtime.config.tools import ConfigError
    from wmr.runtime.loop.realtime import RealtimeConfig
    from wmr.runtime.record.replay_drivers import check_recording_kind

    check_recording_kind(rec)  # what /config says was recorded is what the file holds
    recorded_rate = float(rec.config.get("rate_hz", 0.0))
    try:
        if other is not None:
            cfg = load_config(other)
        else:
            text = rec.config.get("yaml", "")
            source = Path(str(rec.config.get("source", "recorded.yaml")))
            if not text:
                raise ReplayConfigError("the recording has no configuration text")
            data = yaml.safe_load(text)
            if isinstance(data, dict):
                data.pop("telemetry", None)  # certificates, listen ports: nothing of it reaches the outputs
            cfg = parse_config(data, source)
    except ConfigError as exc:
        where = str(other) if other is not None else "the recorded configuration"
        hint = "" if other is not None else " (files it names are looked up where they were on the robot)"
        raise ReplayConfigError(f"{where}: {exc}{hint}") from None
    except yaml.YAMLError as exc:
        raise ReplayConfigError(f"the recorded configuration is not valid YAML: {exc}") from None
    if cfg.loop.rate_hz != recorded_rate:
        raise ReplayConfigError(
            f"loop.rate_hz is {cfg.loop.rate_hz:g} Hz, the recording's ticks are at {recorded_rate:g} Hz: "
            "a replay runs at the recorded ticks"
        )
    rt = cfg.loop.realtime
    quiet_rt = RealtimeConfig(gc_freeze=rt.gc_freeze, gc_collect_interval_s=rt.gc_collect_interval_s)
    from wmr.runtime.telemetry.config import TelemetryConfig

    return dataclasses.replace(
        cfg,
        drivers=replay_drivers(rec),
        sim=None,
        loop=dataclasses.replace(cfg.loop, realtime=quiet_rt),
        telemetry=TelemetryConfig(),  # off: a replay publishes nothing; recorded commands are replayed
    )
