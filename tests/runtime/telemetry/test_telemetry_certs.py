"""``wmr certs DIR`` (issue 10, item 12): the CA and certificates configs/robot.yaml expects, by file
name and by common name, so that check-config of robot.yaml passes next to them and a real mutual-TLS
zenoh session with its access control works: the operator commands, the viewer cannot."""

from __future__ import annotations

import dataclasses
import shutil
import stat
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml
from conftest import ROOT, FakeLoop, free_port
from wmr.runtime.cli.main import main
from wmr.runtime.config.runtime_config import load_config
from wmr.runtime.loop.commands import CommandBox
from wmr.runtime.telemetry.publisher import TelemetryNode
from wmr.runtime.telemetry.subscriber import TelemetryClientError, open_client, send_command

ROBOT_YAML = ROOT / "configs" / "robot.yaml"


def _cn(path: Path) -> str:
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    cert = x509.load_pem_x509_certificate(path.read_bytes())
    return str(cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value)


@pytest.fixture
def robot_dir(tmp_path: Path) -> Path:
    """A copy of configs/robot.yaml, its tls/ folder (relative to the file) not made yet."""
    shutil.copy(ROBOT_YAML, tmp_path / "robot.yaml")
    return tmp_path


def test_check_config_names_the_missing_certificate_and_how_to_make_it(
    robot_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["check-config", str(robot_dir / "robot.yaml")]) == 2
    err = capsys.readouterr().err
    assert "telemetry.tls.ca_file: file not found" in err and "Traceback" not in err
    assert f"`wmr certs {robot_dir / 'tls'}`" in err, err
    assert len(err.strip().splitlines()) == 1


def test_wmr_certs_makes_what_robot_yaml_expects(robot_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tls = robot_dir / "tls"
    assert main(["certs", str(tls)]) == 0
    assert "8 files" in capsys.readouterr().out
    assert main(["check-config", str(robot_dir / "robot.yaml")]) == 0, capsys.readouterr().err
    capsys.readouterr()
    data = yaml.safe_load(ROBOT_YAML.read_text(encoding="utf-8"))
    t, acl = data["telemetry"]["tls"], data["telemetry"]["access_control"]
    assert _cn(robot_dir / t["cert_file"]) == data["robot_id"]  # the robot's CN is its id
    for cn in [*acl["operators"], *acl["viewers"]]:
        assert _cn(tls / f"{cn}.crt") == cn  # the CNs the access control matches
    for key in tls.glob("*.key"):
        assert stat.S_IMODE(key.stat().st_mode) == 0o600, key
    assert stat.S_IMODE((tls / "ca.crt").stat().st_mode) == 0o644


def test_wmr_certs_never_overwrites_keys_unless_forced(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d = tmp_path / "tls"
    d.mkdir()
    (d / "robot.key").write_bytes(b"the robot's real key")
    assert main(["certs", str(d)]) == 2
    err = capsys.readouterr().err
    assert "robot.key" in err and "--force" in err and len(err.strip().splitlines()) == 1
    assert (d / "robot.key").read_bytes() == b"the robot's real key"
    assert not (d / "ca.key").exists()  # nothing written at all
    assert main(["certs", str(d), "--force"]) == 0
    assert b"PRIVATE KEY" in (d / "robot.key").read_bytes()
    assert stat.S_IMODE((d / "robot.key").stat().st_mode) == 0o600


def test_wmr_certs_takes_the_names_of_another_config(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = {
        "robot_id": "r7",
        "telemetry": {
            "tls": {
                "enabled": True,
                "ca_file": "pki/fleet.pem",
                "cert_file": "pki/r7.pem",
                "key_file": "pki/r7.key",
            },
            "access_control": {"enabled": True, "operators": ["op-ann", "op-bo"], "viewers": ["wall"]},
        },
    }
    (tmp_path / "r7.yaml").write_text(yaml.safe_dump(cfg), encoding="utf-8")
    out = tmp_path / "pki"
    assert main(["certs", str(out), "--config", str(tmp_path / "r7.yaml"), "--san", "IP:10.0.0.7"]) == 0
    capsys.readouterr()
    assert {p.name for p in out.iterdir()} == {
        "fleet.pem", "ca.key", "r7.pem", "r7.key", "op-ann.crt", "op-ann.key", "op-bo.crt", "op-bo.key",
        "wall.crt", "wall.key",
    }  # fmt: skip
    assert _cn(out / "r7.pem") == "r7" and _cn(out / "wall.crt") == "wall"
    assert main(["certs", str(tmp_path / "x"), "--operator", "bad name/../"]) == 2
    assert "common name" in capsys.readouterr().err


@pytest.fixture
def secured_robot(robot_dir: Path) -> Iterator[tuple[TelemetryNode, FakeLoop, str, Path]]:
    """configs/robot.yaml's telemetry (mutual TLS, its ACL) on 127.0.0.1 with certificates of `wmr certs`."""
    assert main(["certs", str(robot_dir / "tls")]) == 0
    cfg = load_config(robot_dir / "robot.yaml")
    endpoint = f"tls/127.0.0.1:{free_port()}"
    tel = dataclasses.replace(cfg.telemetry, listen=(endpoint,))
    box = CommandBox()
    loop = FakeLoop(box)
    node = TelemetryNode(tel, cfg.robot_id, box, lambda: {"safety": {"state": "ok", "reasons": []}})
    node.open()
    loop.start()
    try:
        yield node, loop, endpoint, robot_dir / "tls"
    finally:
        loop.stop()
        node.close()


def test_a_real_tls_session_with_the_generated_certificates(
    secured_robot: tuple[TelemetryNode, FakeLoop, str, Path],
) -> None:
    _, loop, endpoint, tls = secured_robot
    ca = str(tls / "ca.crt")

    def session(cn: str | None, timeout_s: float = 3.0) -> object:
        cert, key = (str(tls / f"{cn}.crt"), str(tls / f"{cn}.key")) if cn else (None, None)
        return open_client((endpoint,), tls_ca=ca, tls_cert=cert, tls_key=key, timeout_s=timeout_s)

    op = session("operator-alice")
    try:
        out = send_command(op, "wmr-1", "stop", timeout_s=2.0)  # type: ignore[arg-type]
    finally:
        op.close()  # type: ignore[attr-defined]
    assert out.accepted and out.reason == "stop applied", out.reason
    viewer = session("dashboard")
    try:
        refused = send_command(viewer, "wmr-1", "estop", timeout_s=1.0)  # type: ignore[arg-type]
    finally:
        viewer.close()  # type: ignore[attr-defined]
    assert not refused.accepted and refused.reply is None
    assert [c.name for c in loop.seen] == ["stop"] and loop.estops == 0
    with pytest.raises(TelemetryClientError, match="cannot connect"):
        session(None, timeout_s=1.0)  # no client certificate: the TLS handshake fails
