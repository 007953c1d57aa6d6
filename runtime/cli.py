"""The ``wmr`` command: one entry point, a subcommand per job. Exit codes: 0 ok, 1 runtime failure, 2 usage/config."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from runtime import certs_cli, decode_cli, replay_cli, run_cli, sim_cli, telemetry_cli


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wmr", description="wmr-runtime: ESO-ASMC trajectory tracking for a skidding, slipping robot"
    )
    from runtime import __version__

    parser.add_argument("--version", action="version", version=f"wmr-runtime {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    run_cli.add_parsers(sub)
    sim_cli.add_parser(sub)
    decode_cli.add_parser(sub)
    telemetry_cli.add_parsers(sub)
    replay_cli.add_parsers(sub)  # replay, export-can
    certs_cli.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    return run_parser(build_parser(), argv)


def run_parser(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> int:
    """Parse and run a subcommand; usage errors are exit code 2, Ctrl-C 130, a closed pipe 0."""
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else 2
    if not hasattr(args, "func"):
        parser.print_help(sys.stderr)
        return 2
    args.owns_process = argv is None  # the command line of this process (`wmr`, python -m), not a caller
    try:
        code: int = args.func(args)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0
    return code


if __name__ == "__main__":
    sys.exit(main())
