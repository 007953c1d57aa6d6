"""``wmr sim --monte-carlo N [--seed S]``: N drawn runs per controller, vectorised (control/montecarlo.py).

Prints p50 / p95 / max of each metric per controller over the runs that did not diverge, and how many
diverged; ``--json`` prints one JSON object instead, ``--plot DIR`` writes a histogram and a CDF per
metric (matplotlib, imported only then). The runs are independent and seeded one by one, so they
are split into ``--jobs`` consecutive shards, one process each, with the same result as one process.
Exit status: 0, or 1 when any run diverged (2 for bad arguments).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from wmr.control.mc_draws import McDraws, draw_runs
from wmr.control.montecarlo import (
    KINDS,
    METRICS,
    TORQUE_LIMIT_NM,
    McResult,
    merge_results,
    run_monte_carlo,
)

DEFAULT_DURATION_S = 20.0
DT_S = 0.001


class _Progress:
    """Progress on stderr, at most every 2 s of wall time (a long Monte Carlo takes a minute)."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.t0 = time.perf_counter()
        self.last = self.t0

    def __call__(self, k: int, steps: int) -> None:
        now = time.perf_counter()
        if now - self.last >= 2.0 or (k == steps and now - self.t0 >= 2.0):
            self.last = now
            print(f"{self.label}: {100.0 * k / steps:5.1f} % after {now - self.t0:.0f} s", file=sys.stderr)


def _run_shard(draws: McDraws, kinds: tuple[str, ...], report: bool) -> McResult:
    progress = _Progress(f"monte carlo ({draws.n} runs x {len(kinds)} controllers)") if report else None
    return run_monte_carlo(draws, kinds, dt_s=DT_S, progress=progress)


def run(draws: McDraws, kinds: tuple[str, ...], jobs: int, report: bool = True) -> McResult:
    """Every run of ``draws`` in ``jobs`` processes (shards of consecutive runs), merged."""
    jobs = max(1, min(jobs, draws.n))
    if jobs == 1:
        return _run_shard(draws, kinds, report)
    bounds = [round(j * draws.n / jobs) for j in range(jobs + 1)]
    shards = [draws.shard(a, b) for a, b in itertools.pairwise(bounds)]
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(_run_shard, s, kinds, report and j == 0) for j, s in enumerate(shards)]
        parts = [f.result() for f in futures]
    return merge_results(parts, draws)


def _fmt(v: float | None) -> str:
    if v is None or not math.isfinite(v):
        return "-"
    return f"{v:.4f}" if abs(v) < 100 else f"{v:.1f}"


def table(summary: dict[str, Any]) -> str:
    headers = ["controller", "metric", "p50", "p95", "max"]
    rows: list[list[str]] = []
    for kind, entry in summary.items():
        for name in METRICS:
            s = entry[name]
            rows.append([kind, name, _fmt(s["p50"]), _fmt(s["p95"]), _fmt(s["max"])])
        rows.append([kind, "diverged", f"{entry['diverged']} of {entry['runs']}", "", ""])
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]

    def line(cells: list[str]) -> str:
        return "  ".join(
            c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        )

    return "\n".join([line(headers), "  ".join("-" * w for w in widths), *(line(r) for r in rows)])


def write_plots(result: McResult, out_dir: Path) -> list[Path]:
    """A histogram and an empirical CDF per metric, one colour per controller (the runs that did not
    diverge). matplotlib is imported here only."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise RuntimeError("plotting needs matplotlib: pip install 'wmr-runtime[plot]'") from exc
    import numpy as np

    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for name in METRICS:
        fig, (ax_h, ax_c) = plt.subplots(1, 2, figsize=(10, 4))
        for c, kind in enumerate(result.kinds):
            vals = np.sort(result.metrics[name][c][~result.diverged[c]])
            if vals.size == 0:
                continue
            ax_h.hist(vals, bins=min(50, max(5, vals.size // 10)), alpha=0.5, label=kind)
            ax_c.plot(vals, np.arange(1, vals.size + 1) / vals.size, label=kind)
        ax_h.set_xlabel(name)
        ax_h.set_ylabel("runs")
        ax_c.set_xlabel(name)
        ax_c.set_ylabel("fraction of runs <=")
        ax_c.grid(True, alpha=0.3)
        ax_h.legend(fontsize="small")
        fig.suptitle(f"Monte Carlo, {result.draws.n} runs, seed {result.draws.seed}: {name}")
        fig.tight_layout()
        path = out_dir / f"monte-carlo-{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def main_monte_carlo(args: argparse.Namespace) -> int:
    """The ``--monte-carlo`` branch of ``wmr sim`` (runtime/cli/sim.py hands over here)."""
    n = int(args.monte_carlo)
    duration = float(getattr(args, "duration", None) or DEFAULT_DURATION_S)
    seed = int(getattr(args, "seed", None) or 0)
    if n < 1 or not (math.isfinite(duration) and 0.0 < duration <= 3600.0):
        print("wmr sim: --monte-carlo needs N >= 1 and 0 < --duration <= 3600", file=sys.stderr)
        return 2
    if getattr(args, "scenario", None) or getattr(args, "paper", False) or getattr(args, "list", False):
        print("wmr sim: --monte-carlo draws its own runs: no --paper, --scenario or --list", file=sys.stderr)
        return 2
    choice = getattr(args, "controller", None)
    if choice not in (None, "all") and choice not in KINDS:
        print(f"wmr sim: the Monte Carlo runs {', '.join(KINDS)} (or all), not {choice!r}", file=sys.stderr)
        return 2
    kinds = KINDS if choice in (None, "all") else (str(choice),)
    jobs = getattr(args, "jobs", None)
    jobs = int(jobs) if jobs else (min(2, os.cpu_count() or 1) if n >= 100 else 1)
    t0 = time.perf_counter()
    draws = draw_runs(n, seed, duration)
    result = run(draws, kinds, jobs)
    wall = time.perf_counter() - t0
    summary = result.summary()
    any_diverged = any(entry["diverged"] for entry in summary.values())
    if args.json:
        print(
            json.dumps(
                {
                    "monte_carlo": {
                        "runs": n,
                        "seed": seed,
                        "duration_s": duration,
                        "dt_s": DT_S,
                        "torque_limit_nm": TORQUE_LIMIT_NM,
                        "jobs": jobs,
                        "wall_s": round(wall, 3),
                        "diverged": any_diverged,
                    },
                    "controllers": summary,
                }
            )
        )
    else:
        print(
            f"Monte Carlo: {n} runs x {duration:g} s at {1.0 / DT_S:g} Hz, seed {seed}, "
            f"torque limit {TORQUE_LIMIT_NM:g} N m, {wall:.1f} s wall ({jobs} process{'es' if jobs > 1 else ''})"
        )
        print(table(summary))
        print("p50 / p95 / max over the runs that did not diverge; distributions: docs/model.md, Monte Carlo")
    if args.plot:
        try:
            paths = write_plots(result, Path(args.plot))
        except RuntimeError as exc:
            print(f"wmr sim: {exc}", file=sys.stderr)
            return 1
        out = sys.stderr if args.json else sys.stdout  # as wmr sim --plot: the files, one per line
        print(f"{len(paths)} figures written to {args.plot}/:", file=out)
        for path in paths:
            print(f"  {path.name}", file=out)
    return 1 if any_diverged else 0
