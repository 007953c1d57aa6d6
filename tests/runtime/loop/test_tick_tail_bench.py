"""bench/tick_tail.py's pieces that decide what runs and how it is judged (the runs themselves are minutes)."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[3]
if str(ROOT) not in sys.path:  # bench/ is the checkout's, not an installed package
    sys.path.insert(0, str(ROOT))
tick_tail = importlib.import_module("bench.tick_tail")
cpu_ticks, judge, link_tree, write_config = (
    tick_tail.cpu_ticks,
    tick_tail.judge,
    tick_tail.link_tree,
    tick_tail.write_config,
)


def _run(
    rate: float, p50: float, p99: float, p999: float, overruns: int, slow: bool = False
) -> dict[str, Any]:
    return {
        "rate_hz": rate,
        "tick": {"p50_us": p50, "p99_us": p99, "p99_9_us": p999},
        "overruns": overruns,
        "slow": {"factor": 3.0} if slow else None,
    }


def test_the_1khz_targets_are_the_ratios_to_p50_and_zero_overruns() -> None:
    assert judge(_run(1000.0, 50, 100, 150, 0)) == (True, [])
    met, fails = judge(_run(1000.0, 50, 101, 151, 1))
    assert met is False and len(fails) == 3
    assert judge(_run(500.0, 50, 500, 900, 7)) == (None, [])  # information only
    assert judge(_run(500.0, 50, 500, 900, 0, slow=True)) == (True, [])  # the slowed run: overruns only
    assert judge(_run(500.0, 50, 60, 70, 2, slow=True))[0] is False


def test_the_config_is_the_trees_own_with_the_rate_and_the_loop_cpu(tmp_path: Path) -> None:
    cfg = yaml.safe_load(write_config(ROOT, 1000.0, 1, tmp_path / "c.yaml").read_text())
    shipped = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    assert cfg["loop"]["rate_hz"] == 1000.0 and cfg["loop"]["realtime"]["cpu_affinity"] == [1]
    assert cfg["telemetry"] == shipped["telemetry"] and cfg["drivers"] == shipped["drivers"]
    plain = yaml.safe_load(write_config(ROOT, 500.0, None, tmp_path / "d.yaml").read_text())
    assert plain["loop"]["realtime"] == shipped["loop"]["realtime"]


def test_the_linked_tree_is_the_wmr_package(tmp_path: Path) -> None:
    path = link_tree(ROOT, tmp_path / "p")
    out = subprocess.run(
        [sys.executable, "-c", "import wmr.runtime.loop.runtime as r; print(r.__file__)"],
        env={**os.environ, "PYTHONPATH": str(path)},
        cwd=tmp_path,  # not the checkout: its wmr/ would come first
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert out == str(path / "wmr" / "runtime" / "loop" / "runtime.py")


def test_cpu_ticks_of_a_live_and_a_gone_process() -> None:
    ticks = cpu_ticks(os.getpid())
    assert ticks is not None and ticks[0] >= ticks[1] >= 0
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    assert cpu_ticks(p.pid) is None
