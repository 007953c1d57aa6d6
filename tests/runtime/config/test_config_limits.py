"""Hostile configuration and scenario files (issue 10, item 8) and timeouts against rates (item 9).

Through the public entry points: ``wmr check-config``, ``wmr run --config`` and ``wmr sim --scenario``
as subprocesses with 500 MB of address space and 10 s, and in-process ``main`` for the rules. Every
outcome is exit 2 with one line under 300 characters that says where, and no traceback.
"""

from __future__ import annotations

import resource
import subprocess
import sys
from pathlib import Path
from typing import Any
from unittest import mock

import pytest
import yaml
from wmr.runtime.cli.main import main
from wmr.runtime.sim.scenario import list_scenarios

ROOT = Path(__file__).resolve().parents[3]
SIM_PATH = ROOT / "configs" / "sim.yaml"
ROBOT_PATH = ROOT / "configs" / "robot.yaml"
WMR = Path(sys.executable).with_name("wmr")
LIMIT_BYTES = 500 << 20


def _limit() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (LIMIT_BYTES, LIMIT_BYTES))


def _wmr(*args: str, cwd: Path) -> tuple[int, str]:
    """Run ``wmr`` bounded in memory and time; the return code and stderr."""
    proc = subprocess.run(
        [str(WMR), *args], cwd=cwd, capture_output=True, text=True, timeout=10, preexec_fn=_limit, check=False
    )
    return proc.returncode, proc.stderr


def _one_error_line(err: str, *fragments: str) -> str:
    assert "Traceback" not in err, err[-2000:]
    lines = err.strip().splitlines()
    assert len(lines) == 1, err[:2000]
    assert len(lines[0]) < 300, lines[0][:400]
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


def _bomb(depth: int, width: int = 9) -> str:
    """A "billion laughs" in one flow value: width**depth strings from a few KB of text."""
    parts = ["&a0 [" + ", ".join(["lol"] * width) + "]"]
    parts += [f"&a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]" for i in range(1, depth + 1)]
    return "[" + ", ".join(parts) + "]"


SIM_TEXT = SIM_PATH.read_text(encoding="utf-8")
BIG_INT = "9" * 310

# (name, the runtime configuration text, fragments the error line must contain)
CONFIG_CASES = [
    (
        "int-310-digits",
        SIM_TEXT.replace("rate_hz: 500", f"rate_hz: {BIG_INT}"),
        ["cfg.yaml:10:", "310 digits"],
    ),
    ("nesting-1000", SIM_TEXT.replace("estimator: {}", "estimator: " + "[" * 1000 + "]" * 1000), ["nested"]),
    ("nesting-1000-block", SIM_TEXT + "".join(f"{' ' * i}k{i}:\n" for i in range(1000)), ["nested"]),
    ("alias-bomb-9", SIM_TEXT.replace("estimator: {}", f"estimator: {_bomb(9)}"), ["more than"]),
    ("alias-bomb-7", SIM_TEXT.replace("estimator: {}", f"estimator: {_bomb(7)}"), ["more than"]),
    ("recursive-alias", SIM_TEXT.replace("estimator: {}", "estimator: &e [*e]"), ["recursive alias"]),
    (
        "duplicate-key",
        SIM_TEXT.replace("robot_id: sim", "robot_id: sim\nrobot_id: x"),
        ["robot_id: duplicate"],
    ),
    (
        "duplicate-nested-key",
        SIM_TEXT.replace("  dt_clamp_factor: 3.0", "  dt_clamp_factor: 3.0\n  rate_hz: 100"),
        ["loop.rate_hz: duplicate key at", "cfg.yaml:12", "first at line 10"],
    ),
    ("huge-unknown-key", SIM_TEXT + "? " + "k" * 200_000 + "\n: 1\n", ["unknown key"]),
    ("bad-date", SIM_TEXT.replace("robot_id: sim", "robot_id: 2024-13-45"), ["cfg.yaml:5:"]),
    ("nul-character", SIM_TEXT.replace("robot_id: sim", 'robot_id: "a\0b"\nx: "\0"'), ["character"]),
]


def test_the_bomb_is_small() -> None:
    assert len(_bomb(9)) < 3000  # the 2.8 KB


