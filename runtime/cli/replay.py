"""``wmr replay`` and ``wmr export-can`` (docs/replay.md); ``python -m wmr.runtime.cli.replay --make-test-data``.

``wmr replay FILE``: the recording's inputs through the real decoders and the whole stack at the
recorded ticks; exit 0 when every output is identical bit for bit, 1 when something diverged (the
first divergence is printed: tick, channel, expected, actual), 2 for a usage error or a file that
cannot be read (truncated, corrupted, not a recording: the message says what and where).
``--config OTHER.yaml``: the same inputs through other gains or another controller (open loop): the
first divergence, the largest and RMS torque difference, the safety decisions that changed.
``FILE`` may also be a capture directory (``manifest.yaml``, a ``candump -l`` log, serial captures:
runtime/record/capture.py): replayed by its timestamps, with nothing to compare against.

``wmr export-can FILE OUT.log``: the CAN frames the drivers received, in ``candump -L`` form, for
can-utils' ``canplayer``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from wmr.runtime.cli.arguments import existing_file, existing_path
from wmr.runtime.cli.dispatch import add_path_option

if TYPE_CHECKING:
    from wmr.runtime.record.compare import ReplayResult

# runtime/cli/replay.py -> the checkout (the file is a test fixture of the source tree, not installed)
DEFAULT_TEST_DATA = Path(__file__).resolve().parents[2] / "tests" / "data" / "emulated-2s.mcap"


# argparse declarations: alike in shape to the other subcommands', not shared logic.
def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    r = sub.add_parser(
        "replay",
        help="replay a recording through the control stack and compare every output",
        description=(
            "Feed a recording's inputs (wmr run --record) to the real decoders and the whole control stack "
            "at their recorded ticks and compare every output bit for bit. Exit 0 identical, 1 diverged, "
            "2 usage error or unreadable file."
        ),
    )
    r.add_argument("file", type=existing_path, metavar="FILE", help="recording (.mcap) or capture directory")
    add_path_option(
        r,
        "--config",
        "OTHER.yaml",
        "replay through this configuration's gains / controller instead (open loop)",
        exists=True,
    )
    r.add_argument(
        "--realtime", action="store_true", help="at the recorded pace instead of as fast as possible"
    )
    r.add_argument(
        "--partial", action="store_true", help="replay a recording that was not closed (power loss)"
    )
    r.add_argument("--json", action="store_true", help="the result as one JSON object")
    r.add_argument("--log", action="store_true", help="also print the runtime's log lines from the replay")
    add_path_option(
        r,
        "--record-out",
        "OUT.mcap",
        "capture directories: record the replay as a wmr recording (a baseline for wmr replay)",
    )
    r.set_defaults(func=main_replay)
    e = sub.add_parser(
        "export-can",
        help="write a recording's CAN frames as a candump -L log (canplayer)",
        description="Write the CAN frames the drivers received (and, with --tx, sent) in candump -L form.",
    )
    e.add_argument("file", type=existing_file, metavar="FILE", help="recording (.mcap)")
    e.add_argument("out", type=Path, metavar="OUT.log", help="candump log to write ('-': stdout)")
    e.add_argument(
        "--stream", action="append", default=None, metavar="KEY", help="only this CAN stream (repeatable)"
    )
    e.add_argument("--tx", action="store_true", help="also the frames the runtime sent")
    e.add_argument(
        "--channel", default=None, metavar="NAME", help="interface name to write (default: recorded)"
    )
    e.set_defaults(func=main_export_can)


def _err(text: str) -> int:
    print(f"wmr: {text}", file=sys.stderr)
    return 2


def main_replay(args: argparse.Namespace) -> int:
    from wmr.runtime.record.reader import read_recording
    from wmr.runtime.record.recording import RecordingError
    from wmr.runtime.record.replay import Replayer
    from wmr.runtime.record.replay_config import ReplayConfigError, replay_config

    path: Path = args.file
    if path.is_dir():
        from wmr.runtime.record.capture import CaptureError, replay_capture

        try:
            return replay_capture(
                path, other=args.config, realtime=args.realtime, as_json=args.json, record_out=args.record_out
            )
        except CaptureError as exc:
            return _err(str(exc))
    if args.record_out is not None:
        return _err("--record-out is for capture directories (a recording replays as it is)")
    if args.config is not None and not args.config.is_file():
        return _err(f"--config {args.config}: no such file")
    try:
        rec = read_recording(path, partial=args.partial)
        cfg = replay_config(rec, args.config)
        result = Replayer(rec, cfg, other_config=args.config is not None).run(realtime=args.realtime)
    except (RecordingError, ReplayConfigError) as exc:
        return _err(str(exc))
    if args.json:
        print(json.dumps(result.as_dict()))
    else:
        print_result(result)
    if args.log:
        for line in result.logs:
            print(f"  log: {line}", file=sys.stderr)
    return 0 if result.identical else 1


def print_result(r: ReplayResult, out: Any = None) -> None:
    """The replay's result for a person: IDENTICAL, NOTHING COMPARED or DIVERGED (where, what)."""
    from wmr.runtime.record import format as rf

    out = out if out is not None else sys.stdout
    w = out.write
    speed = f"{r.speed:.1f}x real time" if math.isfinite(r.speed) else "instant"
    w(
        f"replay {r.path}: {r.ticks_replayed} of {r.ticks_recorded} ticks, {r.recorded_s:.3f} s recorded, "
        f"loop {r.loop_wall_s:.3f} s ({speed}), total {r.wall_s:.3f} s\n"
    )
    for n in r.notes:
        w(f"  note: {n}\n")
    if r.identical:
        w(f"  IDENTICAL: every output of {r.compared_ticks} ticks bit for bit ({r.compared_outputs})\n")
        return
    f = r.first
    if f is None:  # nothing diverged because nothing was compared
        w(
            f"  NOTHING COMPARED: the recording holds no complete tick to compare ({r.ticks_recorded} "
            "recorded, none with all of its inputs): not a pass\n"
        )
        return
    w(
        f"  DIVERGED at {rf.seg_text(f.seg)} on {f.channel}\n    expected {f.expected}\n    actual   {f.actual}\n"
    )
    w("  mismatches: " + ", ".join(f"{k} {v}" for k, v in sorted(r.mismatches.items())) + "\n")
    if r.other_config or r.max_dtau_nm > 0:
        w(f"  torque difference: max {r.max_dtau_nm:.6g} N m, RMS {r.rms_dtau_nm:.6g} N m\n")
        if r.state_changes:
            t0 = r.state_changes[0]
            w(
                f"  safety state changed on {len(r.state_changes)} ticks; first at tick {t0[0]}: recorded "
                f"{t0[1]}, now {t0[2]}\n"
            )
        else:
            w("  safety decisions: unchanged\n")


