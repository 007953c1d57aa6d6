"""Scenario files: every shipped one loads; bad ones fail with the key path; `wmr sim` end to end."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from wmr.runtime.cli.main import main
from wmr.runtime.config.tools import ConfigError
from wmr.runtime.sim.scenario import list_scenarios, load_scenario, parse_scenario


def test_shipped_scenarios_load() -> None:
    names = list_scenarios()
    assert {"paper-line", "paper-circle", "mismatch-circle", "load-figure-eight"} <= set(names)
    for name in names:
        s = load_scenario(name)
        assert s.name == name
        assert s.setup.duration_s > 0


def test_paper_scenarios_use_the_paper_numbers() -> None:
    s = load_scenario("paper-line")
    g = s.controller
    assert (g.kinematic.k1, g.kinematic.k2, g.kinematic.k3) == (1.0, 1.5, 2.2)
    assert (g.asmc.lambda_v, g.asmc.mu_v, g.asmc.switching.value) == (0.5, 1.5, "sign")
    assert s.setup.initial_pose == (0.0, 0.0, 0.0)
    ref = s.setup.trajectory.sample(2.0)
    assert (ref.x_m, ref.y_m) == (2.0, 2.0)
    assert s.model.mass_kg == 76.0


def test_plant_overrides_apply_to_plant_only() -> None:
    s = load_scenario("mismatch-circle")
    assert s.model.mass_kg == 76.0
    assert math.isclose(s.setup.plant_params.robot.mass_kg, 76.0 * 1.2)
    assert math.isclose(s.setup.plant_params.robot.inertia_kgm2, 4.8 * 1.3)
    ref0 = s.setup.trajectory.sample(0.0)
    assert s.setup.initial_velocity == (ref0.v_mps, ref0.w_radps)


def _base() -> dict[str, object]:
    return {"trajectory": {"kind": "line"}, "slip": {"kind": "none"}}


@pytest.mark.parametrize(
    ("patch", "path", "fragment"),
    [
        ({"duration_s": -1}, "duration_s", "expected > 0"),
        ({"trajectory": {"kind": "spiral"}}, "trajectory", "spiral"),
        ({"trajectory": {"kind": "circle", "radius": 1}}, "trajectory", "radius"),
        ({"slip": {"kind": "paper", "gain": 2}}, "slip", "gain"),
        ({"controller": {"asmc": {"lambda_v": "fast"}}}, "controller.asmc.lambda_v", "expected a number"),
        ({"controller": {"asmc": {"mu_v": 9}}}, "controller.asmc", "mu_max"),
        ({"controller": {"kind": "lqr"}}, "controller.kind", "expected one of asmc, eso-asmc, pi"),
        ({"plant": {"mass_scale": 0}}, "plant.mass_scale", "expected > 0"),
        ({"plant": {"load_torque_nm": [1]}}, "plant.load_torque_nm", "list of 2 numbers"),
        ({"initial": {"x": 1}}, "initial.x", "unknown key"),
        ({"colour": "red"}, "colour", "unknown key"),
        (
            {"dt_s": 0.1, "controller": {"observer": {"kind": "fal", "bandwidth_radps": 20}}},
            "controller.observer.bandwidth_radps",
            "bandwidth * dt < 1",
        ),
    ],
)
def test_bad_scenarios_name_the_key(patch: dict[str, object], path: str, fragment: str) -> None:
    data = _base() | patch
    with pytest.raises(ConfigError) as info:
        parse_scenario(data, Path("x.yaml"))
    assert info.value.path == path
    assert fragment in str(info.value)


def test_csv_trajectory_relative_to_file(tmp_path: Path) -> None:
    (tmp_path / "pts.csv").write_text("t,x,y\n0,0,0\n1,1,0\n2,2,0.5\n3,3,1.5\n4,4,3\n")
    (tmp_path / "s.yaml").write_text("trajectory: {kind: csv, file: pts.csv}\nduration_s: 4\n")
    s = load_scenario(str(tmp_path / "s.yaml"))
    assert s.setup.trajectory.sample(1.0).x_m == pytest.approx(1.0)
    (tmp_path / "t.yaml").write_text("trajectory: {kind: csv, file: missing.csv}\n")
    with pytest.raises(ConfigError, match="trajectory.file: cannot read"):
        load_scenario(str(tmp_path / "t.yaml"))


def test_unknown_scenario_name_lists_shipped() -> None:
    with pytest.raises(ConfigError, match=r"shipped scenarios \(\d+, `wmr sim --list`\): event-"):
        load_scenario("no-such-scenario")


def test_wmr_sim_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "--scenario", "icy-patch-line", "--controller", "eso-asmc", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in (
        "scenario",
        "controller",
        "duration_s",
        "dt_s",
        "rmse_m",
        "max_error_m",
        "min_error_m",
        "final_error_m",
        "velocity_rmse",
        "torque_rms_nm",
        "torque_tv",
        "energy_j",
        "steps",
        "wall_s",
    ):
        assert key in out
    assert out["controller"] == "eso-asmc"
    assert out["steps"] == 6000
    assert out["final_error_m"] < 0.01


def test_wmr_sim_all_prints_comparison(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "--scenario", "mismatch-circle", "--controller", "all"]) == 0
    out = capsys.readouterr().out
    assert all(k in out for k in ("asmc", "eso-asmc", "pi", "RMSE"))


def test_wmr_sim_config_error_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("trajectory: {kind: line}\nduration_s: nope\n")
    assert main(["sim", "--scenario", str(bad)]) == 2
    assert "duration_s: expected a number" in capsys.readouterr().err


@pytest.mark.slow
def test_paper_study_reproduces_table_3_shape(capsys: pytest.CaptureFixture[str]) -> None:
    """Both trajectories converge; the circle's max error is 1 m at t = 0; RMSEs near the paper's."""
    assert main(["sim", "--paper", "--json"]) == 0
    runs = {(r["scenario"], r["controller"]): r for r in json.loads(capsys.readouterr().out)["runs"]}
    assert len(runs) == 6
    for (scenario, _), r in runs.items():
        assert r["min_error_m"] < 0.002
        assert r["final_error_m"] < 0.005
        if scenario == "paper-circle":
            assert r["max_error_m"] == pytest.approx(1.0, abs=1e-9)
    # The paper's neighbourhood: within a factor of two of Table 3.
    for key, paper in {
        ("paper-line", "asmc"): 0.14,
        ("paper-line", "eso-asmc"): 0.1267,
        ("paper-circle", "asmc"): 0.2957,
        ("paper-circle", "eso-asmc"): 0.2819,
    }.items():
        assert paper / 2 < runs[key]["rmse_m"] < paper * 2


@pytest.mark.slow
def test_observer_helps_under_mismatch_and_load(capsys: pytest.CaptureFixture[str]) -> None:
    for name in ("mismatch-circle", "load-figure-eight", "mismatch-load-figure-eight"):
        assert main(["sim", "--scenario", name, "--controller", "all", "--json"]) == 0
        runs = {r["controller"]: r for r in json.loads(capsys.readouterr().out)["runs"]}
        eso = runs["eso-asmc"]["rmse_m"]
        assert eso < 0.5 * runs["asmc"]["rmse_m"], name
        assert eso < 0.5 * runs["pi"]["rmse_m"], name


def test_plot_writes_pngs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "--scenario", "icy-patch-line", "--controller", "all", "--plot", str(tmp_path)]) == 0
    assert (tmp_path / "icy-patch-line.png").stat().st_size > 10_000
    assert (tmp_path / "icy-patch-line-disturbance.png").exists()


def test_the_path_and_teleoperation_scenarios() -> None:
    """Shipped: a path replaced halfway, a teleoperation whose link is lost, a refused path (issue 13)."""
    from wmr.runtime.sim.scenario import load_scenario
    from wmr.runtime.sim.scenario_loop import run_in_loop

    summary, outcomes, _ = run_in_loop(load_scenario("path-refused"), "eso-asmc")
    answers = [o.command_answer for o in outcomes]
    assert answers[0].startswith("refused: the path starts") and "max_start_distance_m" in answers[0]
    assert answers[1].startswith("accepted: path 'near'")
    assert summary.metrics is not None and summary.metrics.final_error_m < 0.05
    summary, outcomes, _ = run_in_loop(load_scenario("teleop-link-lost"), "eso-asmc")
    assert outcomes[0].command_answer.startswith("accepted: velocity")
    assert summary.metrics is not None and summary.metrics.final_error_m < 0.05
    summary, outcomes, _ = run_in_loop(load_scenario("path-replaced-halfway"), "eso-asmc")
    assert [o.command_answer.split(":")[0] for o in outcomes] == ["accepted", "accepted"]
    assert summary.metrics is not None and summary.metrics.final_error_m < 0.05
