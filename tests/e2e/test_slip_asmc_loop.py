"""Issue 11 through the public entry point: `wmr sim --loop --controller ... --json`, the estimator on
the fake sensors' rates, delays and noise, each run against its twin (docs/model.md, "slip-asmc")."""

from __future__ import annotations

import json
from typing import Any

import pytest
from wmr.runtime.cli.main import main


def _loop(capsys: pytest.CaptureFixture[str], scenario: str, controller: str) -> list[dict[str, Any]]:
    code = main(["sim", "--scenario", scenario, "--loop", "--controller", controller, "--json"])
    out = capsys.readouterr().out
    assert code == 0, out
    data = json.loads(out)
    runs: list[dict[str, Any]] = data.get("runs", [data])
    return runs


def test_a_persistent_skid_leaves_no_steady_offset_in_the_loop(capsys: pytest.CaptureFixture[str]) -> None:
    """0.3 m/s of skid at 0.5 m/s: the paper's controllers crab 0.88 m off; slip-asmc <= 0.02 m."""
    (new,) = _loop(capsys, "skid-line-0.3", "slip-asmc")
    (paper,) = _loop(capsys, "skid-line-0.3", "eso-asmc")
    assert new["mode"] == "loop" and not new["diverged"]
    assert new["steady_state_error_m"] <= 0.02
    assert paper["steady_state_error_m"] > 0.5
    assert new["disturbance_rms_m"] < 0.3 * paper["disturbance_rms_m"]


def test_an_icy_patch_is_rejected_better_than_by_every_baseline(capsys: pytest.CaptureFixture[str]) -> None:
    runs = {r["controller"]: r for r in _loop(capsys, "icy-figure-eight", "all")}
    best = min(runs[k]["disturbance_rms_m"] for k in ("asmc", "eso-asmc", "pi"))
    new = runs["slip-asmc"]
    assert new["disturbance_rms_m"] <= 0.7 * best
    assert new["torque_tv"] <= 2.0 * runs["pi"]["torque_tv"]
    assert not any(r["diverged"] for r in runs.values())
