"""The telemetry config section: defaults, key-path errors, and the zenoh config zenoh itself accepts."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from wmr.runtime.config.tools import ConfigError, Section
from wmr.runtime.telemetry.config import (
    TelemetryConfig,
    client_config_dict,
    parse_telemetry,
    zenoh_config,
    zenoh_config_dict,
)


def parse(data: Any, **kwargs: Any) -> TelemetryConfig:
    return parse_telemetry(Section(data, "telemetry"), **kwargs)


def error(data: Any, **kwargs: Any) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        parse(data, **kwargs)
    return info.value


def test_defaults_are_loopback_only_and_off() -> None:
    cfg = parse({})
    assert cfg == TelemetryConfig()
    assert not cfg.enabled
    assert cfg.mode == "peer"
    assert cfg.listen == ("tcp/127.0.0.1:7447",)
    assert cfg.connect == ()
    assert not cfg.multicast_scouting and not cfg.gossip
    assert cfg.rate_hz == 50.0 and cfg.command_timeout_s == 0.5
    assert not cfg.tls.enabled and cfg.tls.require_client_auth
    assert not cfg.access_control.enabled
    assert not cfg.link_loss_stop
    assert cfg.every(500.0) == 10 and cfg.every(1000.0) == 20 and cfg.every(40.0) == 1


@pytest.mark.parametrize(
    ("data", "path", "words"),
    [
        ({"mode": "router"}, "telemetry.mode", "expected one of peer, client"),
        ({"rate_hz": 0}, "telemetry.rate_hz", "expected > 0"),
        ({"listen": "tcp/127.0.0.1:7447"}, "telemetry.listen", "expected a list"),
        ({"listen": ["127.0.0.1:7447"]}, "telemetry.listen[0]", "<protocol>/<address>"),
        ({"listen": ["tls/127.0.0.1:7447"]}, "telemetry.listen[0]", "needs tls.enabled"),
        ({"mode": "client"}, "telemetry.connect", "router endpoint"),
        ({"mode": "client", "connect": ["tcp/10.0.0.1:7447"], "listen": ["tcp/127.0.0.1:1"]}, "telemetry.listen",
         "does not listen"),
        ({"listen": []}, "telemetry.listen", "nothing to listen on"),
        ({"tls": {"enabled": True}}, "telemetry.tls.ca_file", "is required"),
        ({"tls": {"enabled": True, "ca_file": "nope.pem", "cert_file": "a", "key_file": "b"}},
         "telemetry.tls.ca_file", "file not found"),
        ({"access_control": {"enabled": True}}, "telemetry.access_control.enabled", "needs tls.enabled"),
        ({"access_control": {"operators": [""]}}, "telemetry.access_control.operators[0]", "common name"),
        ({"command_timeout_s": 0}, "telemetry.command_timeout_s", "expected > 0"),
        ({"typo": 1}, "telemetry.typo", "unknown key"),
        ({"tls": {"enable": True}}, "telemetry.tls.enable", "unknown key"),
    ],
)  # fmt: skip
def test_errors_name_the_key_path(data: dict[str, Any], path: str, words: str) -> None:
    err = error(data)
    assert err.path == path, str(err)
    assert words in err.message, str(err)


def test_rate_at_most_the_loop_rate() -> None:
    assert parse({"rate_hz": 500}, loop_rate_hz=500.0).rate_hz == 500.0
    err = error({"rate_hz": 600}, loop_rate_hz=500.0)
    assert err.path == "telemetry.rate_hz" and "loop.rate_hz" in err.message


def _certs(d: Path) -> dict[str, str]:
    for name in ("ca.pem", "robot.pem", "robot.key"):
        (d / name).write_text("x")
    return {"ca_file": "ca.pem", "cert_file": "robot.pem", "key_file": "robot.key"}


def test_tls_paths_relative_to_the_config_and_tls_endpoints_only(tmp_path: Path) -> None:
    cfg = parse({"tls": {"enabled": True, **_certs(tmp_path)}}, base_dir=tmp_path)
    assert cfg.tls.ca_file == str(tmp_path / "ca.pem")
    assert cfg.listen == ("tls/127.0.0.1:7447",)  # the default endpoint follows TLS
    err = error(
        {"tls": {"enabled": True, **_certs(tmp_path)}, "listen": ["tcp/0.0.0.0:7447"]}, base_dir=tmp_path
    )
    assert err.path == "telemetry.listen[0]" and "must be tls/" in err.message


def test_zenoh_config_pins_endpoints_and_scouting(tmp_path: Path) -> None:
    cfg = parse({"enabled": True, "listen": ["tcp/127.0.0.1:7500"], "connect": ["tcp/127.0.0.1:7447"]})
    d = zenoh_config_dict(cfg, "r1")
    assert d["mode"] == "peer"
    assert d["listen"]["endpoints"] == ["tcp/127.0.0.1:7500"]
    assert d["connect"]["endpoints"] == ["tcp/127.0.0.1:7447"]
    assert d["scouting"] == {"multicast": {"enabled": False}, "gossip": {"enabled": False}}
    z = zenoh_config(cfg, "r1")  # zenoh parses it: the keys exist in zenoh 1.x
    assert json.loads(z.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7500"]
    assert json.loads(z.get_json("scouting/multicast/enabled")) is False
    assert json.loads(z.get_json("scouting/gossip/enabled")) is False


def test_zenoh_config_tls_and_access_control(tmp_path: Path) -> None:
    cfg = parse(
        {
            "enabled": True,
            "tls": {"enabled": True, **_certs(tmp_path)},
            "access_control": {"enabled": True, "operators": ["op-alice"], "viewers": ["viewer-bob"]},
        },
        base_dir=tmp_path,
    )
    z = zenoh_config(cfg, "r1")
    tls = json.loads(z.get_json("transport/link/tls"))
    assert tls["root_ca_certificate"] == str(tmp_path / "ca.pem")
    assert tls["listen_certificate"] == tls["connect_certificate"] == str(tmp_path / "robot.pem")
    assert tls["listen_private_key"] == str(tmp_path / "robot.key")
    assert tls["enable_mtls"] is True
    acl = json.loads(z.get_json("access_control"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["command-in"]["key_exprs"] == ["wmr/r1/cmd/**"]
    assert rules["command-in"]["flows"] == ["ingress"]
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert subjects == {"operators": ["op-alice"], "viewers": ["viewer-bob"]}
    policies = {p["id"]: set(p["rules"]) for p in acl["policies"]}
    assert "command-in" in policies["operators"]
    assert "command-in" not in policies["viewers"] and "read-in" in policies["viewers"]


def test_client_mode_and_tool_config() -> None:
    cfg = parse({"mode": "client", "connect": ["tcp/127.0.0.1:7447"]})
    assert cfg.listen == ()
    assert zenoh_config_dict(cfg, "r1")["listen"]["endpoints"] == []
    tool = client_config_dict(("tcp/127.0.0.1:7447",))
    assert tool["mode"] == "client" and tool["scouting"]["multicast"]["enabled"] is False
