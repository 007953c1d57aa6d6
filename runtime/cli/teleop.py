"""``wmr teleop ROBOT``: drive a robot from the terminal, through the same authenticated zenoh
connection as ``wmr cmd`` (docs/telemetry.md, velocity commands).

Up/Down: forward speed +/- 0.05 m/s; Left/Right: yaw rate +/- 0.1 rad/s; space: both 0; q or Ctrl-C:
the robot is stopped (a zero velocity and a ``stop`` command), then the program exits. The commanded
twist is sent ten times a second (well inside the robot's dead-man time), with an increasing sequence
number; a status line shows it beside the robot's measured speeds and safety state.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import sys
import termios
import threading
import time
import tty
from typing import Any

from wmr.runtime.cli.arguments import robot_id

V_STEP, W_STEP, SEND_PERIOD_S = 0.05, 0.1, 0.1
_KEYS = {
    b"\x1b[A": (V_STEP, 0.0),
    b"\x1b[B": (-V_STEP, 0.0),
    b"\x1b[D": (0.0, W_STEP),
    b"\x1b[C": (0.0, -W_STEP),
}


def add_parser(sub: Any, add_connection: Any) -> None:
    p = sub.add_parser(
        "teleop",
        help="drive a robot with the arrow keys (velocity commands)",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    p.add_argument("robot", type=robot_id, metavar="ROBOT", help="robot_id (1-64 of A-Z a-z 0-9 - _)")
    add_connection(p)
    p.add_argument("--timeout", type=float, default=3.0, metavar="S", help="connection timeout (default 3)")
    p.set_defaults(func=main_teleop)


class _Measured:
    """The robot's latest state sample, as its subscriber thread saw it."""

    def __init__(self) -> None:
        self.v = self.w = float("nan")
        self.safety = "-"
        self._lock = threading.Lock()

    def on_state(self, sample: Any) -> None:
        try:
            s = json.loads(sample.payload.to_bytes())
            v, w = (
                x if isinstance(x, int | float) else float("nan")
                for x in (s["zeta"]["v_mps"], s["zeta"]["w_radps"])
            )
            with self._lock:  # a null (NaN on the robot) is shown as nan, never as None
                self.v, self.w, self.safety = v, w, str(s["safety"]["state"] or "-")
        except (ValueError, KeyError, TypeError):
            pass

    def line(self) -> str:
        with self._lock:
            return f"v={self.v:+.2f} m/s w={self.w:+.2f} rad/s {self.safety}"


def main_teleop(args: argparse.Namespace) -> int:
    from wmr.runtime.cli.telemetry import connection, reply_line, usage_error
    from wmr.runtime.telemetry.subscriber import (
        TelemetryClientError,
        declare_operator,
        open_client,
        send_command,
    )

    if not sys.stdin.isatty():
        return usage_error("teleop", "needs a terminal (the arrow keys are read from it)")
    conn = connection(args)
    if isinstance(conn, str):
        return usage_error("teleop", conn)
    try:
        session = open_client(
            conn[0], tls_ca=args.tls_ca, tls_cert=args.tls_cert, tls_key=args.tls_key, timeout_s=args.timeout
        )
    except TelemetryClientError as exc:
        print(f"wmr teleop: {exc}", file=sys.stderr)
        return 1
    operator = declare_operator(session, args.robot)  # while it drives: the robot's link_loss_stop watches it
    measured = _Measured()
    sub = session.declare_subscriber(f"wmr/{args.robot}/telemetry/state", measured.on_state)
    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    v = w = 0.0
    seq = time.monotonic_ns()  # increasing across runs of this program too
    answer = ""
    try:
        tty.setcbreak(fd)
        next_send = 0.0
        while True:
            ready, _, _ = select.select([fd], [], [], 0.02)
            key = os.read(fd, 8) if ready else b""
            if key in (b"q", b"\x03"):
                break
            if key == b" ":
                v = w = 0.0
            elif key in _KEYS:
                dv, dw = _KEYS[key]
                v, w = round(v + dv, 3), round(w + dw, 3)
            now = time.monotonic()
            if now >= next_send or key:
                next_send = now + SEND_PERIOD_S
                seq += 1
                out = send_command(
                    session, args.robot, "velocity", json.dumps({"v": v, "w": w, "seq": seq}), 1.0
                )
                answer = "" if out.accepted else f" refused: {out.reason or 'no reason given'}"[:60]
            sys.stdout.write(f"\r\x1b[2Kcommand v={v:+.2f} w={w:+.2f} | robot {measured.line()}{answer}")
            sys.stdout.flush()
    except KeyboardInterrupt:
        pass
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
        # Stop the robot before leaving: a zero twist now, and a controlled stop.
        seq += 1
        send_command(session, args.robot, "velocity", json.dumps({"v": 0.0, "w": 0.0, "seq": seq}), 1.0)
        stop = send_command(session, args.robot, "stop", "", 2.0)
        sys.stdout.write(f"\nwmr teleop: {reply_line(args.robot, 'stop', stop.accepted, stop.reason)}\n")
        sub.undeclare()  # type: ignore[no-untyped-call]
        operator.undeclare()
        session.close()  # type: ignore[no-untyped-call]
    return 0
