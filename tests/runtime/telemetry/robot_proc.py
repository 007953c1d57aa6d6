"""A robot's telemetry node in a process of its own, for the security tests (not a test module).

``python robot_proc.py ROBOT_ID TELEMETRY_JSON BOX_LOG``: parses TELEMETRY_JSON as the ``telemetry``
config section, opens the node, runs a stand-in loop that accepts every command and appends each one
it took from the CommandBox to BOX_LOG (one JSON line), publishes a state sample at 50 Hz, prints
``READY`` on stderr, and closes everything on SIGTERM. zenoh's own log goes to stdout when RUST_LOG
is set (the node calls ``zenoh.try_init_log_from_env()``): that is where access-control refusals show.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from pathlib import Path
from types import FrameType

from wmr.runtime.config.tools import Section
from wmr.runtime.loop.commands import CommandBox
from wmr.runtime.telemetry.config import parse_telemetry
from wmr.runtime.telemetry.publisher import TelemetryNode
from wmr.runtime.telemetry.schema import state_sample


def main() -> int:
    robot_id, section, box_log = sys.argv[1], json.loads(sys.argv[2]), Path(sys.argv[3])
    cfg = parse_telemetry(Section(section, "telemetry"))
    box = CommandBox()
    stop = threading.Event()

    def on_term(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_term)
    node = TelemetryNode(cfg, robot_id, box, lambda: {"safety": {"state": "ok", "reasons": []}})
    node.open()
    try:
        print("READY", file=sys.stderr, flush=True)
        tick = 0
        with box_log.open("a", encoding="utf-8") as log:
            while not stop.is_set():
                items, _estop = box.take()
                for c in items:
                    log.write(json.dumps({"name": c.name, "args": c.args, "source": c.source}) + "\n")
                    log.flush()
                    box.answer(c.token, True, f"{c.name} applied")
                tick += 1
                node.offer_state(
                    state_sample(
                        robot=robot_id,
                        t_s=tick / 50,
                        tick=tick,
                        x=0.0,
                        y=0.0,
                        yaw=0.0,
                        x_d=0.0,
                        y_d=0.0,
                        phi_d=0.0,
                        v_d=0.0,
                        w_d=0.0,
                        x_e=0.0,
                        y_e=0.0,
                        phi_e=0.0,
                        v=0.0,
                        w=0.0,
                        v_c=0.0,
                        w_c=0.0,
                        tau_cmd_r=0.0,
                        tau_cmd_l=0.0,
                        tau_r=0.0,
                        tau_l=0.0,
                    )
                )
                time.sleep(0.02)
    finally:
        node.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