@pytest.mark.parametrize(
    ("text", "fragments"), [c[1:] for c in CONFIG_CASES], ids=[c[0] for c in CONFIG_CASES]
)
def test_check_config_refuses_hostile_yaml(tmp_path: Path, text: str, fragments: list[str]) -> None:
    (tmp_path / "cfg.yaml").write_text(text, encoding="utf-8")
    code, err = _wmr("check-config", "cfg.yaml", cwd=tmp_path)
    assert code == 2, err[-2000:]
    _one_error_line(err, "configuration error: ", *fragments)


def test_wmr_run_refuses_a_huge_integer(tmp_path: Path) -> None:
    (tmp_path / "cfg.yaml").write_text(
        SIM_TEXT.replace("rate_hz: 500", f"rate_hz: {BIG_INT}"), encoding="utf-8"
    )
    code, err = _wmr("run", "--config", "cfg.yaml", "--duration", "0.1", cwd=tmp_path)
    assert code == 2, err[-2000:]
    _one_error_line(err, "310 digits")


@pytest.mark.parametrize("device", ["/dev/urandom", "/dev/zero"])
def test_check_config_of_a_device_is_bounded(tmp_path: Path, device: str) -> None:
    code, err = _wmr("check-config", device, cwd=tmp_path)
    assert code == 2
    _one_error_line(err, f"{device}: YAML file larger than the limit of")


def test_binary_config_names_the_byte_offset(tmp_path: Path) -> None:
    (tmp_path / "cfg.yaml").write_bytes(b"robot_id: sim\n\xff\xfe garbage")
    code, err = _wmr("check-config", "cfg.yaml", cwd=tmp_path)
    assert code == 2
    _one_error_line(err, "not UTF-8", "byte offset 14")


def _huge_csv(tmp_path: Path) -> Path:
    path = tmp_path / "huge.csv"
    with path.open("wb") as f:
        f.truncate(64 << 20)  # sparse: 64 MiB of zero bytes, read to the end would be 64 MiB
    return path


@pytest.mark.parametrize("source", ["/dev/urandom", "huge"])
@pytest.mark.parametrize("section", ["trajectory", "slip"])
def test_csv_profile_of_a_device_or_huge_file_is_bounded(tmp_path: Path, source: str, section: str) -> None:
    file = "/dev/urandom" if source == "/dev/urandom" else str(_huge_csv(tmp_path))
    profile = f"{{kind: csv, file: {file}}}"
    text = SIM_TEXT.replace(
        "trajectory: {kind: circle, radius_m: 1.0, omega_radps: -1.0}", f"trajectory: {profile}"
    )
    if section == "slip":
        text = SIM_TEXT.replace("slip: {kind: paper}", f"slip: {profile}")
    (tmp_path / "cfg.yaml").write_text(text, encoding="utf-8")
    code, err = _wmr("check-config", "cfg.yaml", cwd=tmp_path)
    assert code == 2, err[-2000:]
    key = "trajectory.file" if section == "trajectory" else "sim.slip.file"
    _one_error_line(err, f"{key}: {file}: CSV file larger than the limit of 8388608 bytes")


def test_csv_with_too_many_rows_or_a_huge_line_says_so(tmp_path: Path) -> None:
    rows = "".join(f"{i},{i},0\n" for i in range(100_001))
    (tmp_path / "many.csv").write_text("t,x,y\n" + rows, encoding="utf-8")
    (tmp_path / "long.csv").write_text("t,x,y\n0,0," + "x" * 1_000_000 + "\n", encoding="utf-8")
    for name, fragment in (
        ("many", "many.csv: line 100002: more than the limit of 100000 rows"),
        ("long", "long.csv: line 2"),
    ):
        (tmp_path / "s.yaml").write_text(f"trajectory: {{kind: csv, file: {name}.csv}}\n", encoding="utf-8")
        code, err = _wmr("sim", "--scenario", "s.yaml", "--json", cwd=tmp_path)
        assert code == 2, err[-2000:]
        _one_error_line(err, fragment)


