"""Run one parsed subcommand: the exit-code conventions every ``wmr`` entry point shares."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from wmr.runtime.cli.arguments import existing_file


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


def add_path_option(
    parser: argparse.ArgumentParser, flag: str, metavar: str, help: str, *, exists: bool = False
) -> None:
    """An optional path argument (``flag METAVAR``; None when not given); ``exists``: an input file,
    a usage error (``<path>: no such file``, exit 2) when it is not there."""
    parser.add_argument(
        flag, type=existing_file if exists else Path, default=None, metavar=metavar, help=help
    )
