"""Robot parameters (Table 1 of the paper) and the paper's simulation gains.

Source: Gao et al., "Adaptive Sliding Mode Trajectory Tracking Control for WMR Considering
Skidding and Slipping via Extended State Observer", Energies 2019, 12(17), 3305, Table 1 and Section 5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from wmr.control.checks import check_fields


@dataclass(frozen=True, slots=True)
class RobotParams:
    """Physical parameters of the differential-drive robot, SI units.

    ``inertia_kgm2`` is the platform's yaw inertia about its centroid C (our choice: the paper
    does not say; a CAD tool such as Adams reports it about the centre of mass).
    """

    mass_kg: float = 76.0
    inertia_kgm2: float = 4.8
    wheel_inertia_kgm2: float = 0.00072
    wheel_radius_m: float = 0.06
    half_track_m: float = 0.20
    centroid_offset_m: float = 0.18

    def __post_init__(self) -> None:
        check_fields(self, math.isfinite, "finite")
        positive = ("mass_kg", "inertia_kgm2", "wheel_radius_m", "half_track_m")
        check_fields(self, lambda v: v > 0.0, "> 0", names=positive)
        if self.wheel_inertia_kgm2 < 0.0 or self.centroid_offset_m < 0.0:
            raise ValueError("wheel_inertia_kgm2 and centroid_offset_m must be >= 0")

    @property
    def m11(self) -> float:
        """Reduced inertia of the forward channel, M_bar[0,0] = m + 2 I_w / r^2 (kg)."""
        return self.mass_kg + 2.0 * self.wheel_inertia_kgm2 / self.wheel_radius_m**2

    @property
    def m22(self) -> float:
        """Reduced inertia of the yaw channel about P, M_bar[1,1] = I + m d^2 + 2 I_w b^2 / r^2 (kg m^2)."""
        p = self
        return (
            p.inertia_kgm2
            + p.mass_kg * p.centroid_offset_m**2
            + (2.0 * p.wheel_inertia_kgm2 * p.half_track_m**2 / p.wheel_radius_m**2)
        )

    def scaled(self, mass: float = 1.0, inertia: float = 1.0) -> RobotParams:
        """A copy with mass and yaw inertia scaled (model-mismatch scenarios)."""
        return replace(self, mass_kg=self.mass_kg * mass, inertia_kgm2=self.inertia_kgm2 * inertia)


#: Table 1 of the paper.
PAPER_ROBOT = RobotParams()


@dataclass(frozen=True, slots=True)
class KinematicGains:
    """Gains of the kinematic law (13): k1 (along-track), k2 (cross-track), k3 (heading)."""

    k1: float = 1.0
    k2: float = 1.5
    k3: float = 2.2

    def __post_init__(self) -> None:
        check_fields(self, lambda v: math.isfinite(v) and v > 0.0, "finite and > 0", "kinematic gain ")


@dataclass(frozen=True, slots=True)
class PlantParams:
    """The simulated robot's physics: the true robot and what its load and floor do to it. SI units.

    One value, validated here once, from the configuration or scenario file to the plant
    (control/plant.py), the simulated world (drivers/sim) and the pure simulation
    (control/simulation.py), so that none of them copies (or checks) the bundle field by field.

    ``robot``: the true robot (the controller's model may differ); ``load_torque_nm``: a constant torque
    on each wheel (right, left: a slope, a drag); ``load_ripple_nm``: a sinusoidal one on top, at
    ``load_ripple_hz``; ``rolling_resistance``: the floor's coefficient Crr, in [0, 1);
    ``friction_mu``: the floor's friction, which bounds what the drives' quick stop can brake (0: not
    limited; the plant itself does not model traction, its skid and slip are the slip profile's).
    """

    robot: RobotParams = PAPER_ROBOT
    load_torque_nm: tuple[float, float] = (0.0, 0.0)
    load_ripple_nm: tuple[float, float] = (0.0, 0.0)
    load_ripple_hz: float = 0.0
    rolling_resistance: float = 0.0
    friction_mu: float = 0.0

    def __post_init__(self) -> None:
        if not (len(self.load_torque_nm) == 2 and all(math.isfinite(x) for x in self.load_torque_nm)):
            raise ValueError(f"load_torque_nm must be 2 finite numbers, got {self.load_torque_nm!r}")
        if not (
            len(self.load_ripple_nm) == 2
            and all(math.isfinite(x) for x in self.load_ripple_nm)
            and math.isfinite(self.load_ripple_hz)
            and self.load_ripple_hz >= 0.0
        ):
            raise ValueError("load_ripple_nm and load_ripple_hz must be finite, load_ripple_hz >= 0")
        if not (math.isfinite(self.rolling_resistance) and 0.0 <= self.rolling_resistance < 1.0):
            raise ValueError(f"rolling_resistance must be in [0, 1), got {self.rolling_resistance!r}")
        if not (math.isfinite(self.friction_mu) and self.friction_mu >= 0.0):
            raise ValueError(f"friction_mu must be finite and >= 0, got {self.friction_mu!r}")

    def unloaded(self, robot: RobotParams) -> PlantParams:
        """``robot`` on the same floor without load, ripple or rolling resistance (a run's twin)."""
        return PlantParams(robot, friction_mu=self.friction_mu)


#: Table 1's robot, unloaded, on a floor that does not limit braking.
PAPER_PLANT = PlantParams()
