"""Record the emulated robot, replay it bit for bit; the kept recording replays in CI; a changed gain
diverges at the tick it must; bad files are clear errors (exit 2); export-can is candump."""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path

import pytest
from rec_helpers import KEPT, Recorded
from wmr.drivers.candump import LoggedFrame, parse_line
from wmr.runtime.cli.main import main
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.record.reader import read_recording
from wmr.runtime.record.recording import Recording
from wmr.runtime.record.replay import Replayer
from wmr.runtime.record.replay_config import replay_config


def _replay_json(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict[str, object]]:
    code = main(["replay", *args, "--json"])
    out = capsys.readouterr().out
    return code, json.loads(out)


# ------------------------------------------------------------------ record -> replay


def test_fresh_recording_of_the_emulated_robot_replays_identically(
    recorded: Recorded, capsys: pytest.CaptureFixture[str]
) -> None:
    assert re.search(
        r"recording .*: \d+ messages, \d+ bytes, \d+ ticks, 0 inputs dropped in 0 gap", recorded.stdout
    )
    code, r = _replay_json(capsys, str(recorded.path))
    assert code == 0, r
    assert r["identical"] is True
    assert r["compared_ticks"] == r["ticks_recorded"]
    assert isinstance(r["ticks_recorded"], int) and r["ticks_recorded"] > 800  # 2 s at 500 Hz, loaded machine
    rec = read_recording(recorded.path)
    assert {"cia402", "sensorboard", "stargazer", "witmotion_imu"} <= set(rec.streams)
    assert rec.config["devices"] == "emulated" and rec.config["version"]
    states = {t.state for t in rec.ticks}
    assert "RUN" in states  # it drove: the comparison covers the controller's torques, not zeros


