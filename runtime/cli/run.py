"""``wmr run`` (the loop process) and ``wmr check-config``."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import traceback
from pathlib import Path

from wmr.drivers.errors import DriverError
from wmr.runtime.cli.arguments import existing_file
from wmr.runtime.cli.dispatch import add_path_option
from wmr.runtime.config.runtime_config import RuntimeConfig, default_config_path, load_config
from wmr.runtime.config.tools import ConfigError
from wmr.runtime.log import RecordHandler, log
from wmr.runtime.loop.locks import LockError, lock_runtime
from wmr.runtime.loop.runtime import RunSummary, Runtime, StartupError, status_stream_for_terminal
from wmr.runtime.loop.stop_signals import StopSignals
from wmr.runtime.loop.timing import budget_verdict
from wmr.runtime.ports import robot_ports


# argparse declarations: alike in shape to the other subcommands', not shared logic.
def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "run",
        help="run the real-time loop (default: the simulated robot)",
        description="Run the fixed-rate control loop with the configured drivers.",
    )
    add_path_option(
        p,
        "--config",
        "FILE",
        f"runtime configuration (default: the embedded {default_config_path().name})",
        exists=True,
    )
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds of motion")
    p.add_argument("--json", action="store_true", help="print the end-of-run summary as JSON")
    p.add_argument("--no-status", action="store_true", help="no live status line on the terminal")
    add_path_option(
        p,
        "--record",
        "FILE",
        "record every driver input and every tick's outputs to FILE (MCAP; docs/replay.md)",
    )
    p.set_defaults(func=main_run)
    c = sub.add_parser(
        "check-config",
        help="validate a runtime configuration file and exit",
        description="Exit 0 when FILE is a valid configuration, 2 with the key path when not.",
    )
    c.add_argument("file", type=existing_file, metavar="FILE")
    c.set_defaults(func=main_check_config)


def _load(path: Path | None) -> RuntimeConfig | None:
    try:
        return load_config(path)
    except ConfigError as exc:
        print(f"wmr: configuration error: {exc}", file=sys.stderr)
        return None


def main_check_config(args: argparse.Namespace) -> int:
    cfg = _load(args.file)
    if cfg is None:
        return 2
    s = cfg.summary()
    drivers = ", ".join(f"{k}={v}" for k, v in s["drivers"].items())  # type: ignore[attr-defined]
    print(
        f"{args.file}: OK (robot {cfg.robot_id}, {cfg.loop.rate_hz:g} Hz, {cfg.controller.kind}, drivers {drivers})"
    )
    return 0


def summary_dict(cfg: RuntimeConfig, s: RunSummary) -> dict[str, object]:
    return {
        "config": cfg.summary(),
        "reason": s.reason,
        "ticks": s.ticks,
        "duration_s": round(s.duration_s, 3),
        "tracking": s.metrics.as_dict() if s.metrics is not None else None,
        "steady_state": s.steady.as_dict() if s.steady is not None else None,
        "estimation_rms_m": s.estimation_rms_m,
        "loop": s.stats.summary(),
        "budget": budget_verdict(s.stats, cfg.loop.rate_hz).as_dict(),
        "invalid_commands": s.invalid_commands,
        "limited_ticks": s.limited_ticks,
        "safety": s.safety,
        "realtime": [{"setting": a, "outcome": b, "detail": c} for a, b, c in s.realtime],
    }


def print_summary(cfg: RuntimeConfig, s: RunSummary) -> None:
    st = s.stats
    print(f"wmr run: {s.reason} after {s.ticks} ticks ({s.duration_s:.2f} s at {cfg.loop.rate_hz:g} Hz)")
    if s.metrics is not None:
        m = s.metrics
        print(
            f"  tracking   RMSE {m.rmse_m:.4f} m, max {m.max_error_m:.4f} m, final {m.final_error_m:.4f} m, "
            f"velocity RMSE {m.velocity_rmse:.3f}, torque RMS {m.torque_rms_nm:.2f} N m, energy {m.energy_j:.1f} J"
        )
    if s.steady is not None:
        ss = s.steady
        print(
            f"  steady     position error over the last half of the run (t >= {ss.from_s:.2f} s of "
            f"{ss.to_s:.2f} s of motion): RMS {ss.rms_m:.4f} m, max {ss.max_m:.4f} m"
        )
    if s.estimation_rms_m is not None:
        print(f"  estimation pose error RMS {s.estimation_rms_m * 100:.2f} cm (estimate vs simulated truth)")
    w, t = st.wake.summary(), st.tick.summary()
    if st.ticks:
        print(
            f"  wake       p50 {w['p50_us']:.0f} us, p99 {w['p99_us']:.0f} us, p99.9 {w['p99_9_us']:.0f} us, "
            f"max {w['max_us']:.0f} us"
        )
        print(f"  compute    p50 {t['p50_us']:.0f} us, p99 {t['p99_us']:.0f} us, max {t['max_us']:.0f} us")
    stage = ", ".join(f"{k} {v.percentile_us(50):.0f}" for k, v in st.stages.items())
    print(f"  stages p50 (us): {stage}")
    print(
        f"  overruns {st.overruns}, missed ticks {st.missed_ticks}, dt clamped {st.dt_clamped}, "
        f"invalid commands {s.invalid_commands}, limited ticks {s.limited_ticks}"
    )
    print(f"  budget     {budget_verdict(st, cfg.loop.rate_hz).text()}")
    if s.safety is not None:
        counts = ", ".join(f"{k} {v}" for k, v in s.safety["counters"].items() if v)  # type: ignore[attr-defined]
        print(f"  safety     state {s.safety['state']}, stops/faults by kind: {counts or 'none'}")
    for setting, outcome, detail in s.realtime:
        print(f"  realtime   {setting}: {outcome} ({detail})")


def main_run(args: argparse.Namespace) -> int:
    if args.duration is not None and not (args.duration > 0):
        print("wmr run: --duration must be > 0", file=sys.stderr)
        return 2
    # From here until the process exits a signal is a commanded stop, never a KeyboardInterrupt.
    signals = StopSignals(owns_process=getattr(args, "owns_process", False)).install()
    records = RecordHandler()  # a library's `logging` warnings: records too, through the one writer
    logging.getLogger().addHandler(records)
    try:
        return _run(args, signals)
    finally:
        logging.getLogger().removeHandler(records)
        signals.uninstall()


def _run(args: argparse.Namespace, signals: StopSignals) -> int:
    cfg = _load(args.config)
    if cfg is None:
        return 2
    try:  # one robot, one runtime: before any device is touched (runtime/loop/locks.py)
        locks = lock_runtime(cfg)
    except LockError as exc:
        print(f"wmr run: not starting: {exc}", file=sys.stderr)
        return 1
    try:
        return _run_locked(args, cfg, signals)
    finally:
        locks.release()


def _run_locked(args: argparse.Namespace, cfg: RuntimeConfig, signals: StopSignals) -> int:
    status = None if (args.no_status or args.json) else status_stream_for_terminal()
    recorder = None
    if args.record is not None:
        from wmr.runtime.record.recorder import start_recording

        try:
            recorder = start_recording(args.record, cfg)
        except (OSError, ValueError) as exc:
            print(f"wmr run: --record {args.record}: {exc}", file=sys.stderr)
            return 2
    ports = (
        recorder.ports(status_stream=status)
        if recorder is not None
        else robot_ports(cfg, status_stream=status)
    )
    runtime = Runtime(cfg, ports)
    signals.attach(runtime.request_stop)
    if signals.first:
        print(f"wmr run: {signals.first} before start-up: nothing was started", file=sys.stderr)
        runtime.notifier.close()
        if recorder is not None:
            recorder.close(signals.first, "")
        return 0
    failure = ""
    try:
        summary = runtime.run(args.duration)
    except (StartupError, DriverError) as exc:
        failure = str(exc)
        log("error", "run_failed", error=str(exc))
        print(f"wmr run: {_line(str(exc))}", file=sys.stderr)
        return 1
    except BaseException as exc:  # a bug in a stage: Runtime.run already brought the robot to a safe state
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
        failure = f"internal error: {exc!r}"
        log("error", "run_crashed", error=repr(exc), traceback=traceback.format_exc().replace("\n", " | "))
        print(
            f"wmr run: internal error: {_line(repr(exc))} (zero torque sent, drives disabled)",
            file=sys.stderr,
        )
        return 1
    finally:
        runtime.notifier.close()
        rec_summary = recorder.close(runtime.stop_reason, failure) if recorder is not None else None
        if rec_summary is not None and failure:
            print(f"wmr run: {rec_summary.text()}", file=sys.stderr)
    if args.json:
        out = summary_dict(cfg, summary)
        if rec_summary is not None:
            out["recording"] = rec_summary.as_dict()
        print(json.dumps(out))
    else:
        print_summary(cfg, summary)
        if rec_summary is not None:
            print(f"  {rec_summary.text()}")
    return 0


def _line(text: str, limit: int = 300) -> str:
    """One line of at most ``limit`` characters (an error message never floods the terminal)."""
    flat = " ".join(text.split())
    return flat if len(flat) <= limit else flat[: limit - 3] + "..."