def main_export_can(args: argparse.Namespace) -> int:
    from wmr.runtime.record.export import export_can
    from wmr.runtime.record.reader import read_recording
    from wmr.runtime.record.recording import RecordingError

    try:
        rec = read_recording(args.file)
    except RecordingError as exc:
        return _err(str(exc))
    try:
        out = sys.stdout if str(args.out) == "-" else args.out.open("w", encoding="utf-8")
    except OSError as exc:
        return _err(f"{args.out}: {exc.strerror or exc}")
    try:
        n, streams = export_can(rec, out, streams=args.stream, tx=args.tx, channel=args.channel)
    except ValueError as exc:
        return _err(str(exc))
    finally:
        if out is not sys.stdout:
            out.close()
    print(
        f"wmr export-can: {n} frames from {', '.join(streams) or 'no stream'} -> {args.out}", file=sys.stderr
    )
    return 0


def make_test_data(out: Path, duration_s: float) -> int:
    """Record the emulated robot (configs/sim.yaml, sim.devices: emulated) for ``duration_s`` of motion."""
    import dataclasses

    from wmr.runtime.config.runtime_config import emulated_devices, load_config
    from wmr.runtime.loop.runtime import Runtime
    from wmr.runtime.loop.sdnotify import SdNotifier
    from wmr.runtime.record.recorder import start_recording
    from wmr.runtime.telemetry.config import TelemetryConfig

    cfg = load_config()
    assert cfg.sim is not None
    # Telemetry off: nothing of it reaches the outputs, and a test machine needs no open port.
    cfg = dataclasses.replace(emulated_devices(cfg), telemetry=TelemetryConfig())
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = start_recording(out, cfg)
    rt = Runtime(cfg, rec.ports(notifier=SdNotifier(None)))
    s = rt.run(duration_s)
    summary = rec.close(s.reason)
    print(f"{summary.text()} ({s.reason})")
    return 0 if not summary.error and not summary.dropped else 1


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m wmr.runtime.cli.replay", description=__doc__)
    p.add_argument("--make-test-data", nargs="?", const=DEFAULT_TEST_DATA, type=Path, metavar="OUT")
    p.add_argument("--duration", type=float, default=2.0, metavar="S", help="seconds of motion (default 2)")
    args = p.parse_args(argv)
    if args.make_test_data is None:
        p.print_help()
        return 2
    return make_test_data(args.make_test_data, args.duration)


if __name__ == "__main__":
    sys.exit(main())
