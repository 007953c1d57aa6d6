"""The ``wmr`` command: one entry point, a subcommand per job. Exit codes: 0 ok, 1 runtime failure, 2 usage/config."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from wmr.runtime.cli import certs as certs_cli
from wmr.runtime.cli import decode as decode_cli
from wmr.runtime.cli import foxglove as foxglove_cli
from wmr.runtime.cli import replay as replay_cli
from wmr.runtime.cli import run as run_cli
from wmr.runtime.cli import sim as sim_cli
from wmr.runtime.cli import telemetry as telemetry_cli
from wmr.runtime.cli import teleop as teleop_cli
from wmr.runtime.cli.dispatch import run_parser


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wmr", description="wmr-runtime: ESO-ASMC trajectory tracking for a skidding, slipping robot"
    )
    from wmr.runtime import __version__

    parser.add_argument("--version", action="version", version=f"wmr-runtime {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    run_cli.add_parsers(sub)
    sim_cli.add_parser(sub)
    decode_cli.add_parser(sub)
    telemetry_cli.add_parsers(sub)
    teleop_cli.add_parser(sub, telemetry_cli.add_connection)
    foxglove_cli.add_parser(sub, telemetry_cli.add_connection)
    replay_cli.add_parsers(sub)  # replay, export-can
    certs_cli.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    return run_parser(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
