"""``wmr telemetry`` (live view, ``--json``, ``--record``, ``--plot``) and ``wmr cmd`` (one command to a robot).

Both are zenoh clients: scouting off, endpoints pinned (default tcp/127.0.0.1:7447, where the
embedded sim config's runtime listens when its telemetry is enabled; tls/127.0.0.1:7447 with
``--tls-ca``). Exit codes: ``wmr telemetry`` 0, 1 when it cannot connect or plot, 2 usage;
``wmr cmd`` 0 accepted, 1 refused or no reply, 2 usage. A usage error is also a file that is not
there (``--plot``, ``--tls-*``, ``cmd ROBOT path FILE``: ``<path>: no such file``) and a robot id
that is not one (1-64 of A-Z a-z 0-9 - _, runtime/cli/arguments.py). ``wmr cmd`` prints the verdict
once: ``sim: stop accepted (controlled stop)``, ``sim: start refused: <why>``. docs/telemetry.md has
examples.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

from wmr.runtime.cli.arguments import existing_file, existing_file_name, file_problem, no_such_file, robot_id
from wmr.runtime.cli.dispatch import run_parser
from wmr.runtime.loop.commands import COMMANDS

if TYPE_CHECKING:
    from wmr.runtime.telemetry.subscriber import FleetSubscriber

REFRESH_S = 0.2  # live view: ~5 Hz on a terminal
PLAIN_REFRESH_S = 1.0  # not a terminal: a block of lines a second


def add_connection(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="zenoh endpoint of a robot or router (repeatable; default tcp/127.0.0.1:7447, tls/... with --tls-ca)",
    )
    p.add_argument(
        "--tls-ca",
        type=existing_file_name,
        default=None,
        metavar="FILE",
        help="CA certificate (PEM): use TLS",
    )
    p.add_argument(
        "--tls-cert",
        type=existing_file_name,
        default=None,
        metavar="FILE",
        help="this operator's/viewer's certificate (PEM)",
    )
    p.add_argument(
        "--tls-key", type=existing_file_name, default=None, metavar="FILE", help="its private key (PEM)"
    )


def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    t = sub.add_parser(
        "telemetry",
        help="watch, record or plot robots' telemetry",
        description="Live view of the robots' telemetry (one line per robot, ~5 Hz), or one JSON line per "
        "sample (--json); --record FILE.mcap writes an MCAP file (Foxglove); --plot FILE.mcap draws one.",
    )
    t.add_argument(
        "--robot",
        type=robot_id,
        default="all",
        metavar="ID",
        help="robot_id to watch (1-64 of A-Z a-z 0-9 - _), or 'all' (default)",
    )
    add_connection(t)
    t.add_argument(
        "--json", action="store_true", help="one JSON line per sample (state and events) on stdout"
    )
    t.add_argument("--record", type=Path, default=None, metavar="OUT.mcap", help="record to an MCAP file")
    t.add_argument(
        "--plot", type=existing_file, default=None, metavar="FILE.mcap", help="plot a recording and exit"
    )
    t.add_argument(
        "--out", type=Path, default=None, metavar="PNG", help="with --plot: figure file (default FILE.png)"
    )
    t.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    t.add_argument("--timeout", type=float, default=3.0, metavar="S", help="connection timeout (default 3)")
    t.set_defaults(func=main_telemetry)
    c = sub.add_parser(
        "cmd",
        help="send one command to a robot",
        description="Query wmr/ROBOT/cmd/COMMAND and print the robot's answer. "
        "Exit 0 accepted, 1 refused or no reply, 2 usage.",
    )
    c.add_argument("robot", type=robot_id, metavar="ROBOT", help="robot_id (1-64 of A-Z a-z 0-9 - _)")
    c.add_argument("cmd_name", metavar="COMMAND", help="|".join(COMMANDS))
    c.add_argument(
        "args",
        nargs="*",
        metavar="ARG",
        help="trajectory KIND [KEY=VALUE ...], gains KEY=VALUE ..., or path FILE (CSV x,y[,v], YAML or JSON)",
    )
    add_connection(c)
    c.add_argument("--timeout", type=float, default=2.0, metavar="S", help="wait for the answer (default 2)")
    c.add_argument("--json", action="store_true", help="print the robot's JSON reply")
    c.set_defaults(func=main_cmd)


def connection(args: argparse.Namespace) -> tuple[list[str], str | None] | str:
    """(endpoints, error): the endpoints to use, or a usage error message."""
    from wmr.runtime.telemetry.subscriber import DEFAULT_CONNECT, DEFAULT_CONNECT_TLS

    tls = args.tls_ca is not None
    if (args.tls_cert is None) != (args.tls_key is None):
        return "--tls-cert and --tls-key go together"
    if args.tls_cert is not None and not tls:
        return "--tls-cert needs --tls-ca (the CA that signed the robot's certificate)"
    for opt in ("tls_ca", "tls_cert", "tls_key"):
        value = getattr(args, opt)
        if value is not None and not Path(value).is_file():
            return f"--{opt.replace('_', '-')}: {no_such_file(value)}"
    endpoints = args.connect or [DEFAULT_CONNECT_TLS if tls else DEFAULT_CONNECT]
    for ep in endpoints:
        proto = ep.split("/", 1)[0]
        if "/" not in ep:
            return f"--connect {ep!r}: expected <protocol>/<address>, e.g. tcp/127.0.0.1:7447"
        if tls and proto not in ("tls", "quic"):
            return f"--connect {ep!r}: with --tls-ca the endpoint must be tls/..."
        if not tls and proto in ("tls", "quic"):
            return f"--connect {ep!r}: a {proto}/ endpoint needs --tls-ca"
    return endpoints, None


class _UsageError(Exception):
    """A command line that cannot be sent (exit 2)."""


def usage_error(prog: str, message: str) -> int:
    print(f"wmr {prog}: {message}", file=sys.stderr)
    return 2


def _command_payload(command: str, args: Sequence[str]) -> str | None:
    if command == "path":
        if len(args) != 1:
            return None
        from wmr.runtime.cli.path_file import PathFileError, path_message

        problem = file_problem(Path(args[0]))
        if problem is not None:
            raise _UsageError(problem)
        try:
            return path_message(Path(args[0]))
        except PathFileError as exc:
            raise _UsageError(str(exc)) from None
    if command == "velocity":
        if len(args) != 2:
            return None
        try:
            v, w = float(args[0]), float(args[1])
        except ValueError:
            return None
        return json.dumps({"v": v, "w": w, "seq": time.monotonic_ns()})  # one sender: increasing
    if command == "trajectory":  # KIND [KEY=VALUE ...]: the robot checks them as its config file
        return " ".join(args) if args and "=" not in args[0] else None
    if command == "gains":
        return " ".join(args) if args and all("=" in a for a in args) else None
    return "" if not args else None


def main_cmd(args: argparse.Namespace) -> int:
    from wmr.runtime.telemetry.subscriber import TelemetryClientError, open_client, send_command

    if args.cmd_name not in COMMANDS:
        return usage_error("cmd", f"unknown command {args.cmd_name!r}; one of {', '.join(COMMANDS)}")
    try:
        payload = _command_payload(args.cmd_name, args.args)
    except _UsageError as exc:
        return usage_error("cmd", str(exc))
    if payload is None:
        usage = {
            "trajectory": "trajectory KIND [KEY=VALUE ...]",
            "gains": "gains KEY=VALUE [KEY=VALUE ...]",
            "path": "path FILE",
        }
        return usage_error("cmd", f"usage: wmr cmd ROBOT {usage.get(args.cmd_name, args.cmd_name)}")
    if not (args.timeout > 0):
        return usage_error("cmd", "--timeout must be > 0")
    conn = connection(args)
    if isinstance(conn, str):
        return usage_error("cmd", conn)
    endpoints, _ = conn
    try:
        session = open_client(
            endpoints,
            tls_ca=args.tls_ca,
            tls_cert=args.tls_cert,
            tls_key=args.tls_key,
            timeout_s=args.timeout,
        )
    except TelemetryClientError as exc:
        print(f"wmr cmd: {exc}", file=sys.stderr)
        return 1
    try:
        outcome = send_command(session, args.robot, args.cmd_name, payload, args.timeout)
    finally:
        session.close()  # type: ignore[no-untyped-call]
    if args.json and outcome.reply is not None:
        print(json.dumps(outcome.reply))
    else:
        print(reply_line(args.robot, args.cmd_name, outcome.accepted, outcome.reason))
    return 0 if outcome.accepted else 1


def reply_line(robot: str, command: str, accepted: bool, reason: str) -> str:
    """``sim: stop accepted (controlled stop)``, ``sim: start refused: <why>``: the verdict once."""
    reason = reason.strip()
    if accepted:
        return f"{robot}: {command} accepted" + (f" ({reason})" if reason and reason != "accepted" else "")
    return f"{robot}: {command} refused: {reason or 'no reason given'}"


def _plot(args: argparse.Namespace) -> int:
    from wmr.runtime.telemetry.subscriber import plot_recording

    problem = file_problem(args.plot)
    if problem is not None:
        return usage_error("telemetry", f"--plot: {problem}")
    try:
        out = plot_recording(args.plot, args.out)
    except (ValueError, RuntimeError) as exc:
        print(f"wmr telemetry: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # a corrupt or foreign MCAP file
        print(f"wmr telemetry: cannot read {args.plot}: {exc!r}", file=sys.stderr)
        return 1
    print(f"wrote {out}")
    return 0


def main_telemetry(args: argparse.Namespace) -> int:
    if args.plot is not None:
        if args.record is not None:
            return usage_error("telemetry", "--plot reads a recording; it does not go with --record")
        return _plot(args)
    if args.out is not None:
        return usage_error("telemetry", "--out goes with --plot")
    if args.duration is not None and not (args.duration > 0):
        return usage_error("telemetry", "--duration must be > 0")
    conn = connection(args)
    if isinstance(conn, str):
        return usage_error("telemetry", conn)
    endpoints, _ = conn
    from wmr.runtime.telemetry.subscriber import FleetSubscriber, TelemetryClientError

    sub = FleetSubscriber(
        endpoints,
        args.robot,
        tls_ca=args.tls_ca,
        tls_cert=args.tls_cert,
        tls_key=args.tls_key,
        timeout_s=args.timeout,
        kinds=("odom", "scene") if args.record is not None else (),  # the recording's Foxglove channels
    )
    try:
        sub.open()
    except TelemetryClientError as exc:
        print(f"wmr telemetry: {exc}", file=sys.stderr)
        return 1
    stop = False

    def on_signal(signum: int, frame: FrameType | None) -> None:
        nonlocal stop
        stop = True

    previous = signal.signal(signal.SIGTERM, on_signal)
    try:
        return _watch(sub, args, lambda: stop)
    except KeyboardInterrupt:
        return 0
    finally:
        signal.signal(signal.SIGTERM, previous)
        sub.close()


def _watch(sub: FleetSubscriber, args: argparse.Namespace, stopped: Callable[[], bool]) -> int:
    from wmr.runtime.telemetry.subscriber import McapRecorder, RobotView, format_line

    recorder = McapRecorder(args.record, fleet=sub.sel == "*") if args.record is not None else None
    views: dict[str, RobotView] = {}
    tty = sys.stdout.isatty() and not args.json
    refresh = REFRESH_S if tty else PLAIN_REFRESH_S
    drawn = 0
    t_end = time.monotonic() + args.duration if args.duration is not None else float("inf")
    next_draw = time.monotonic() + refresh
    try:
        for rec in sub.query_status(timeout_s=min(1.0, args.timeout)):
            if recorder is not None:
                recorder.write(rec)
            if args.json:
                print(rec.payload.decode(), flush=True)
        while not stopped():
            now = time.monotonic()
            if now >= t_end:
                break
            for rec in sub.drain(timeout_s=min(0.05, max(0.0, t_end - now))):
                v = views.get(rec.robot)
                if v is None:
                    v = views[rec.robot] = RobotView(rec.robot)
                if rec.kind in ("alive", "gone"):
                    v.alive = rec.kind == "alive"
                    continue
                if recorder is not None:
                    recorder.write(rec)
                if args.json:
                    print(rec.payload.decode(), flush=True)
                try:
                    payload = json.loads(rec.payload)
                except ValueError:
                    continue
                if rec.kind == "state" and isinstance(payload, dict):
                    v.add_state(payload, rec.mono_ns)
                elif rec.kind == "events" and isinstance(payload, dict):
                    v.last_event = f"{payload.get('level') or '-'}:{payload.get('event') or '-'}"
            if args.json or now < next_draw:
                continue
            next_draw = now + refresh
            lines = [format_line(views[r]) for r in sorted(views)] or [
                f"waiting for robots ({sub.robot}) on {', '.join(sub.connect)} ..."
            ]
            if tty:
                out = ("\x1b[F" * drawn) + "".join("\x1b[2K" + line + "\n" for line in lines)
                drawn = len(lines)
                sys.stdout.write(out)
            else:
                sys.stdout.write("".join(line + "\n" for line in lines))
            sys.stdout.flush()
    finally:
        if recorder is not None:
            recorder.close()
            print(f"recorded {recorder.messages} messages to {recorder.path}", file=sys.stderr)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="wmr", description="wmr telemetry and commands over zenoh")
    sub = parser.add_subparsers(dest="command_name", metavar="COMMAND")
    add_parsers(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Standalone entry (``python -m wmr.runtime.cli.telemetry telemetry|cmd ...``); usage errors return 2."""
    return run_parser(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
