"""wmr.runtime.config.sections: one declaration per section, read from YAML, a plain dict or a live change."""

from __future__ import annotations

from pathlib import Path

import pytest
from wmr.control.params import PAPER_ROBOT
from wmr.drivers import registry
from wmr.runtime.config.controller import ASMC, ROBOT, ControllerConfig
from wmr.runtime.config.runtime_config import LoopConfig, SystemdConfig, load_config
from wmr.runtime.config.sections import live_keys, section_from_dict, section_to_dict
from wmr.runtime.config.tools import ConfigError
from wmr.runtime.loop.live_changes import GAIN_KEYS
from wmr.runtime.telemetry.config import TelemetryConfig

ROOT_CONFIGS = Path(__file__).resolve().parents[3] / "configs"


@pytest.mark.parametrize("cls", [LoopConfig, SystemdConfig, ControllerConfig])
def test_an_empty_section_is_the_declared_defaults(cls: type) -> None:
    assert section_from_dict(cls, {}, "x") == cls()


def test_section_from_dict_checks_like_the_config_file() -> None:
    loop = section_from_dict(LoopConfig, {"rate_hz": 250, "realtime": {"cpu_affinity": [1]}}, "loop")
    assert loop.rate_hz == 250.0 and isinstance(loop.rate_hz, float) and loop.realtime.cpu_affinity == (1,)
    with pytest.raises(ConfigError, match=r"^loop\.rate_hz: expected >= 10 Hz, got 5$"):
        section_from_dict(LoopConfig, {"rate_hz": 5}, "loop")
    with pytest.raises(ConfigError, match=r"^loop\.realtime\.cpu_affinity\[0\]: expected a CPU number >= 0"):
        section_from_dict(LoopConfig, {"realtime": {"cpu_affinity": [-1]}}, "loop")
    with pytest.raises(ConfigError, match=r"^loop\.rate: unknown key; did you mean rate_hz\?"):
        section_from_dict(LoopConfig, {"rate": 5}, "loop")


def test_section_from_dict_builds_a_drivers_settings() -> None:
    cls = registry.settings_type("position", "stargazer")
    s = section_from_dict(cls, {"retries": 3}, "drivers.position.settings")
    assert s == cls(retries=3)
    with pytest.raises(ConfigError, match=r"^drivers\.position\.settings\.retries: expected <= 50, got 51$"):
        section_from_dict(cls, {"retries": 51}, "drivers.position.settings")


def test_declared_plain_classes_take_their_defaults_from_the_base() -> None:
    robot = section_from_dict(ROBOT, {"mass_kg": 80}, "robot")
    assert robot.mass_kg == 80.0 and robot.wheel_radius_m == PAPER_ROBOT.wheel_radius_m
    assert section_from_dict(ASMC, {}, "controller.asmc") == ControllerConfig().asmc


def test_section_to_dict_round_trips() -> None:
    cfg = section_from_dict(
        ControllerConfig, {"kind": "slip-asmc", "asmc": {"switching": "sign"}, "slip": {"skid_filter_s": 0.3}}
    )
    tree = section_to_dict(cfg)
    assert tree["asmc"]["switching"] == "sign" and tree["slip"]["skid_filter_s"] == 0.3  # inline keys
    assert section_from_dict(ControllerConfig, tree) == cfg
    tls = TelemetryConfig().tls
    assert section_from_dict(type(tls), section_to_dict(tls), "telemetry.tls") == tls


def test_live_keys_are_the_gains_keys() -> None:
    live = live_keys(ControllerConfig)
    assert tuple(sorted(live)) == GAIN_KEYS
    assert live["k1"][0] == "kinematic" and live["switching"][1].kind == "enum"
    assert "leakage_per_s" not in live and "kind" not in live


def test_sim_can_on_socketcan_needs_a_channel(tmp_path: Path) -> None:
    src = (ROOT_CONFIGS / "sim-vcan.yaml").read_text(encoding="utf-8")
    assert load_config(ROOT_CONFIGS / "sim-vcan.yaml").sim.can_channel == "vcan0"  # type: ignore[union-attr]
    bad = tmp_path / "no-channel.yaml"
    bad.write_text(src.replace("  can_channel: vcan0", "  can_channel: ''"), encoding="utf-8")
    with pytest.raises(
        ConfigError, match=r"^sim\.can_channel: expected a channel of socketcan \(e\.g\. vcan0\)"
    ):
        load_config(bad)
