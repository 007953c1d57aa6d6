"""Mutual TLS and access control: operators command, viewers only read, strangers get nothing.

The robot runs in its own process (tests/runtime/telemetry/robot_proc.py) with zenoh's log on (RUST_LOG), as
it would under systemd, so that what zenoh itself reports about refused messages can be checked: an
access-control refusal is dropped by zenoh before any application code sees it, and zenoh 1.x logs
the decision only at trace level, from ``zenoh::net::routing::interceptor::access_control``
("<zid> on ...+CertCommonName(<cn>)+... is unauthorized to Query (ingress) on <key>"). The querier
itself gets no reply at all (zenoh does not answer a denied query), which ``wmr cmd`` reports as
"no reply ... access control refused the query", exit 1.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from conftest import ROOT, FakeLoop, Pki, free_port, wait_until
from wmr.runtime.cli.telemetry import main as cli
from wmr.runtime.telemetry.subscriber import (
    FleetSubscriber,
    TelemetryClientError,
    declare_operator,
    open_client,
    send_command,
)

ACL_LOG = "zenoh::net::routing::interceptor::access_control=trace"
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


@dataclass
class Robot:
    endpoint: str
    proc: subprocess.Popen[str]
    box_log: Path
    zenoh_log: Path

    def box(self) -> list[dict[str, Any]]:
        text = self.box_log.read_text(encoding="utf-8") if self.box_log.exists() else ""
        return [json.loads(line) for line in text.splitlines() if line.strip()]

    def log_lines(self) -> list[str]:
        return _ANSI.sub("", self.zenoh_log.read_text(encoding="utf-8", errors="replace")).splitlines()


@pytest.fixture(scope="module")
def robot(pki: Pki, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Robot]:
    d = tmp_path_factory.mktemp("robot")
    endpoint = f"tls/127.0.0.1:{free_port()}"
    cert, key = pki.cert("robot")
    section = {
        "enabled": True,
        "listen": [endpoint],
        "tls": {"enabled": True, "ca_file": str(pki.ca), "cert_file": cert, "key_file": key},
        "access_control": {"enabled": True, "operators": ["op-alice"], "viewers": ["viewer-bob"]},
    }
    box_log, zenoh_log = d / "box.jsonl", d / "zenoh.log"
    env = {**os.environ, "RUST_LOG": ACL_LOG, "PYTHONPATH": str(ROOT)}
    with zenoh_log.open("w") as out:
        proc = subprocess.Popen(
            [
                sys.executable,
                str(Path(__file__).with_name("robot_proc.py")),
                "r1",
                json.dumps(section),
                str(box_log),
            ],
            stdout=out,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            cwd=ROOT,
        )
    try:
        assert proc.stderr is not None
        deadline = time.monotonic() + 20.0
        lines = []
        while time.monotonic() < deadline:
            line = proc.stderr.readline()
            lines.append(line)
            if line.strip() == "READY" or (not line and proc.poll() is not None):
                break
        assert lines and lines[-1].strip() == "READY", f"robot did not start: {''.join(lines)}"
        yield Robot(endpoint, proc, box_log, zenoh_log)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5.0)
        if proc.stderr is not None:
            proc.stderr.close()


def _tls(pki: Pki, who: str | None) -> dict[str, str | None]:
    cert, key = pki.cert(who) if who else (None, None)
    return {"tls_ca": str(pki.ca), "tls_cert": cert, "tls_key": key}


def test_operator_command_accepted(robot: Robot, pki: Pki) -> None:
    s = open_client((robot.endpoint,), **_tls(pki, "operator"), timeout_s=3.0)
    try:
        out = send_command(s, "r1", "stop", timeout_s=2.0)
    finally:
        s.close()
    assert out.accepted and out.reason == "stop applied", out.reason
    assert wait_until(lambda: {"name": "stop", "args": [], "source": "zenoh"} in robot.box(), 2.0)


def test_viewer_reads_telemetry_but_cannot_command(robot: Robot, pki: Pki) -> None:
    before = len(robot.box())
    with FleetSubscriber((robot.endpoint,), "r1", **_tls(pki, "viewer")) as sub:
        got: list[Any] = []
        assert wait_until(
            lambda: bool(got.extend(sub.drain()) or any(r.kind == "state" for r in got)), 3.0
        ), "the viewer receives no telemetry"
        assert any(r.kind == "alive" for r in got), "the viewer does not see the liveliness token"
        assert [r.robot for r in sub.query_status(2.0)] == ["r1"], "the viewer cannot read the status"
        assert sub.session is not None
        out = send_command(sub.session, "r1", "estop", timeout_s=1.0)
    assert not out.accepted and out.reply is None and "no reply" in out.reason
    time.sleep(0.3)  # were it let through, the loop takes commands every 20 ms
    assert len(robot.box()) == before, "the viewer's command reached the CommandBox"
    # What zenoh says about it, on the robot: the query was refused at ingress, by certificate name.
    refused = [
        line
        for line in robot.log_lines()
        if "CertCommonName(viewer-bob)" in line
        and "is unauthorized to Query (ingress) on wmr/r1/cmd/estop" in line
    ]
    assert refused, "no access-control refusal of viewer-bob's query in the robot's zenoh log"


def test_wmr_cmd_with_certificates(robot: Robot, pki: Pki, capsys: pytest.CaptureFixture[str]) -> None:
    def run(who: str, *extra: str) -> int:
        cert, key = pki.cert(who)
        return cli(["cmd", "r1", "reset", "--connect", robot.endpoint, "--tls-ca", str(pki.ca),
                    "--tls-cert", cert, "--tls-key", key, "--timeout", "1", *extra])  # fmt: skip

    assert run("operator") == 0
    assert "r1: reset accepted (reset applied)" in capsys.readouterr().out
    assert run("viewer") == 1
    assert "access control refused the query" in capsys.readouterr().out
    assert [c["name"] for c in robot.box()].count("reset") == 1


def test_no_certificate_cannot_connect_at_all(robot: Robot, pki: Pki) -> None:
    with pytest.raises(TelemetryClientError, match="cannot connect"):
        open_client((robot.endpoint,), **_tls(pki, None), timeout_s=1.0)  # TLS, but no client certificate
    plain = robot.endpoint.replace("tls/", "tcp/")
    with pytest.raises(TelemetryClientError, match="cannot connect"):
        open_client((plain,), timeout_s=1.0)  # no TLS at all


def test_a_certificate_not_in_the_lists_gets_nothing(robot: Robot, pki: Pki) -> None:
    """Signed by the CA but neither operator nor viewer: it connects, and default deny leaves it nothing."""
    before = len(robot.box())
    with FleetSubscriber((robot.endpoint,), "r1", **_tls(pki, "stranger"), timeout_s=3.0) as sub:
        time.sleep(0.5)
        got = sub.drain()
        assert not [r for r in got if r.kind in ("state", "alive")]
        assert sub.query_status(0.5) == []
        assert sub.session is not None
        assert not send_command(sub.session, "r1", "stop", timeout_s=0.5).accepted
    assert len(robot.box()) == before


def test_fleet_router_enforces_the_fleet_acl(pki: Pki) -> None:
    """zenohd's part in a fleet (docs/security.md), played by a router session in this process."""
    import zenoh
    from wmr.runtime.loop.commands import CommandBox
    from wmr.runtime.telemetry.config import TelemetryConfig, TlsConfig, router_config_dict
    from wmr.runtime.telemetry.publisher import TelemetryNode

    endpoint = f"tls/127.0.0.1:{free_port()}"
    rcert, rkey = pki.cert("router")
    router_cfg = router_config_dict(
        (endpoint,), tls_ca=str(pki.ca), tls_cert=rcert, tls_key=rkey,
        robots={"r1": "r1", "r2": "r2"}, operators=("op-alice",), viewers=("viewer-bob",),
    )  # fmt: skip
    router = zenoh.open(zenoh.Config.from_json5(json.dumps(router_cfg)))
    nodes: list[tuple[TelemetryNode, FakeLoop]] = []
    try:
        for rid in ("r1", "r2"):
            cert, key = pki.cert("robot" if rid == "r1" else rid)
            cfg = TelemetryConfig(
                enabled=True, mode="client", listen=(), connect=(endpoint,),
                tls=TlsConfig(True, str(pki.ca), cert, key, True),
            )  # fmt: skip
            box = CommandBox()
            node = TelemetryNode(cfg, rid, box, lambda: {})
            loop = FakeLoop(box)
            nodes.append((node, loop))
            node.open()
            loop.start()
        (n1, l1), (n2, l2) = nodes
        with FleetSubscriber((endpoint,), "all", **_tls(pki, "viewer")) as viewer:
            got: list[Any] = []
            assert wait_until(
                lambda: (
                    bool(got.extend(viewer.drain()))
                    or {r.robot for r in got if r.kind == "alive"} == {"r1", "r2"}
                ),
                3.0,
            ), "the viewer does not see both robots through the router"
            # Liveliness can reach the viewer before its subscription has reached the router: keep
            # offering (state samples are best effort) until 20 have come through.
            sent = [0]

            def states_through() -> bool:
                if sent[0] < 500:  # ticks stay clear of the impostor's 999 below
                    n1.offer_state(_state("r1", sent[0]))
                    n2.offer_state(_state("r2", sent[0]))
                    sent[0] += 1
                got.extend(viewer.drain())
                return len([r for r in got if r.kind == "state"]) >= 20

            assert wait_until(states_through, 5.0), f"{sent[0]} offered, the viewer got too few"
            # r1 cannot speak for r2: the router drops r1's put on r2's key
            assert n1._session is not None
            n1._session.put("wmr/r2/telemetry/state", json.dumps(_state("r1", 999)))
            time.sleep(0.3)
            got.extend(viewer.drain())
            assert not [r for r in got if json.loads(r.payload or b"{}").get("tick") == 999]
            assert viewer.session is not None
            assert not send_command(viewer.session, "r1", "stop", timeout_s=0.5).accepted
        op = open_client((endpoint,), **_tls(pki, "operator"), timeout_s=3.0)
        try:
            assert send_command(op, "r2", "reset", timeout_s=2.0).accepted
            assert n2.counters()["operator_links"] == 0, "a command is no operator link"
            token = declare_operator(op, "r2")  # teleop's token, through the router to r2 only
            assert wait_until(lambda: n2.counters()["operator_links"] == 1, 3.0)
            assert n1.counters()["operator_links"] == 0
            with FleetSubscriber((endpoint,), "all", **_tls(pki, "viewer")) as viewer:
                assert viewer.session is not None
                kept = declare_operator(viewer.session, "r1")  # not an operator: the router drops it
                time.sleep(0.5)
                assert n1.counters()["operator_links"] == 0
                kept.undeclare()
        finally:
            op.close()
        assert wait_until(lambda: n2.counters()["operator_links"] == 0, 3.0), "the operator's token went"
        assert token is not None
        assert [c.name for c in l1.seen] == [] and [c.name for c in l2.seen] == ["reset"]
    finally:
        for node, loop in nodes:
            loop.stop()
            node.close()
        router.close()


