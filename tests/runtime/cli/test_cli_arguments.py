"""Every `wmr` command that reads a file says `<path>: no such file` and exits 2 when it is not there;
every command that takes a robot id refuses a malformed one (exit 2, naming the allowed form)."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest
from wmr.runtime.cli import arguments
from wmr.runtime.cli.main import build_parser, main

KEPT = Path(__file__).resolve().parents[2] / "data" / "emulated-2s.mcap"
MISSING = "{missing}"

#: Every command line that names an input file, with ``{missing}`` where the file goes.
FILE_COMMANDS: list[list[str]] = [
    ["decode", "stargazer", MISSING],
    ["decode", "imu", MISSING],
    ["decode", "can", MISSING],
    ["decode", "can", str(KEPT), "--dbc", MISSING],
    ["replay", MISSING],
    ["replay", str(KEPT), "--config", MISSING],
    ["export-can", MISSING, "out.log"],
    ["telemetry", "--plot", MISSING],
    ["cmd", "sim", "path", MISSING],
    *(
        [*command, option, MISSING]  # the zenoh clients' certificates
        for command in (["telemetry"], ["cmd", "sim", "stop"], ["teleop", "sim"], ["foxglove"])
        for option in ("--tls-ca", "--tls-cert", "--tls-key")
    ),
    ["check-config", MISSING],
    ["sim", "--scenario", MISSING],
    ["run", "--config", MISSING, "--duration", "0.1"],
    ["certs", "certs-out", "--config", MISSING],
]

#: Options that name a file the command writes (not read: no need for it to exist).
OUTPUTS = {("run", "record"), ("telemetry", "record"), ("telemetry", "out"), ("replay", "record_out")}
#: How a positional or option says it reads a file.
_INPUT_METAVARS = ("FILE", "OTHER.yaml", "FILE.mcap")


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    actions = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(actions[0].choices)


def _flag(action: argparse.Action) -> str:
    return action.option_strings[-1] if action.option_strings else action.dest


def test_the_loop_covers_every_input_file_argument() -> None:
    """Each argument that reads a file is checked (its type is one of runtime/cli/arguments.py's) and
    is in FILE_COMMANDS: a new one fails here until it is both."""
    checked = {arguments.existing_file, arguments.existing_file_name, arguments.existing_path}
    seen = 0
    for name, parser in _subparsers().items():
        for action in parser._actions:
            metavar = str(action.metavar or "")
            reads = action.type in checked or (
                (action.dest == "file" or metavar.split("|")[0] in _INPUT_METAVARS)
                and (name, action.dest) not in OUTPUTS
            )
            if not reads:
                continue
            seen += 1
            assert action.type in checked or action.type is arguments.scenario, f"wmr {name} {_flag(action)}"
            flag = _flag(action)
            positional = not action.option_strings
            assert any(argv[0] == name and (positional or flag in argv) for argv in FILE_COMMANDS), (
                f"wmr {name} {flag} is not in FILE_COMMANDS"
            )
    assert seen > 15  # the walk found them (``cmd ROBOT path FILE`` is a command's ARG: in the table)


@pytest.mark.parametrize("argv", FILE_COMMANDS, ids=lambda a: " ".join(a))
def test_a_missing_file_is_exit_2_with_its_name(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # certs DIR, export-can OUT: written nowhere that matters
    missing = tmp_path / ("nope.yaml" if argv[0] in ("sim", "run", "check-config", "certs") else "nope.bin")
    code = main([str(missing) if a == MISSING else a for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert f"{missing}: no such file" in err
    assert "Traceback" not in err
    assert not (tmp_path / "certs-out").exists() and not (tmp_path / "out.log").exists()


def test_a_directory_is_not_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check-config", str(tmp_path)]) == 2
    assert f"{tmp_path}: is a directory, not a file" in capsys.readouterr().err


def test_a_scenario_name_is_not_a_file(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "--scenario", "no-such-scenario"]) == 2  # a name: the shipped ones are listed
    assert "wmr sim --list" in capsys.readouterr().err


# ------------------------------------------------------------------ robot ids

ROBOT_COMMANDS: list[list[str]] = [
    ["telemetry", "--robot", "{id}", "--duration", "0.1"],
    ["cmd", "{id}", "stop", "--timeout", "0.1"],
    ["teleop", "{id}"],
    ["foxglove", "--robot", "{id}", "--duration", "0.1"],
    ["certs", "certs-out", "--robot-id", "{id}"],
]


@pytest.mark.parametrize("argv", ROBOT_COMMANDS, ids=lambda a: a[0])
@pytest.mark.parametrize("bad", ["bad id!", "", "x" * 65, "r1/cmd", "*", "r.1"])
def test_a_malformed_robot_id_is_exit_2_naming_the_form(
    argv: list[str],
    bad: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    code = main([a.replace("{id}", bad) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert f"{bad!r} is not a robot id: expected 1-64 characters of A-Z a-z 0-9 - _" in err
    assert not (tmp_path / "certs-out").exists()


@pytest.mark.parametrize("good", ["all", "r1", "wmr-1", "Robot_7", "x" * 64])
def test_a_robot_id_is_what_a_configuration_allows(good: str) -> None:
    parser = build_parser()
    assert parser.parse_args(["telemetry", "--robot", good]).robot == good
    assert parser.parse_args(["cmd", good, "stop"]).robot == good
    assert parser.parse_args(["teleop", good]).robot == good
    assert arguments.robot_id_problem(good) is None


def test_the_robot_id_validator_is_an_argparse_type() -> None:
    """For other commands (wmr foxglove): ``type=robot_id`` on their own parser."""
    p = argparse.ArgumentParser(prog="x", exit_on_error=False)
    p.add_argument("robot", type=arguments.robot_id)
    assert p.parse_args(["r1"]).robot == "r1"
    with pytest.raises(argparse.ArgumentError, match="is not a robot id"):
        p.parse_args(["bad id!"])
