"""Arguments several ``wmr`` subcommands take, checked alike: argparse ``type=`` functions.

A value they refuse is a usage error: argparse prints the usage and ``wmr <command>: error: argument
<name>: <why>`` and the command exits 2 (runtime/cli/dispatch.py). ``robot_id`` is a robot's id
(``wmr cmd ROBOT``, ``wmr teleop ROBOT``, ``wmr telemetry --robot``: ``all`` is one too, ``wmr foxglove``);
``existing_file`` an input file (``<path>: no such file``), ``existing_path`` a file or a directory,
``scenario`` a scenario file or a shipped scenario's name.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from wmr.runtime.config.runtime_config import ROBOT_ID

#: What a robot id is, said in every refusal (the configuration's ``robot_id``: a zenoh key chunk).
ROBOT_ID_FORM = "1-64 characters of A-Z a-z 0-9 - _"


def no_such_file(path: Path | str) -> str:
    """The one message for an input file that is not there."""
    return f"{path}: no such file"


def file_problem(path: Path) -> str | None:
    """Why ``path`` cannot be read as an input file (no such file, a directory), or None: a device
    or a pipe is left to its reader (which bounds what it reads)."""
    if not path.exists():
        return no_such_file(path)
    if path.is_dir():
        return f"{path}: is a directory, not a file"
    return None


def existing_file(text: str) -> Path:
    """An input file that exists (``type=existing_file``)."""
    path = Path(text)
    problem = file_problem(path)
    if problem is not None:
        raise argparse.ArgumentTypeError(problem)
    return path


def existing_file_name(text: str) -> str:
    """An input file that exists, kept as the text given (``--tls-ca FILE``: zenoh takes a string)."""
    existing_file(text)
    return text


def existing_path(text: str) -> Path:
    """An input file or directory that exists (``wmr replay FILE|DIR``)."""
    path = Path(text)
    if not path.exists():
        raise argparse.ArgumentTypeError(no_such_file(path))
    return path


def scenario(text: str) -> str:
    """``wmr sim --scenario FILE|NAME``: a ``.yaml`` / ``.yml`` or a path must be an existing file."""
    path = Path(text)
    if (path.suffix in (".yaml", ".yml") or "/" in text) and not path.exists():
        raise argparse.ArgumentTypeError(no_such_file(path))
    return text


def robot_id_problem(text: str) -> str | None:
    """Why ``text`` is not a robot id, or None."""
    if ROBOT_ID.fullmatch(text):
        return None
    return f"{text!r} is not a robot id: expected {ROBOT_ID_FORM}"


def robot_id(text: str) -> str:
    """A robot's id (``type=robot_id``): what a configuration's ``robot_id`` may be."""
    problem = robot_id_problem(text)
    if problem is not None:
        raise argparse.ArgumentTypeError(problem)
    return text
