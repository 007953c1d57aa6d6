"""The vectorised slip-asmc (control/batch_controllers.py BatchSlipAsmc) against the scalar
SlipAsmcController, and the Monte Carlo's settings against what ``wmr sim`` runs.

The scalar controller closes the loop on Plant; the batch controller gets the same measurements,
references and applied torques lane by lane and must command the same torques (to 1e-9). The
scenario exercises what the Monte Carlo's drawn runs never reach: a reference that stops (the goal
regulated, forwards and in reverse, and the hysteresis around it), the supervisor's slowdown, a
torque limit low enough to hold the command (anti-windup, the frozen cross-track integral), a skid
beyond the deadband and the skid ratio's bound.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from wmr.control.batch_controllers import BatchMeasurement, BatchReference, BatchSlipAsmc
from wmr.control.eso import LinearEso
from wmr.control.mc_draws import draw_runs
from wmr.control.montecarlo import (
    ASMC_GAINS,
    KINDS,
    SLIP_COMPENSATION,
    SLIP_OBSERVER_BANDWIDTH_RADPS,
    run_setup,
    scalar_controller,
    scalar_run,
)
from wmr.control.params import PAPER_ROBOT, KinematicGains
from wmr.control.plant import Plant
from wmr.control.simulation import simulate
from wmr.control.slip import StepSlip
from wmr.control.slip_asmc import SlipAsmcController
from wmr.control.types import Measurement, Reference
from wmr.runtime.config.controller import DEFAULT_ASMC, ControllerConfig, SlipConfig, build_controller

DT = 0.002


def _reference(t: float) -> Reference:
    """0.5 m/s along x until 1.5 s, then stopped at x = 0.75 (slowed by the supervisor 2.5-2.8 s)."""
    if t < 1.5:
        return Reference(0.5 * t, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0)
    return Reference(0.75, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5 if 2.5 <= t < 2.8 else 1.0)


def _scalar_lane(
    start: tuple[float, float, float], skid: float, limit: float, seconds: float
) -> dict[str, list]:  # type: ignore[type-arg]
    ctl = SlipAsmcController(
        PAPER_ROBOT,
        KinematicGains(),
        ASMC_GAINS,
        (LinearEso(SLIP_OBSERVER_BANDWIDTH_RADPS), LinearEso(SLIP_OBSERVER_BANDWIDTH_RADPS)),
        SLIP_COMPENSATION,
    )
    plant = Plant(slip=StepSlip(0.2, 1.2, skid, 1.0, 0.5, ramp_s=0.2))
    plant.reset(*start, 0.3, 0.0)
    ctl.reset(0.3, 0.0)
    out: dict[str, list] = {"meas": [], "ref": [], "cmd": [], "parking": []}  # type: ignore[type-arg]
    for k in range(round(seconds / DT)):
        s = plant.state()
        ref = _reference(k * DT)
        m = Measurement(
            s.x_p_m,
            s.y_p_m,
            s.phi_rad,
            s.v_mps,
            s.w_radps,
            s.v_mps - s.forward_mps,
            s.lateral_mps,
            s.yaw_rate_radps,
        )
        cmd, _ = ctl.update(m, ref, DT)
        assert cmd.valid
        tr, tl = (min(limit, max(-limit, x)) for x in (cmd.right_nm, cmd.left_nm))
        ctl.applied(tr, tl)
        plant.step(tr, tl, DT)
        out["meas"].append(m)
        out["ref"].append(ref)
        out["cmd"].append((cmd.right_nm, cmd.left_nm))
        out["parking"].append(ctl.parking)
    return out


def test_batch_slip_asmc_reproduces_the_scalar_controller() -> None:
    # Lanes: beside the path, behind the goal when it stops (reverses onto it), a strong skid under a
    # low torque limit (held), and one in front of the start.
    lanes = [
        ((0.0, 0.1, 0.0), 0.05, 20.0),
        ((-0.2, -0.05, 0.2), 0.1, 20.0),
        ((0.0, 0.0, -0.1), 0.45, 2.0),
        ((0.9, 0.05, 0.0), -0.08, 20.0),
    ]
    seconds = 8.0
    runs = [_scalar_lane(start, skid, lim, seconds) for start, skid, lim in lanes]
    n = len(lanes)
    batch = BatchSlipAsmc((n,), PAPER_ROBOT, KinematicGains(), ASMC_GAINS, SLIP_OBSERVER_BANDWIDTH_RADPS,
                          SLIP_COMPENSATION)  # fmt: skip
    batch.reset(np.full(n, 0.3), np.zeros(n))
    limits = np.array([lim for _, _, lim in lanes])
    held = parked = 0
    for k in range(round(seconds / DT)):
        m = BatchMeasurement(*(np.array([run["meas"][k][j] for run in runs]) for j in range(8)))
        r = runs[0]["ref"][k]
        x, y, phi, v, w, v_dot, w_dot, scale = (np.full(n, a) for a in r)
        ref = BatchReference(x, y, phi, v, w, v_dot, w_dot, speed_scale=scale)
        tr, tl = batch.update(m, ref, DT)
        expected = np.array([run["cmd"][k] for run in runs])
        np.testing.assert_allclose(
            np.stack((tr, tl), axis=1), expected, rtol=0.0, atol=1e-9, err_msg=f"tick {k}"
        )
        assert batch.parking.tolist() == [run["parking"][k] for run in runs], k
        # The lane's own command clipped (the scalar's applied torque, to rounding): anti-windup
        # compares it with the command exactly.
        batch.applied(np.clip(tr, -limits, limits), np.clip(tl, -limits, limits))
        held += int(batch._held.sum())
        parked += int(batch._parked.sum())
    # The scenario reached what it is for: the goal regulated, the torque held.
    assert all(any(run["parking"]) for run in runs)
    assert held > 0 and parked > 0


def test_the_monte_carlo_runs_the_shipped_settings() -> None:
    """The Monte Carlo's gains are those ``wmr sim`` builds (wmr.runtime.config.controller)."""
    assert ASMC_GAINS == DEFAULT_ASMC
    assert SlipConfig().observer_bandwidth_radps == SLIP_OBSERVER_BANDWIDTH_RADPS
    assert SlipConfig().compensation == SLIP_COMPENSATION
    assert "slip-asmc" in KINDS
    built = build_controller(ControllerConfig(), PAPER_ROBOT, "slip-asmc")
    mc = scalar_controller("slip-asmc")
    assert isinstance(built, SlipAsmcController) and isinstance(mc, SlipAsmcController)
    assert built.gains == mc.gains and built.compensation == mc.compensation
    assert built.observers is not None and mc.observers is not None
    assert built.observers[0].bandwidth_radps == mc.observers[0].bandwidth_radps


@pytest.mark.parametrize("kind", ["slip-asmc", "eso-asmc"])
def test_the_sensing_is_the_pure_simulations_without_noise(kind: str) -> None:
    """With the noise off, the Monte Carlo's reference run (scalar_run, the batch's model) is
    wmr.control.simulation.simulate of the same setup: the same body-motion low-pass, from zero."""
    draws = draw_runs(4, 7, 1.0)
    quiet = draws.__class__(**{**{f: getattr(draws, f) for f in draws.__dataclass_fields__},
                               "noise_sigma": np.zeros_like(draws.noise_sigma)})  # fmt: skip
    for i in range(2):
        mc = scalar_run(quiet, i, kind)
        sim = simulate(run_setup(quiet, i, 0.001), scalar_controller(kind))
        for key in ("x", "y", "phi", "v", "w", "tau_r", "tau_l"):
            np.testing.assert_allclose(
                mc[key], sim.signals[key], rtol=0.0, atol=1e-12, err_msg=f"{kind} {key}"
            )
        assert math.isfinite(float(mc["x"][-1]))