SCENARIO = "name: s\nduration_s: 0.5\ntrajectory: {kind: line}\nslip: {kind: none}\n"
SCENARIO_CASES = [
    ("int-310-digits", SCENARIO + f"dt_s: {BIG_INT}\n", ["s.yaml:5:", "310 digits"]),
    ("nesting-1000", SCENARIO + "robot: " + "{a: " * 1000 + "1" + "}" * 1000 + "\n", ["nested"]),
    ("alias-bomb", SCENARIO + f"description: {_bomb(9)}\n", ["more than"]),
    ("duplicate-key", SCENARIO + "trajectory: {kind: circle}\n", ["trajectory: duplicate key at s.yaml:5"]),
    ("urandom-slip", SCENARIO.replace("{kind: none}", "{kind: csv, file: /dev/urandom}"), ["slip.file"]),
]


@pytest.mark.parametrize(
    ("text", "fragments"), [c[1:] for c in SCENARIO_CASES], ids=[c[0] for c in SCENARIO_CASES]
)
def test_wmr_sim_refuses_hostile_scenarios(tmp_path: Path, text: str, fragments: list[str]) -> None:
    (tmp_path / "s.yaml").write_text(text, encoding="utf-8")
    code, err = _wmr("sim", "--scenario", "s.yaml", "--json", cwd=tmp_path)
    assert code == 2, err[-2000:]
    _one_error_line(err, "wmr sim: configuration error: ", *fragments)


def test_an_echoed_value_is_cut(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    (tmp_path / "cfg.yaml").write_text(SIM_TEXT.replace("robot_id: sim", "robot_id: [" + "x, " * 5000 + "]"))
    assert main(["check-config", str(tmp_path / "cfg.yaml")]) == 2
    line = _one_error_line(capsys.readouterr().err, "robot_id: expected a string, got a list ['x', 'x'")
    assert len(line) < 150


def test_an_unexpected_exception_while_loading_is_still_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """A check that misses a hostile value must not end in a traceback: exit 2, one line, marked."""

    def boom(*_args: object) -> None:
        raise RuntimeError("a bug\nwith " + "x" * 10_000)

    (tmp_path / "s.yaml").write_text(SCENARIO, encoding="utf-8")
    with (
        mock.patch("wmr.runtime.config.runtime_config.parse_config", boom),
        mock.patch("wmr.runtime.sim.scenario.parse_scenario", boom),
    ):
        assert main(["check-config", str(SIM_PATH)]) == 2
        _one_error_line(capsys.readouterr().err, "sim.yaml: internal error reading it (RuntimeError: 'a bug")
        assert main(["sim", "--scenario", str(tmp_path / "s.yaml"), "--json"]) == 2
        _one_error_line(capsys.readouterr().err, "s.yaml: internal error reading it (RuntimeError")


# --------------------------------------------------------------------------- item 9: timeouts vs rates


def _config(tmp_path: Path, base: Path, patch: dict[str, Any]) -> Path:
    data = yaml.safe_load(base.read_text(encoding="utf-8"))
    _merge(data, patch)
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    (tmp_path / "tls").mkdir(exist_ok=True)  # robot.yaml's certificates: stand-ins for the check
    for name in ("ca.crt", "robot.crt", "robot.key"):
        (tmp_path / "tls" / name).write_text("placeholder\n")
    return path


def _merge(data: dict[str, Any], patch: dict[str, Any]) -> None:
    for key, value in patch.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            _merge(data[key], value)
        else:
            data[key] = value


def _settings(kind: str, **values: object) -> dict[str, Any]:
    return {"drivers": {kind: {"settings": values}}}


TIMEOUT_CASES: list[tuple[str, Path, dict[str, Any], str, str]] = [
    (
        "touch-5hz",
        SIM_PATH,
        _settings("touch", rate_hz=5),
        "drivers.touch.settings.rate_hz: 5 Hz (period 0.2 s)",
        "safety.touch_timeout_s = 0.1 s",
    ),
    (
        "imu-5hz",
        SIM_PATH,
        _settings("imu", rate_hz=5),
        "drivers.imu.settings.rate_hz: 5 Hz (period 0.2 s)",
        "safety.imu_timeout_s = 0.1 s",
    ),
    (
        "stargazer-0.5hz",
        SIM_PATH,
        _settings("position", rate_hz=0.5),
        "drivers.position.settings.rate_hz: 0.5 Hz (period 2 s)",
        "safety.position_timeout_s = 1 s",
    ),
    (
        "ranges-at-timeout",
        SIM_PATH,
        _settings("ranges", rate_hz=5),
        "drivers.ranges.settings.rate_hz: 5 Hz",
        "safety.ranges_timeout_s = 0.3 s",
    ),
    (
        "drive-timeout-below-period",
        SIM_PATH,
        {"safety": {"drives_timeout_s": 0.001}},
        "loop.rate_hz: 500 Hz (period 0.002 s)",
        "safety.drives_timeout_s = 0.001 s",
    ),
    (
        "loop-slower-than-timeout",
        SIM_PATH,
        {"loop": {"rate_hz": 10}, "telemetry": {"rate_hz": 5}},
        "loop.rate_hz: 10 Hz (period 0.1 s)",
        "safety.drives_timeout_s = 0.05 s",
    ),
    (
        "witmotion-5hz",
        ROBOT_PATH,
        _settings("imu", configure_rate_hz=5),
        "drivers.imu.settings.configure_rate_hz: 5 Hz",
        "safety.imu_timeout_s = 0.1 s",
    ),
    (
        "witmotion-stale",
        ROBOT_PATH,
        _settings("imu", stale_timeout_s=0.008),
        "drivers.imu.settings.configure_rate_hz: 200 Hz",
        "drivers.imu.settings.stale_timeout_s = 0.008 s",
    ),
    (
        "cia402-pdo",
        ROBOT_PATH,
        _settings("drives", pdo_timeout_s=0.003),
        "loop.rate_hz: 500 Hz",
        "drivers.drives.settings.pdo_timeout_s = 0.003 s",
    ),
    (
        "sensorboard",
        ROBOT_PATH,
        _settings("touch", board_timeout_s=0.003),
        "loop.rate_hz: 500 Hz",
        "drivers.touch.settings.board_timeout_s = 0.003 s",
    ),
]


@pytest.mark.parametrize(
    ("base", "patch", "slow", "timeout"), [c[1:] for c in TIMEOUT_CASES], ids=[c[0] for c in TIMEOUT_CASES]
)
def test_a_timeout_shorter_than_two_periods_is_refused_naming_both_keys(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    base: Path,
    patch: dict[str, Any],
    slow: str,
    timeout: str,
) -> None:
    assert main(["check-config", str(_config(tmp_path, base, patch))]) == 2
    _one_error_line(capsys.readouterr().err, slow, f"is too slow for {timeout}", ">= 2 periods")


@pytest.mark.parametrize(
    "patch",
    [
        _settings("imu", rate_hz=20),  # 0.05 s: two periods = imu_timeout_s, exactly
        {"loop": {"rate_hz": 40}, "telemetry": {"rate_hz": 5}},  # 0.025 s: two periods = drives_timeout_s
    ],
    ids=["imu-20hz", "loop-40hz"],
)
def test_two_periods_exactly_are_accepted(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], patch: dict[str, Any]
) -> None:
    assert main(["check-config", str(_config(tmp_path, SIM_PATH, patch))]) == 0, capsys.readouterr().err