def test_kept_recording_replays_identically(capsys: pytest.CaptureFixture[str]) -> None:
    assert KEPT.is_file(), "tests/data/emulated-2s.mcap is missing: tests/data/README.md says how to make it"
    assert KEPT.stat().st_size < 400_000  # small enough to keep in the repository
    code = main(["replay", str(KEPT)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "IDENTICAL" in out


def test_replay_through_the_recorded_configuration_file_is_identical(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = read_recording(KEPT)
    same = tmp_path / "same.yaml"
    same.write_text(str(rec.config["yaml"]), encoding="utf-8")
    code, r = _replay_json(capsys, str(KEPT), "--config", str(same))
    assert code == 0, r
    assert r["max_torque_difference_nm"] == 0.0


def _keep(runtime: list[Runtime]) -> Callable[[Runtime, float], None]:
    """A tick hook that keeps the replayed runtime (its observers read its controller's status)."""

    def keep(rt: Runtime, now_s: float) -> None:
        if not runtime:
            runtime.append(rt)

    return keep


def _expected_first_divergence(rec: Recording) -> int:
    """The first tick whose torque a change of the kinematic gain k1 must change: k1 multiplies the
    along-track error x_e (v_c = v_d cos(phi_e) + k1 x_e), and torque passes the safety gate only in
    RUN and SLOW; so it is the first tick in RUN or SLOW at or after a tick with x_e != 0."""
    seen: list[tuple[int, str, float]] = []

    runtime: list[Runtime] = []

    def observe(tick: int, now_s: float, tau_r: float, tau_l: float, state: str) -> None:
        seen.append((tick, state, runtime[0].controller.status.x_e))

    result = Replayer(rec, replay_config(rec)).run(tick_hooks=[_keep(runtime)], tick_observers=[observe])
    assert result.identical
    error_seen = False
    for tick, state, x_e in seen:
        error_seen = error_seen or x_e != 0.0
        if error_seen and state in ("RUN", "SLOW"):
            return tick
    raise AssertionError("the recording never drives with a tracking error")


def test_one_changed_gain_diverges_at_the_expected_tick(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = read_recording(KEPT)
    text = str(rec.config["yaml"])
    assert "k1: 1.0," in text
    other = tmp_path / "k1.yaml"
    other.write_text(text.replace("k1: 1.0,", "k1: 1.25,"), encoding="utf-8")
    expected = _expected_first_divergence(rec)
    code, r = _replay_json(capsys, str(KEPT), "--config", str(other))
    assert code == 1, r
    first = r["first_divergence"]
    assert isinstance(first, dict)
    assert first["tick"] == expected, first
    assert str(first["channel"]).startswith("/ticks tau_")
    assert float(r["max_torque_difference_nm"]) > 0.0  # type: ignore[arg-type]
    assert 0.0 < float(r["rms_torque_difference_nm"]) <= float(r["max_torque_difference_nm"])  # type: ignore[arg-type]
    code = main(["replay", str(KEPT), "--config", str(other)])
    out = capsys.readouterr().out
    assert code == 1
    assert f"DIVERGED at tick {expected} on /ticks tau_" in out
    assert "torque difference: max" in out and "safety" in out


def test_a_lower_adaptive_gain_cap_diverges_where_the_cap_first_bites(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """ASMC's adaptive gains grow from mu = 1.5 and are clamped at mu_max: with mu_max lowered to 1.51,
    the first tick whose torque changes is the first (driving) tick whose adapted gain exceeds 1.51."""
    rec = read_recording(KEPT)
    text = str(rec.config["yaml"])
    assert "mu_max: 5.0," in text and "mu_v: 1.5, mu_w: 1.5," in text
    cap = 1.51
    seen: list[tuple[int, str, float]] = []

    runtime: list[Runtime] = []

    def observe(tick: int, now_s: float, tau_r: float, tau_l: float, state: str) -> None:
        c = runtime[0].controller
        seen.append((tick, state, max(c.status.mu_hat_v, c.status.mu_hat_w)))

    assert (
        Replayer(rec, replay_config(rec)).run(tick_hooks=[_keep(runtime)], tick_observers=[observe]).identical
    )
    expected = next(t for t, state, mu in seen if mu > cap and state in ("RUN", "SLOW"))
    assert expected > 0  # not the first tick: the divergence is found in the middle of the run
    other = tmp_path / "mu.yaml"
    other.write_text(text.replace("mu_max: 5.0,", f"mu_max: {cap},"), encoding="utf-8")
    code, r = _replay_json(capsys, str(KEPT), "--config", str(other))
    assert code == 1
    first = r["first_divergence"]
    assert isinstance(first, dict) and first["tick"] == expected, (first, expected)
    assert str(first["channel"]).startswith("/ticks tau_")


def test_a_config_with_another_loop_rate_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = read_recording(KEPT)
    other = tmp_path / "fast.yaml"
    other.write_text(str(rec.config["yaml"]).replace("rate_hz: 500", "rate_hz: 1000"), encoding="utf-8")
    assert main(["replay", str(KEPT), "--config", str(other)]) == 2
    assert "the recording's ticks are at 500 Hz" in capsys.readouterr().err


# ------------------------------------------------------------------ bad files


def test_truncated_recording_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = KEPT.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    assert main(["replay", str(cut)]) == 2
    err = capsys.readouterr().err
    assert "truncated" in err and "byte" in err and "Traceback" not in err
    assert re.search(r"\d+ ticks readable before byte \d+", err), err
    assert "--partial" in err
    code = main(["replay", str(cut), "--partial"])  # what is there replays
    out = capsys.readouterr().out
    assert code == 0, out
    assert "partial recording" in out and "IDENTICAL" in out


def test_corrupted_recording_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = bytearray(KEPT.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 16] = bytes(b ^ 0x5A for b in data[mid : mid + 16])
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    assert main(["replay", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "corrupt" in err and "byte" in err and "Traceback" not in err


@pytest.mark.parametrize("content", [b"", b"hello, not an mcap file at all", b"\x89MCAP0\r\n"])
def test_not_a_recording_is_a_clear_error(
    content: bytes, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(content)
    assert main(["replay", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "wmr:" in err and "Traceback" not in err


def test_missing_file_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(tmp_path / "nope.mcap")]) == 2
    assert f"{tmp_path / 'nope.mcap'}: no such file" in capsys.readouterr().err


# ------------------------------------------------------------------ export-can


def test_export_can_writes_candump_lines_canplayer_reads(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "can.log"
    assert main(["export-can", str(KEPT), str(out)]) == 0
    lines = out.read_text(encoding="utf-8").splitlines()
    frames = [parse_line(line, i) for i, line in enumerate(lines, 1)]
    assert frames and all(isinstance(f, LoggedFrame) for f in frames), [
        f for f in frames if not isinstance(f, LoggedFrame)
    ][:3]
    ok = [f for f in frames if isinstance(f, LoggedFrame)]
    ids = {f.arbitration_id for f in ok}
    assert {0x181, 0x182, 0x281, 0x282} <= ids  # both drives' TPDO1 and TPDO2
    assert any(0x300 <= i < 0x400 for i in ids)  # the sensor board's frames
    times = [f.t_s for f in ok]
    assert times == sorted(times)
    keys = [(f.t_s, f.arbitration_id, f.data) for f in ok]
    assert len(keys) == len(set(keys))  # a frame both buses received is written once
    assert (
        main(["export-can", str(KEPT), str(tmp_path / "d.log"), "--stream", "cia402", "--channel", "can0"])
        == 0
    )
    first = (tmp_path / "d.log").read_text(encoding="utf-8").splitlines()[0]
    assert " can0 " in first
    assert main(["export-can", str(KEPT), str(tmp_path / "e.log"), "--stream", "nope"]) == 2
    assert "no CAN stream nope" in capsys.readouterr().err
