"""Closed-loop tests of wmr.control.simulation (and wmr.control.metrics) on the paper's circle, no slip."""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any

import numpy as np
import pytest
from wmr.control.asmc import AsmcController
from wmr.control.eso import LinearEso
from wmr.control.metrics import compute_metrics, position_error
from wmr.control.params import PAPER_ROBOT
from wmr.control.pi import PiController
from wmr.control.simulation import SIGNALS, SimSetup, signal_metrics, simulate
from wmr.control.slip import NoSlip
from wmr.control.types import Reference

P = PAPER_ROBOT


class UnitCircle:
    """Table 2 circle: x = sin t, y = cos t, phi = -t, v = 1, w = -1."""

    name = "unit-circle"

    def sample(self, t_s: float) -> Reference:
        return Reference(math.sin(t_s), math.cos(t_s), -t_s, 1.0, -1.0, 0.0, 0.0)


def make_controller(name: str) -> Any:
    if name == "asmc":
        return AsmcController(P)
    if name == "eso-asmc":
        return AsmcController(P, observers=(LinearEso(20.0), LinearEso(20.0)))
    return PiController(P)


NAMES = ["asmc", "eso-asmc", "pi"]


@pytest.fixture(scope="module")
def circle_runs() -> dict[str, Any]:
    setup = SimSetup(UnitCircle(), NoSlip(), duration_s=15.0, dt_s=0.002, max_substep_s=0.002)
    return {name: simulate(setup, make_controller(name)) for name in NAMES}


@pytest.mark.parametrize("name", NAMES)
def test_all_controllers_converge_on_circle(circle_runs: dict[str, Any], name: str) -> None:
    run = circle_runs[name]
    m = run.metrics
    assert run.controller == name
    assert run.invalid_steps == 0
    assert run.steps == 7500
    assert m.final_error_m < 0.01
    # The robot starts at the circle's centre: 1 m from the reference, and never farther.
    assert m.max_error_m == pytest.approx(1.0, abs=1e-9)
    e = position_error(run.signals["x"], run.signals["y"], run.signals["x_d"], run.signals["y_d"])
    assert e[0] == pytest.approx(1.0, abs=1e-12)
    assert int(np.argmax(e)) == 0
    # Converged means converged: the last 2 s stay close.
    assert e[-1000:].max() < 0.02
    for f in fields(m):
        assert math.isfinite(getattr(m, f.name)), f.name
    assert m.rmse_m < m.max_error_m
    assert 0.0 <= m.min_error_m <= m.final_error_m
    assert m.energy_j > 0.0 and m.torque_rms_nm > 0.0 and m.torque_tv > 0.0


def test_signals_layout(circle_runs: dict[str, Any]) -> None:
    run = circle_runs["eso-asmc"]
    assert set(run.signals) == set(SIGNALS)
    n = run.steps + 1
    for name, arr in run.signals.items():
        assert arr.shape == (n,), name
        assert np.all(np.isfinite(arr)), name
    t = run.signals["t"]
    np.testing.assert_allclose(np.diff(t), 0.002, atol=1e-9)
    assert t[-1] == pytest.approx(15.0, abs=1e-9)
    np.testing.assert_allclose(run.signals["x_d"], np.sin(t), atol=1e-12)
    # The ESO-ASMC records its estimates and adaptive gains; plain ASMC has no D_hat.
    assert np.abs(run.signals["d_hat_v"]).max() > 0.0
    assert np.all(circle_runs["asmc"].signals["d_hat_v"] == 0.0)
    assert np.all(run.signals["mu_v"] >= 1.5)
    # No slip: body rates equal encoder rates.
    np.testing.assert_array_equal(run.signals["v_body"], run.signals["v"])


def test_metrics_consistent_with_signals(circle_runs: dict[str, Any]) -> None:
    s = circle_runs["pi"].signals
    m = signal_metrics(s)
    assert m == circle_runs["pi"].metrics
    e = np.hypot(s["x_d"] - s["x"], s["y_d"] - s["y"])
    assert m.rmse_m == pytest.approx(float(np.sqrt(np.mean(e**2))))
    tv = np.abs(np.diff(s["tau_r"])).sum() + np.abs(np.diff(s["tau_l"])).sum()
    assert m.torque_tv == pytest.approx(tv / 15.0)
    assert m.as_dict()["final_error_m"] == m.final_error_m


def test_metrics_need_two_samples() -> None:
    one = np.zeros(1)
    with pytest.raises(ValueError):
        compute_metrics(one, one, one, one, one, one, one, one, one, one, one)


@pytest.mark.parametrize("name", NAMES)
def test_torque_limit_respected(name: str) -> None:
    limited = simulate(
        SimSetup(UnitCircle(), NoSlip(), duration_s=2.0, dt_s=0.002, torque_limit_nm=2.0),
        make_controller(name),
    )
    tau = np.concatenate([limited.signals["tau_r"], limited.signals["tau_l"]])
    assert np.abs(tau).max() <= 2.0
    assert np.abs(tau).max() == pytest.approx(2.0)  # the limit was active
    free = simulate(SimSetup(UnitCircle(), NoSlip(), duration_s=2.0, dt_s=0.002), make_controller(name))
    free_tau = np.concatenate([free.signals["tau_r"], free.signals["tau_l"]])
    assert np.abs(free_tau).max() > 2.0  # so the limit really clipped something
    assert limited.invalid_steps == 0


def test_initial_velocity_and_pose() -> None:
    setup = SimSetup(
        UnitCircle(),
        NoSlip(),
        duration_s=0.1,
        dt_s=0.01,
        initial_pose=(0.0, 1.0, 0.0),
        initial_velocity=(1.0, -1.0),
    )
    run = simulate(setup, make_controller("eso-asmc"))
    # Starting on the reference at its velocity: essentially no error.
    assert run.metrics is not None
    assert run.metrics.max_error_m < 1e-3
    assert run.signals["v"][0] == 1.0 and run.signals["w"][0] == -1.0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"duration_s": 0.0},
        {"duration_s": -1.0},
        {"duration_s": math.nan},
        {"duration_s": math.inf},
        {"dt_s": 0.2},
        {"dt_s": 0.1000001},
        {"dt_s": 0.0},
        {"dt_s": -0.001},
        {"dt_s": math.nan},
        {"torque_limit_nm": 0.0},
        {"torque_limit_nm": -1.0},
        {"torque_limit_nm": math.nan},
    ],
)
def test_sim_setup_validation(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        SimSetup(UnitCircle(), NoSlip(), **kwargs)  # type: ignore[arg-type]


def test_sim_setup_accepts_boundaries() -> None:
    assert SimSetup(UnitCircle(), NoSlip(), dt_s=0.1).dt_s == 0.1
    assert SimSetup(UnitCircle(), NoSlip(), torque_limit_nm=math.inf).torque_limit_nm == math.inf
