"""What `wmr` prints for people: a command's verdict once (no "accepted (accepted)"), and no `None`
where a value is unknown (a dash or a phrase instead)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from wmr.runtime.cli import montecarlo, sim, teleop
from wmr.runtime.cli.main import main
from wmr.runtime.record import capture
from wmr.runtime.telemetry import subscriber
from wmr.runtime.telemetry.subscriber import CommandOutcome, RobotView, format_line


class _Session:
    closed = False

    def close(self) -> None:
        self.closed = True


def _cmd(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], outcome: CommandOutcome, *argv: str
) -> tuple[int, str]:
    sent: list[tuple[str, str]] = []

    def send(
        session: Any, robot: str, name: str, payload: str = "", timeout_s: float = 2.0
    ) -> CommandOutcome:
        sent.append((robot, name))
        return outcome

    monkeypatch.setattr(subscriber, "open_client", lambda *a, **k: _Session())
    monkeypatch.setattr(subscriber, "send_command", send)
    code = main(["cmd", *argv])
    assert sent == [(argv[0], argv[1])]
    return code, capsys.readouterr().out


@pytest.mark.parametrize(
    ("outcome", "line", "exit_code"),
    [
        (CommandOutcome(True, "accepted", {}), "sim: stop accepted\n", 0),
        (CommandOutcome(True, "controlled stop", {}), "sim: stop accepted (controlled stop)\n", 0),
        (CommandOutcome(False, "robot is moving", {}), "sim: stop refused: robot is moving\n", 1),
        (CommandOutcome(False, "", None), "sim: stop refused: no reason given\n", 1),
    ],
)
def test_cmd_prints_the_verdict_once(
    outcome: CommandOutcome,
    line: str,
    exit_code: int,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    code, out = _cmd(monkeypatch, capsys, outcome, "sim", "stop")
    assert (code, out) == (exit_code, line)
    assert "accepted (accepted)" not in out and "None" not in out


def test_cmd_json_is_the_robots_reply(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    reply = {"accepted": True, "reason": "accepted", "command": "start"}
    code, out = _cmd(monkeypatch, capsys, CommandOutcome(True, "accepted", reply), "sim", "start", "--json")
    assert code == 0 and json.loads(out) == reply


# ------------------------------------------------------------------ no None for people


def test_a_capture_that_never_ran_says_never(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    result = capture.CaptureResult(
        directory=str(tmp_path), ticks=3, duration_s=0.006, wall_s=0.01, ended="end of the capture",
        states={"STOP": 3}, first_run_tick=None, torque_rms_nm=0.0, frames_read=10, serial_bytes={}, logs=[],
    )  # fmt: skip
    monkeypatch.setattr(capture, "replay_capture_dir", lambda *a, **k: result)
    assert main(["replay", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "first RUN tick: never" in out and "None" not in out


def test_an_event_line_without_reaction_has_no_none() -> None:
    ev: dict[str, object] = {
        "kind": "obstacle", "time_s": 1.5, "device": None, "state_entered": None, "caused_transition": False,
        "reasons": [], "ticks_until_reaction": None, "distance_until_standstill_m": None,
        "standstill_after_s": None, "yaw_change_until_standstill_deg": None,
        "min_obstacle_clearance_m": math.inf, "command": None, "answer": None,
    }  # fmt: skip
    line = sim._event_line(ev, "eso-asmc")
    assert "None" not in line and "inf" not in line
    assert "no reaction" in line
    answered = sim._event_line({**ev, "kind": "command", "answer": "accepted"}, "pi")
    assert "None" not in answered and "command accepted" in answered


def test_the_live_view_with_null_fields_has_no_none() -> None:
    view = RobotView("r1", alive=True)
    view.add_state(
        {
            "t_s": None,
            "pose": {"x_m": None},
            "safety": {"state": None, "reasons": None},
            "loop": {"overruns": None},
        },
        1,
    )
    line = format_line(view)
    assert "None" not in line and " ? " in line and "overruns=-" in line


def test_teleop_status_with_null_speeds_has_no_none() -> None:
    m = teleop._Measured()
    payload = {"zeta": {"v_mps": None, "w_radps": None}, "safety": {"state": None}}
    m.on_state(SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: json.dumps(payload).encode())))
    assert "None" not in m.line()


def test_monte_carlo_table_has_no_nan() -> None:
    stats = {"p50": math.nan, "p95": None, "max": 1.0}
    table = montecarlo.table(
        {"pi": {**{name: stats for name in montecarlo.METRICS}, "diverged": 0, "runs": 1}}
    )
    assert "nan" not in table and "None" not in table