def _state(robot: str, tick: int) -> dict[str, Any]:
    from wmr.runtime.telemetry.schema import state_sample

    z = 0.0
    return state_sample(
        robot=robot, t_s=tick / 50, tick=tick, x=z, y=z, yaw=z, x_d=z, y_d=z, phi_d=z, v_d=z, w_d=z, x_e=z,
        y_e=z, phi_e=z, v=z, w=z, v_c=z, w_c=z, tau_cmd_r=z, tau_cmd_l=z, tau_r=z, tau_l=z,
    )  # fmt: skip


def test_paths_and_velocity_commands_are_operators_only(robot: Robot, pki: Pki) -> None:
    """cmd/path and cmd/velocity sit under the same access control as the other commands (issue 13)."""
    before = len(robot.box())
    path = '{"path_id": "p", "points": [[0, 0], [1, 0]]}'
    velocity = '{"v": 0.2, "w": 0.0, "seq": 1}'
    for who in ("viewer", "stranger"):
        s = open_client((robot.endpoint,), **_tls(pki, who), timeout_s=3.0)
        try:
            for name, payload in (("path", path), ("velocity", velocity)):
                out = send_command(s, "r1", name, payload, timeout_s=0.5)
                assert not out.accepted and out.reply is None, (who, name, out.reason)
        finally:
            s.close()
    time.sleep(0.3)
    assert len(robot.box()) == before, "a refused sender's command reached the CommandBox"
    s = open_client((robot.endpoint,), **_tls(pki, "operator"), timeout_s=3.0)
    try:
        out = send_command(s, "r1", "velocity", velocity, timeout_s=2.0)  # reaches the robot (its box)
    finally:
        s.close()
    assert out.reply is not None
    assert wait_until(lambda: any(c["name"] == "velocity" for c in robot.box()), 2.0)
