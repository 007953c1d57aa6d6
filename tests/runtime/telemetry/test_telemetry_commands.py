"""Commands over zenoh into the CommandBox and back with the loop's answer; ``wmr cmd`` exit codes."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

import jsonschema
import pytest
from conftest import free_port, wait_until
from wmr.runtime.cli.telemetry import main as cli
from wmr.runtime.loop.commands import Command
from wmr.runtime.telemetry.schema import COMMAND_REPLY_SCHEMA, TELEMETRY_SCHEMA
from wmr.runtime.telemetry.subscriber import declare_operator, send_command


def refuse_reset(c: Command) -> tuple[bool, str]:
    if c.name == "reset":
        return False, "reset refused: robot is moving"
    return True, f"{c.name} applied at tick 1234"


def test_stop_reaches_the_box_and_the_reply_carries_the_loops_answer(
    make_node: Callable[..., Any], client: Callable[..., Any]
) -> None:
    _node, loop, endpoint = make_node("r1", policy=refuse_reset)
    s = client(endpoint)
    out = send_command(s, "r1", "stop")
    assert out.accepted and out.reason == "stop applied at tick 1234"
    assert [(c.name, c.args, c.source) for c in loop.seen] == [("stop", (), "zenoh")]
    assert out.reply is not None
    jsonschema.Draft202012Validator(TELEMETRY_SCHEMA).validate(out.reply)
    assert out.reply["schema"] == COMMAND_REPLY_SCHEMA and out.reply["command"] == "stop"
    refused = send_command(s, "r1", "reset")
    assert not refused.accepted and refused.reason == "reset refused: robot is moving"
    traj = send_command(s, "r1", "trajectory", "figure8")
    assert traj.accepted and loop.seen[-1].args == (("name", "figure8"),)
    gains = send_command(s, "r1", "gains", "mu_v=1.5 mu_w=1.2")
    assert gains.accepted and loop.seen[-1].args == (("mu_v", "1.5"), ("mu_w", "1.2"))
    estop = send_command(s, "r1", "estop")
    assert estop.accepted and loop.estops == 1


def test_unknown_or_malformed_command_refused_with_a_reason_and_logged(
    make_node: Callable[..., Any], client: Callable[..., Any], capsys: pytest.CaptureFixture[str]
) -> None:
    node, loop, endpoint = make_node("r1")
    s = client(endpoint)
    out = send_command(s, "r1", "fly")
    assert not out.accepted and "unknown command 'fly'" in out.reason
    bad = send_command(s, "r1", "gains", "mu_v=inf")
    assert not bad.accepted and "must be finite" in bad.reason
    assert loop.seen == [], "a refused command must never reach the box"
    err = capsys.readouterr().err
    assert "level=warn event=command_refused robot=r1 command=fly" in err
    assert "command=gains" in err
    assert node.commands_refused == 2


def test_no_answer_from_the_loop_is_reported(
    make_node: Callable[..., Any], client: Callable[..., Any]
) -> None:
    node, loop, endpoint = make_node("r1", command_timeout_s=0.2)
    loop.stop()  # the loop is stuck: nobody answers
    s = client(endpoint)
    t0 = time.monotonic()
    out = send_command(s, "r1", "stop", timeout_s=2.0)
    assert 0.15 < time.monotonic() - t0 < 1.5
    assert not out.accepted and "no answer from the loop within 0.2 s" in out.reason
    assert node.box.take()[0][0].name == "stop"  # it is queued: the loop may still apply it


def test_wildcard_robot_is_a_fleet_command(make_node: Callable[..., Any], client: Callable[..., Any]) -> None:
    _n, loop, endpoint = make_node("r1")
    s = client(endpoint)
    replies = [r.ok for r in s.get("wmr/*/cmd/estop", timeout=2.0) if r.ok is not None]
    assert [str(r.key_expr) for r in replies] == ["wmr/r1/cmd/estop"]
    assert json.loads(replies[0].payload.to_bytes())["accepted"] is True
    assert loop.estops == 1


def test_wmr_cmd_exit_codes(make_node: Callable[..., Any], capsys: pytest.CaptureFixture[str]) -> None:
    _n, loop, endpoint = make_node("r1", policy=refuse_reset)
    assert cli(["cmd", "r1", "stop", "--connect", endpoint]) == 0
    assert "r1: stop accepted (stop applied at tick 1234)" in capsys.readouterr().out
    assert cli(["cmd", "r1", "reset", "--connect", endpoint]) == 1
    assert "r1: reset refused: reset refused: robot is moving" in capsys.readouterr().out
    assert cli(["cmd", "r1", "trajectory", "circle", "--connect", endpoint, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["args"] == [["name", "circle"]]
    assert cli(["cmd", "r1", "gains", "mu_v=2", "mu_w=1", "--connect", endpoint]) == 0
    # nobody answers for robot r9: refused, exit 1, quickly
    t0 = time.monotonic()
    assert cli(["cmd", "r9", "stop", "--connect", endpoint, "--timeout", "0.5"]) == 1
    assert time.monotonic() - t0 < 3.0
    assert "no reply from wmr/r9/cmd/stop" in capsys.readouterr().out
    # nothing listening there: exit 1
    assert cli(["cmd", "r1", "stop", "--connect", f"tcp/127.0.0.1:{free_port()}", "--timeout", "0.5"]) == 1
    assert "cannot connect" in capsys.readouterr().err
    # usage: exit 2, nothing sent
    assert cli(["cmd", "r1", "fly", "--connect", endpoint]) == 2
    assert cli(["cmd", "r1", "trajectory", "--connect", endpoint]) == 2
    assert cli(["cmd", "r1", "gains", "mu_v", "--connect", endpoint]) == 2
    assert cli(["cmd", "r1", "stop", "now", "--connect", endpoint]) == 2
    assert cli(["cmd", "r1", "stop", "--connect", "127.0.0.1:7447"]) == 2
    assert cli(["cmd", "r1", "stop", "--tls-cert", "x.pem", "--tls-key", "x.key"]) == 2
    assert cli(["cmd"]) == 2
    assert [c.name for c in loop.seen] == ["stop", "reset", "trajectory", "gains"]


def test_link_lost_only_with_link_loss_stop(
    make_node: Callable[..., Any], client: Callable[..., Any]
) -> None:
    import zenoh
    from wmr.runtime.telemetry.config import client_config

    plain, _l1, ep1 = make_node("r1")
    node, _l2, endpoint = make_node("r2", link_loss_stop=True)
    assert not node.link_lost(), "no operator ever connected: nothing is lost"
    s = zenoh.open(client_config((endpoint,)))
    try:
        token = declare_operator(s, "r2")  # what wmr teleop declares while it drives
        assert wait_until(lambda: node.counters()["operator_links"] == 1, 2.0)
        assert not node.link_lost()
    finally:
        s.close()
    assert token is not None
    assert wait_until(node.link_lost, 3.0), "closing the operator's session is a lost link"
    back = client(endpoint)  # an operator is back
    kept = declare_operator(back, "r2")
    assert wait_until(lambda: not node.link_lost(), 2.0)
    kept.undeclare()  # the operator leaves without closing its session: lost too
    assert wait_until(node.link_lost, 3.0)
    other = client(ep1)
    assert other is not None
    t1 = declare_operator(other, "r1")
    assert wait_until(lambda: plain.counters()["operator_links"] == 1, 2.0)
    other.close()
    assert t1 is not None
    assert not plain.link_lost(), "without link_loss_stop losing operators is never reported"


def test_a_command_client_or_a_viewer_closing_is_no_operator_link_lost(
    make_node: Callable[..., Any], client: Callable[..., Any], capsys: pytest.CaptureFixture[str]
) -> None:
    """`wmr cmd` opens a session, sends one command and closes it; `wmr telemetry` reads and exits:
    neither is an operator whose going away stops the robot (issue 14: link loss after every CLI call)."""
    node, _loop, endpoint = make_node("r3", link_loss_stop=True)
    assert cli(["cmd", "r3", "stop", "--connect", endpoint]) == 0
    assert cli(["cmd", "r3", "reset", "--connect", endpoint]) == 0
    viewer = client(endpoint)
    viewer.close()
    time.sleep(0.5)  # a closed TCP connection is noticed at once: give zenoh's callbacks the time
    assert node.counters()["operator_links"] == 0
    assert not node.link_lost()
    assert "operator_link_lost" not in capsys.readouterr().err


def test_full_box_refuses_at_once(make_node: Callable[..., Any], client: Callable[..., Any]) -> None:
    node, loop, endpoint = make_node("r1", command_timeout_s=0.1)
    loop.stop()
    node.box.capacity = 1
    s = client(endpoint)
    assert "no answer from the loop" in send_command(s, "r1", "stop").reason  # queued, unanswered
    t0 = time.monotonic()
    full = send_command(s, "r1", "start")
    assert not full.accepted and "command box full" in full.reason
    assert time.monotonic() - t0 < 0.5
    assert node.box.refused == 1


def test_a_taken_port_is_a_telemetry_error(make_node: Callable[..., Any]) -> None:
    from wmr.runtime.loop.commands import CommandBox
    from wmr.runtime.telemetry.config import TelemetryConfig
    from wmr.runtime.telemetry.publisher import TelemetryError, TelemetryNode

    _n, _l, endpoint = make_node("r1")
    other = TelemetryNode(TelemetryConfig(enabled=True, listen=(endpoint,)), "r2", CommandBox(), dict)
    with pytest.raises(TelemetryError, match="cannot open the zenoh session"):
        other.open()
    assert not other.is_open