@pytest.mark.parametrize("base", [SIM_PATH, ROBOT_PATH], ids=["sim", "robot"])
def test_shipped_configs_pass(tmp_path: Path, capsys: pytest.CaptureFixture[str], base: Path) -> None:
    assert main(["check-config", str(_config(tmp_path, base, {}))]) == 0, capsys.readouterr().err


def test_event_scenario_timeouts_are_checked_at_its_dt(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(SCENARIO + "dt_s: 0.05\nevents:\n  - {kind: touch, at_s: 0.2}\n", encoding="utf-8")
    assert main(["sim", "--scenario", str(path), "--json"]) == 2
    _one_error_line(capsys.readouterr().err, "dt_s: 0.05 s", "safety.drives_timeout_s = 0.05 s")
    path.write_text(SCENARIO + "events:\n  - {kind: touch, at_s: 0.2}\nsafety: {imu_timeout_s: 0.005}\n")
    assert main(["sim", "--scenario", str(path), "--json"]) == 2
    _one_error_line(
        capsys.readouterr().err, "drivers.imu.settings.rate_hz: 200 Hz", "safety.imu_timeout_s = 0.005 s"
    )


@pytest.mark.parametrize("name", list_scenarios())
def test_shipped_scenarios_load(name: str) -> None:
    from wmr.runtime.sim.scenario import load_scenario

    load_scenario(name)
