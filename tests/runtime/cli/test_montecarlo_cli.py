"""``wmr sim --monte-carlo N``: per-controller statistics, JSON, plots, processes, exit codes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from wmr.control.montecarlo import KINDS, METRICS
from wmr.runtime.cli.main import main


def test_tiny_monte_carlo_prints_statistics_per_controller(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["sim", "--monte-carlo", "20", "--duration", "2", "--seed", "5"])
    out = capsys.readouterr().out
    assert code == 0
    assert "Monte Carlo: 20 runs x 2 s" in out
    for kind in KINDS:
        for name in METRICS:
            assert any(line.split()[:2] == [kind, name] for line in out.splitlines()), (kind, name)
        assert any(line.split()[:4] == [kind, "diverged", "0", "of"] for line in out.splitlines())


def test_json_is_one_object_and_processes_do_not_change_it(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["sim", "--monte-carlo", "4", "--duration", "0.5", "--seed", "2", "--json"]
    assert main([*args, "--jobs", "1"]) == 0
    one = json.loads(capsys.readouterr().out)
    assert main([*args, "--jobs", "2"]) == 0
    two = json.loads(capsys.readouterr().out)
    assert one["monte_carlo"]["runs"] == 4 and one["monte_carlo"]["diverged"] is False
    assert set(one["controllers"]) == set(KINDS)
    for kind in KINDS:
        entry = one["controllers"][kind]
        assert entry["runs"] == 4 and entry["diverged"] == 0
        for name in METRICS:
            s = entry[name]
            assert s["p50"] <= s["p95"] <= s["max"]
        assert entry == two["controllers"][kind]  # the runs are independent: shards change nothing


def test_one_controller_and_plots(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("matplotlib")
    code = main(
        ["sim", "--monte-carlo", "3", "--duration", "0.3", "--controller", "pi", "--plot", str(tmp_path)]
    )
    out = capsys.readouterr().out
    assert code == 0
    assert any(line.startswith("pi ") for line in out.splitlines()) and "asmc" not in out
    for name in METRICS:
        assert (tmp_path / f"monte-carlo-{name}.png").stat().st_size > 1000


def test_bad_arguments_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "--monte-carlo", "0"]) == 2
    assert main(["sim", "--monte-carlo", "3", "--scenario", "paper-line"]) == 2
    assert main(["sim", "--monte-carlo", "3", "--duration", "-1"]) == 2
    capsys.readouterr()
