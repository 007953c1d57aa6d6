"""`wmr sim` end to end (wmr.runtime.cli.main.main in-process): --loop and `loop: true` on any scenario, the
twin's disturbance metrics, divergence (exit 1), the default torque limit, and the paper study."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from wmr.runtime.cli.main import main

NEW_KEYS = ("disturbance_rms_m", "disturbance_max_m", "steady_state_error_m", "settling_time_s", "diverged")

CLEAN = """\
name: {name}
duration_s: {duration}
dt_s: 0.002
trajectory: {{kind: circle, radius_m: 1.0, omega_radps: -0.5}}
slip: {slip}
initial: reference
{extra}
"""

ICY = "{kind: step, t1_s: 0.5, t2_s: 1.0, u_mps: 0.2, theta_r_radps: 3.0, theta_l_radps: 2.0, ramp_s: 0.1}"
ABSURD = (
    "{kind: step, t1_s: 0.5, t2_s: 2.0, u_mps: 1000.0, theta_r_radps: 100000.0, theta_l_radps: -100000.0}"
)


def _strict_json(text: str) -> Any:
    """JSON as a strict parser reads it: NaN or Infinity is an error, not a number."""

    def reject(token: str) -> None:
        raise ValueError(f"non-standard JSON constant {token}")

    return json.loads(text, parse_constant=reject)


def _scenario(
    tmp_path: Path, name: str, slip: str = "{kind: none}", extra: str = "", duration: float = 2.0
) -> str:
    path = tmp_path / f"{name}.yaml"
    path.write_text(CLEAN.format(name=name, slip=slip, extra=extra, duration=duration))
    return str(path)


def _sim(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, list[dict[str, Any]], str]:
    code = main(["sim", *args, "--json"])
    cap = capsys.readouterr()
    out = _strict_json(cap.out)
    return code, out.get("runs", [out]), cap.err


def test_loop_flag_runs_a_scenario_without_events_through_the_loop(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _scenario(tmp_path, "plain", ICY)
    code, (pure,), _ = _sim(capsys, "--scenario", path, "--controller", "eso-asmc")
    assert code == 0 and pure["mode"] == "pure"
    code, (loop,), _ = _sim(capsys, "--scenario", path, "--controller", "eso-asmc", "--loop")
    assert code == 0
    assert loop["mode"] == "loop" and loop["final_state"] == "RUN"
    assert loop["steps"] == pytest.approx(1000, abs=5)  # 2 s at 500 Hz
    assert "events" not in loop
    for key in NEW_KEYS:
        assert key in loop and key in pure
    # The loop sees the robot through its sensors and the estimator: not the pure simulation's numbers.
    assert loop["rmse_m"] != pytest.approx(pure["rmse_m"], rel=1e-3)
    assert loop["disturbance_rms_m"] > 0.0


def test_loop_key_in_the_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _scenario(tmp_path, "keyed", extra="loop: true")
    code, runs, _ = _sim(capsys, "--scenario", path, "--controller", "all")
    assert code == 0
    assert [r["mode"] for r in runs] == ["loop"] * len(runs) and len(runs) >= 3


def test_loop_false_with_events_is_a_config_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _scenario(tmp_path, "ev", extra="loop: false\nevents:\n  - {kind: touch, at_s: 0.5}")
    assert main(["sim", "--scenario", path]) == 2
    assert "loop: false, but events run only in the loop" in capsys.readouterr().err


@pytest.mark.parametrize("mode", [(), ("--loop",)], ids=["pure", "loop"])
def test_twin_of_an_undisturbed_run_is_the_run(
    mode: tuple[str, ...], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """No slip, no load, no mismatch: the twin is the same run (same seeds), to the bit."""
    path = _scenario(tmp_path, "clean")
    code, runs, _ = _sim(capsys, "--scenario", path, "--controller", "all", *mode)
    assert code == 0
    for r in runs:
        assert r["disturbance_rms_m"] == 0.0, r["controller"]
        assert r["disturbance_max_m"] == 0.0
        assert r["diverged"] is False


@pytest.mark.parametrize("mode", [(), ("--loop",)], ids=["pure", "loop"])
def test_slip_shows_in_the_disturbance_and_settles(
    mode: tuple[str, ...], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _scenario(tmp_path, "icy", ICY, duration=4.0)
    code, (r,), _ = _sim(capsys, "--scenario", path, "--controller", "eso-asmc", *mode)
    assert code == 0 and r["diverged"] is False
    assert r["disturbance_max_m"] > 0.02
    assert 0.0 < r["disturbance_rms_m"] < r["disturbance_max_m"]
    assert r["steady_state_error_m"] < 0.02
    # The slip ends at t2 + ramp = 1.1 s; the error is back within 2 cm some time after.
    assert r["settling_time_s"] is not None and 0.0 < r["settling_time_s"] < 2.9


def test_load_and_mismatch_count_as_disturbance(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    extra = "plant: {mass_scale: 1.2, inertia_scale: 1.3, load_torque_nm: [1.0, 1.0]}"
    path = _scenario(tmp_path, "loaded", extra=extra)
    code, (r,), _ = _sim(capsys, "--scenario", path, "--controller", "asmc")
    assert code == 0
    assert r["disturbance_rms_m"] > 1e-4


@pytest.mark.parametrize("mode", [(), ("--loop",)], ids=["pure", "loop"])
def test_a_diverging_run_says_so_and_exits_1(
    mode: tuple[str, ...], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _scenario(tmp_path, "absurd", ABSURD)
    code, (r,), err = _sim(capsys, "--scenario", path, "--controller", "eso-asmc", *mode)
    assert code == 1
    assert r["diverged"] is True and r["diverged_reason"]
    lines = [line for line in err.splitlines() if "diverged" in line]
    assert len(lines) == 1
    assert "absurd" in lines[0] and "eso-asmc" in lines[0]


def test_a_diverging_run_in_the_table_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _scenario(tmp_path, "absurd", ABSURD)
    assert main(["sim", "--scenario", path, "--controller", "pi"]) == 1
    cap = capsys.readouterr()
    row = next(line for line in cap.out.splitlines() if line.startswith("absurd"))
    assert "YES" in row
    assert "absurd with pi (pure) diverged" in cap.err


FROM_REST = """\
name: {name}
duration_s: 2.0
dt_s: 0.001
trajectory: {{kind: line, vx_mps: 3.0, vy_mps: 3.0}}
slip: {{kind: paper}}
initial: {{x_m: 0.0, y_m: 0.0, phi_rad: 0.0}}
controller: {{asmc: {{switching: sign}}}}
{plant}
"""


@pytest.mark.parametrize(
    ("plant", "limit"),
    [("", 20.0), ("plant: {torque_limit_nm: 8}", 8.0), ("plant: {torque_limit_nm: none}", None)],
    ids=["default", "explicit", "none"],
)
def test_torque_limit_applies_to_every_controller_unless_disabled(
    plant: str, limit: float | None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "rest.yaml"
    path.write_text(FROM_REST.format(name="rest", plant=plant))
    code, runs, _ = _sim(capsys, "--scenario", str(path), "--controller", "all")
    assert code == 0
    assert {r["controller"] for r in runs} >= {"asmc", "eso-asmc", "pi"}
    for r in runs:
        assert r["torque_limit_nm"] == limit
        if limit is not None:
            assert r["torque_peak_nm"] <= limit + 1e-9, r["controller"]
    if limit is None:  # every controller goes beyond the robot's 20 N m when nothing stops it
        assert min(r["torque_peak_nm"] for r in runs) > 20.0


def test_torque_limit_inf_and_null_disable_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for value in (".inf", "null"):
        path = tmp_path / "rest.yaml"
        path.write_text(FROM_REST.format(name="rest", plant=f"plant: {{torque_limit_nm: {value}}}"))
        code, (r,), _ = _sim(capsys, "--scenario", str(path), "--controller", "asmc")
        assert code == 0 and r["torque_limit_nm"] is None


def test_torque_limit_rejects_other_words(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "rest.yaml"
    path.write_text(FROM_REST.format(name="rest", plant="plant: {torque_limit_nm: off}"))
    assert main(["sim", "--scenario", str(path)]) == 2
    assert "plant.torque_limit_nm" in capsys.readouterr().err


#: `wmr sim --paper` before the metrics and defaults of issue 11: the paper study must not move.
PAPER_TABLE = """\
scenario      controller  RMSE    paper   max     paper   min     paper   final m  vel RMSE  tau RMS  tau TV/s  energy J
------------  ----------  ------  ------  ------  ------  ------  ------  -------  --------  -------  --------  --------
paper-line    asmc        0.0895  0.1400  0.2614  0.4431  0.0000  0.0000  0.0032   0.336     4.50     14194     1811
paper-line    eso-asmc    0.0975  0.1267  0.2762  0.4197  0.0000  0.0000  0.0039   0.361     4.52     14245     1812
paper-line    pi          0.0425  -       0.1121  -       0.0000  -       0.0001   0.187     3.11     10        186
paper-circle  asmc        0.2624  0.2957  1.0000  1.0000  0.0010  0.0000  0.0010   0.147     4.79     14207     1314
paper-circle  eso-asmc    0.2621  0.2819  1.0000  1.0000  0.0006  0.0000  0.0006   0.145     4.81     14501     1248
paper-circle  pi          0.2435  -       1.0000  -       0.0006  -       0.0006   0.079     3.56     11        753

