"""The tracking controller's interface: what every controller of control/ is given, returns and reports.

It sits beside Measurement and Reference (control/types.py), not beside the plant: the runtime's loop,
the pure simulation, the Monte Carlo's scalar reference and the benches drive a controller through this
and nothing else.

The diagnostics (commanded rates, tracking error, disturbance estimates, adaptive gains) are a value
the step returns, ``ControllerStatus``, not attributes the caller reads afterwards: a telemetry sample
or a metric holds exactly what the step computed, and nothing outside the controller can change it.
It is a NamedTuple, like the other hot-path values: one small immutable object per tick.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

from wmr.control.types import Measurement, Reference, WheelTorques


class ControllerStatus(NamedTuple):
    """What a controller step computed besides the torque (telemetry, plots, metrics).

    v_c, w_c: the commanded forward and yaw rates (the kinematic law's zeta_c); x_e, y_e, phi_e: the
    tracking error in the robot frame; d_hat_v, d_hat_w: the ESO's disturbance estimates; mu_hat_v,
    mu_hat_w: the adaptive switching gains. A controller without an observer or adaptive gain (PI)
    reports zeros for them. A refused step (invalid inputs) reports the status it had before.
    """

    v_c: float
    w_c: float
    x_e: float
    y_e: float
    phi_e: float
    d_hat_v: float
    d_hat_w: float
    mu_hat_v: float
    mu_hat_w: float


#: ``fast_new(ControllerStatus, (v_c, ...))`` is ``ControllerStatus(v_c, ...)`` (and likewise for
#: WheelTorques) built without the NamedTuple's generated ``__new__`` (a Python frame): a third of the
#: cost, for the controllers' per-tick values (bench/controller_step.py). Every field must be given, in
#: order: no defaults, no check.
fast_new = tuple.__new__

#: Every diagnostic zero: PI's status after a reset, and the template for the others'.
ZERO_STATUS = ControllerStatus(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

#: What update() returns: the torque command and the status it was computed with. A plain tuple (not a
#: NamedTuple): building it costs a tenth of a NamedTuple's constructor, and callers unpack it.
ControlStep = tuple[WheelTorques, ControllerStatus]


class TrackingController(Protocol):
    """What the loop needs of a controller.

    ``update`` computes this tick's torque and status; ``applied`` tells it the torque really applied
    (after limits and safety); ``reset`` restarts it from the measured velocity. ``status`` is the
    status as of the last update or reset: the runtime reads it as the tick ends, since a
    re-engagement may have reset the controller after its update.
    """

    name: str

    @property
    def status(self) -> ControllerStatus: ...

    def reset(self, v_mps: float = 0.0, w_radps: float = 0.0) -> None: ...

    def applied(self, tau_r_nm: float, tau_l_nm: float) -> None: ...

    def update(self, m: Measurement, ref: Reference, dt_s: float) -> ControlStep: ...
