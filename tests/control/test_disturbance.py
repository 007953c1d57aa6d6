"""control/disturbance.py: the true lumped disturbance from the plant is the paper's closed form when the
plant is the model, and adds what the model does not know (mismatch, load) otherwise."""

from __future__ import annotations

import dataclasses

import numpy as np
from wmr.control.disturbance import true_lumped_disturbance
from wmr.control.model import acceleration_from_torque, lumped_disturbance
from wmr.control.params import PAPER_PLANT, PAPER_ROBOT
from wmr.control.slip import NoSlip, PaperSlip

_T = np.array([0.0, 0.1, 0.5, 1.3, 2.0])
_PHI = np.array([0.0, 0.2, 1.0, -2.0, 3.0])
_V = np.array([0.0, 0.5, 1.0, 0.3, -0.4])
_W = np.array([0.0, 0.3, -1.0, 0.8, 0.1])
_TR = np.array([0.0, 1.0, -2.0, 0.5, 4.0])
_TL = np.array([0.0, 0.0, 3.0, -0.5, 1.0])


def test_equals_the_closed_form_when_the_plant_is_the_model() -> None:
    slip = PaperSlip()
    d_v, d_w = true_lumped_disturbance(PAPER_PLANT, slip, PAPER_ROBOT, _T, _PHI, _V, _W, _TR, _TL)
    for k in range(_T.size):
        zeta = np.array([_V[k], _W[k]])
        want = lumped_disturbance(PAPER_ROBOT, _PHI[k], zeta, slip.sample(_T[k]), np.array([_TR[k], _TL[k]]))
        np.testing.assert_allclose((d_v[k], d_w[k]), want, rtol=1e-12, atol=1e-12)


def test_mismatch_and_load_are_in_it() -> None:
    heavy = dataclasses.replace(PAPER_ROBOT, mass_kg=1.2 * PAPER_ROBOT.mass_kg)
    plant = dataclasses.replace(PAPER_PLANT, robot=heavy, load_torque_nm=(0.5, 0.5))
    zero = np.zeros(_T.size)
    slipless = true_lumped_disturbance(PAPER_PLANT, NoSlip(), PAPER_ROBOT, _T, zero, zero, zero, _TR, _TL)
    np.testing.assert_allclose(slipless, 0.0, atol=1e-12)  # plant = model, no slip, at rest: no D
    d_v, _ = true_lumped_disturbance(plant, NoSlip(), PAPER_ROBOT, _T, zero, zero, zero, _TR, _TL)
    # At rest: D_v = a_true(tau + load) - a_model(tau), the model's S2 against the heavier robot's.
    want = [
        acceleration_from_torque(heavy, tr + 0.5, tl + 0.5)[0]
        - acceleration_from_torque(PAPER_ROBOT, tr, tl)[0]
        for tr, tl in zip(_TR, _TL, strict=True)
    ]
    np.testing.assert_allclose(d_v, want, rtol=1e-12)
    told = true_lumped_disturbance(
        PAPER_PLANT, NoSlip(), PAPER_ROBOT, _T, zero, zero, zero, _TR, _TL, zero, zero
    )
    # Told 0 while the drives hold tau (a quick stop): D is all of S2 tau.
    np.testing.assert_allclose(
        told[0], [acceleration_from_torque(PAPER_ROBOT, a, b)[0] for a, b in zip(_TR, _TL, strict=True)]
    )
    d = true_lumped_disturbance(PAPER_PLANT, NoSlip(), PAPER_ROBOT, _T, _PHI, _V, _W * np.nan, _TR, _TL)
    assert np.isnan(d[0][1:]).all()  # a non-finite input: nan, not a raise
