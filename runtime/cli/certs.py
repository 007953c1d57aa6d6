"""``wmr certs DIR``: a CA, the robot's certificate and its operators' and viewers' (runtime/telemetry/certs.py).

Exit 0 with one line naming the files written, 2 when nothing was written (a file is already there
and ``--force`` was not given, a bad name, a directory that cannot be written).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path, PurePath
from typing import Any

from wmr.runtime.cli.arguments import robot_id
from wmr.runtime.cli.dispatch import add_path_option


# argparse declarations: alike in shape to the other subcommands', not shared logic.
def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "certs",
        help="make a CA and the TLS certificates of the robot, its operators and viewers",
        description=(
            "Write a CA (ca.crt, ca.key), the robot's certificate (robot.crt, robot.key; CN = robot_id) and "
            "one client certificate per operator and viewer (<CN>.crt, <CN>.key) into DIR: by default the "
            "names configs/robot.yaml expects (`wmr certs configs/tls`), with --config those of that file. "
            "Existing files are not overwritten without --force; keys are written mode 0600."
        ),
    )
    p.add_argument("dir", type=Path, metavar="DIR", help="where to write them (created if missing)")
    add_path_option(
        p,
        "--config",
        "FILE",
        "take robot_id, the access-control lists and the tls file names from this configuration",
        exists=True,
    )
    p.add_argument(
        "--robot-id",
        type=robot_id,
        default=None,
        metavar="ID",
        help="the robot's common name (default wmr-1)",
    )
    p.add_argument(
        "--operator", action="append", default=None, metavar="CN", help="an operator's CN (repeatable)"
    )
    p.add_argument("--viewer", action="append", default=None, metavar="CN", help="a viewer's CN (repeatable)")
    p.add_argument(
        "--san",
        action="append",
        default=None,
        metavar="DNS:NAME|IP:ADDR",
        help="a name the operators reach the robot by (repeatable; default: ID, ID.local, localhost, 127.0.0.1)",
    )
    p.add_argument("--days", type=int, default=365, metavar="N", help="validity of the certificates (365)")
    p.add_argument("--force", action="store_true", help="replace existing keys and certificates")
    p.set_defaults(func=main_certs)


def _section(data: dict[str, Any], key: str) -> dict[str, Any]:
    value = data.get(key)
    return value if isinstance(value, dict) else {}


def _from_config(path: Path) -> dict[str, Any]:
    """The names a configuration file expects; ConfigError when it cannot be read."""
    from wmr.runtime.config.tools import ConfigError, load_yaml_file

    data = load_yaml_file(path)
    if not isinstance(data, dict):
        raise ConfigError(str(path), "expected a mapping of sections")
    out: dict[str, Any] = {}
    if isinstance(data.get("robot_id"), str):
        out["robot_id"] = data["robot_id"]
    tel = _section(data, "telemetry")
    acl = _section(tel, "access_control")
    for key in ("operators", "viewers"):
        names = acl.get(key)
        if isinstance(names, list) and all(isinstance(n, str) for n in names):
            out[key] = tuple(names)
    tls = _section(tel, "tls")
    for key in ("ca_file", "cert_file", "key_file"):
        if isinstance(tls.get(key), str) and tls[key]:
            out[key] = PurePath(tls[key]).name  # written into DIR: point the config's folder at it
    return out


def main_certs(args: argparse.Namespace) -> int:
    from wmr.runtime.config.tools import ConfigError
    from wmr.runtime.telemetry.certs import CertsError, CertsPlan, make_certs

    fields: dict[str, Any] = {}
    if args.config is not None:
        try:
            fields = _from_config(args.config)
        except ConfigError as exc:
            print(f"wmr: certs: {exc}", file=sys.stderr)
            return 2
    if args.robot_id is not None:
        fields["robot_id"] = args.robot_id
    if args.operator is not None:
        fields["operators"] = tuple(args.operator)
    if args.viewer is not None:
        fields["viewers"] = tuple(args.viewer)
    if args.san is not None:
        fields["robot_san"] = tuple(args.san)
    fields["days"] = args.days
    try:
        result = make_certs(args.dir, CertsPlan(**fields), force=args.force)
    except CertsError as exc:
        print(f"wmr: certs: {exc}", file=sys.stderr)
        return 2
    print(result.text())
    return 0
