"""The true lumped disturbance D of (10), from the simulated plant: what the ESO should estimate.

(10) is zeta_dot = f(zeta) + S2 tau + D with f and S2 those of the controller's nominal model
(control/model.py: ``drift`` and ``acceleration_from_torque``) and tau the torque the controller is
told was applied. So D is everything the nominal model does not explain:

    D = zeta_dot_plant - f_model(zeta) - S2_model tau_applied

where zeta_dot_plant is the simulated robot's own derivative (control/plant.py, ``Plant.zeta_dot``) at
the true state, under the torque it really holds: the skid and slip terms, the parameter mismatch
(mass, inertia), the load torque, ripple and rolling resistance, and (in the loop) any difference
between the torque the drives hold and the one the controller was told. With the plant equal to the
model and no load it equals ``model.lumped_disturbance`` (the paper's closed form; tested).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from wmr.control.model import acceleration_from_torque, drift
from wmr.control.params import PlantParams, RobotParams
from wmr.control.plant import Plant
from wmr.control.types import SlipProfile

Array = NDArray[np.float64]


def true_lumped_disturbance(
    plant_params: PlantParams,
    slip: SlipProfile,
    model: RobotParams,
    t_plant: Array,
    phi: Array,
    v: Array,
    w: Array,
    tau_r: Array,
    tau_l: Array,
    told_r: Array | None = None,
    told_l: Array | None = None,
) -> tuple[Array, Array]:
    """(D_v in m/s^2, D_w in rad/s^2) per sample: the plant's zeta_dot at (t_plant, phi, v, w) under the
    held torques (tau_r, tau_l), minus the model's f(zeta) + S2 tau_told (``told``: the torque the
    controller was told was applied; default the held one, as in the pure simulation). A sample with a
    non-finite input is nan."""
    plant = Plant(plant_params, slip)
    told_r = tau_r if told_r is None else told_r
    told_l = tau_l if told_l is None else told_l
    n = t_plant.size
    d_v = np.full(n, math.nan)
    d_w = np.full(n, math.nan)
    isfinite = math.isfinite
    for k, row in enumerate(zip(t_plant.tolist(), phi.tolist(), v.tolist(), w.tolist(), strict=True)):
        t, ph, vk, wk = row
        tr, tl, cr, cl = float(tau_r[k]), float(tau_l[k]), float(told_r[k]), float(told_l[k])
        if not isfinite(t + ph + vk + wk + tr + tl + cr + cl):
            continue
        vd, wd = plant.zeta_dot(t, ph, vk, wk, tr, tl)
        fv, fw = drift(model, vk, wk)
        av, aw = acceleration_from_torque(model, cr, cl)
        d_v[k] = vd - fv - av
        d_w[k] = wd - fw - aw
    return d_v, d_w
