"""docs/security.md and docs/telemetry.md stay honest: their zenoh configs are what the code builds,
and zenoh 1.x accepts them as they are written."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
import yaml
from wmr.runtime.config.tools import Section
from wmr.runtime.telemetry.config import (
    AccessControlConfig,
    TelemetryConfig,
    TlsConfig,
    router_config_dict,
    zenoh_config_dict,
)

ROOT = Path(__file__).resolve().parents[3]
SECURITY = ROOT / "docs" / "security.md"
TELEMETRY = ROOT / "docs" / "telemetry.md"


KEYS = ("mode", "listen/endpoints", "connect/endpoints", "scouting", "transport/link/tls", "access_control")


def blocks(path: Path, lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", path.read_text(encoding="utf-8"), re.S | re.M)


def zenoh_json(text: str, key: str) -> Any:
    import zenoh

    return json.loads(zenoh.Config.from_json5(text).get_json(key))


def test_every_json5_block_is_a_valid_zenoh_config() -> None:
    found = blocks(SECURITY, "json5") + blocks(TELEMETRY, "json5")
    assert len(found) >= 3
    for text in found:
        zenoh_json(text, "mode")  # raises on an unknown key or a bad value


def test_robot_config_in_security_md_is_what_the_code_builds() -> None:
    cfg = TelemetryConfig(
        enabled=True,
        listen=("tls/10.0.0.11:7447",),
        tls=TlsConfig(True, "/etc/wmr/tls/ca.crt", "/etc/wmr/tls/robot.crt", "/etc/wmr/tls/robot.key", True),
        access_control=AccessControlConfig(True, ("operator-alice",), ("dashboard",)),
    )  # configs/robot.yaml's names (installed as /etc/wmr/robot.yaml)
    expected = json.dumps(zenoh_config_dict(cfg, "wmr-1"))
    robot = next(b for b in blocks(SECURITY, "json5") if 'mode: "peer"' in b)
    for key in (*KEYS, "transport/link/tx/queue/congestion_control/drop"):
        assert zenoh_json(robot, key) == zenoh_json(expected, key), key  # both as zenoh reads them


def test_router_config_in_security_md_is_what_the_code_builds() -> None:
    expected = router_config_dict(
        ("tls/10.0.0.2:7447",),
        tls_ca="/etc/zenoh/tls/ca.crt",
        tls_cert="/etc/zenoh/tls/router.crt",
        tls_key="/etc/zenoh/tls/router.key",
        robots={"r1": "r1", "r2": "r2"},
        operators=("operator-alice",),
        viewers=("dashboard",),
    )
    router = next(b for b in blocks(SECURITY, "json5") if 'mode: "router"' in b)
    for key in KEYS:
        assert zenoh_json(router, key) == zenoh_json(json.dumps(expected), key), key


@pytest.mark.parametrize("path", [SECURITY, TELEMETRY], ids=["security", "telemetry"])
def test_yaml_telemetry_sections_parse(path: Path, tmp_path: Path) -> None:
    from wmr.runtime.telemetry.config import parse_telemetry

    n = 0
    for text in blocks(path, "yaml"):
        data = yaml.safe_load(text)
        if not isinstance(data, dict) or "telemetry" not in data:
            continue
        sec = data["telemetry"]
        tls = sec.get("tls", {})
        for key in ("ca_file", "cert_file", "key_file"):  # the documented paths, made to exist here
            if key in tls:
                f = tmp_path / Path(tls[key]).name
                f.write_text("x")
                tls[key] = str(f)
        parse_telemetry(Section(sec, "telemetry"))
        n += 1
    assert n >= 1


def test_config_table_lists_every_key() -> None:
    text = TELEMETRY.read_text(encoding="utf-8")
    documented = set(re.findall(r"^\| `([\w.]+)` \|", text, re.M))
    fields = {f for f in TelemetryConfig.__dataclass_fields__ if f not in ("tls", "access_control")}
    fields |= {f"tls.{f}" for f in TlsConfig.__dataclass_fields__}
    fields |= {f"access_control.{f}" for f in AccessControlConfig.__dataclass_fields__}
    assert fields <= documented, f"undocumented: {sorted(fields - documented)}"