paper = Table 3 of Gao et al. 2019 (simulation); docs/model.md explains the differences."""


def test_paper_study_unchanged(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "--paper"]) == 0
    out = capsys.readouterr().out
    assert [line.rstrip() for line in out.strip().splitlines()] == PAPER_TABLE.splitlines()


def test_paper_study_json_has_no_limit_and_the_new_keys(capsys: pytest.CaptureFixture[str]) -> None:
    code, runs, _ = _sim(capsys, "--paper", "--controller", "asmc")
    assert code == 0 and len(runs) == 2
    for r in runs:
        assert r["torque_limit_nm"] is None  # the paper's setting: no actuator limit
        assert r["diverged"] is False
        # The paper's slip decays (e^-t): counted as over at ln 100 = 4.6 s, settled well before 10 s.
        assert r["settling_time_s"] is not None and r["settling_time_s"] < 5.4


def test_table_shows_the_new_columns(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _scenario(tmp_path, "icy", ICY)
    assert main(["sim", "--scenario", path, "--controller", "all"]) == 0
    out = capsys.readouterr().out
    header = out.splitlines()[0]
    for column in ("dist RMS", "dist max", "steady m", "settle s", "diverged", "tau peak"):
        assert column in header
    assert "wall time" in out


def test_loop_flag_checks_timeouts_against_the_period(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "slow.yaml"
    path.write_text(Path(_scenario(tmp_path, "slow")).read_text().replace("dt_s: 0.002", "dt_s: 0.05"))
    assert main(["sim", "--scenario", str(path)]) == 0  # the pure simulation has no streams
    capsys.readouterr()
    assert main(["sim", "--scenario", str(path), "--loop"]) == 2
    err = capsys.readouterr().err
    assert "dt_s: 0.05 s" in err and "a timeout must span >= 2 periods" in err
