"""The kinematic tracking law (13) and its time derivative (14), for the axle midpoint P.

(12)-(13) are the unicycle tracking law (Kanayama), exact for P, the point without lateral velocity.
The derivative is the full chain rule of (13): (14) of the paper drops the k3 v_d_dot sin(phi_e) term,
which matters only when v_d varies; (15) assumes v_d constant and is not used.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from wmr.control.params import KinematicGains
from wmr.control.types import Measurement, Reference

_new = tuple.__new__  # a NamedTuple without its generated __new__ (a Python frame): every field, in order

_TWO_PI = 2.0 * math.pi
_PI = math.pi
_cos, _sin = math.cos, math.sin  # one global read a call, not two


def wrap_angle(a: float) -> float:
    """Wrap to [-pi, pi). (a + pi) % 2pi can round up to 2pi just below -pi: that maps to -pi too."""
    w = (a + math.pi) % _TWO_PI - math.pi
    return -math.pi if w >= math.pi else w


class KinematicOutput(NamedTuple):
    """zeta_c = (v_c, w_c), its derivative and the tracking error q_e of (11) in the robot frame."""

    v_c: float
    w_c: float
    v_c_dot: float
    w_c_dot: float
    x_e: float
    y_e: float
    phi_e: float


class KinematicLaw:
    """zeta_c of (13) from the pose error; zeta_c_dot by (14) with q_e_dot from (12)."""

    def __init__(self, gains: KinematicGains | None = None) -> None:
        self.gains = gains if gains is not None else KinematicGains()
        self._k1 = self.gains.k1
        self._k2 = self.gains.k2
        self._k3 = self.gains.k3

    def compute(self, m: Measurement, ref: Reference) -> KinematicOutput:
        k1, k2, k3 = self._k1, self._k2, self._k3
        phi = m.phi_rad
        c, s = _cos(phi), _sin(phi)
        dx = ref.x_m - m.x_m
        dy = ref.y_m - m.y_m
        xe = c * dx + s * dy
        ye = c * dy - s * dx
        pe = (ref.phi_rad - phi + _PI) % _TWO_PI - _PI  # wrap_angle, inline (a call less per tick)
        if pe >= _PI:
            pe = -_PI
        vd, wd = ref.v_mps, ref.w_radps
        cpe, spe = _cos(pe), _sin(pe)
        w = m.w_radps
        lateral = k2 * ye + k3 * spe
        v_c = vd * cpe + k1 * xe
        w_c = wd + vd * lateral
        # q_e_dot of (12), the robot's yaw rate taken as the encoder w.
        xe_dot = vd * cpe - m.v_mps + ye * w
        ye_dot = vd * spe - xe * w
        pe_dot = wd - w
        v_c_dot = ref.v_dot * cpe - vd * spe * pe_dot + k1 * xe_dot
        w_c_dot = ref.w_dot + ref.v_dot * lateral + vd * (k2 * ye_dot + k3 * cpe * pe_dot)
        return _new(KinematicOutput, (v_c, w_c, v_c_dot, w_c_dot, xe, ye, pe))
