"""Torque and wheel-speed limits in wheel space, curvature-preserving.

When one wheel's torque would exceed the limit, both are scaled by the same factor, so the ratio
tau_r / tau_l (and with it the commanded turn) is kept. Non-finite torques become zero. The safety
supervisor builds on this; it always applies.
"""

from __future__ import annotations

import math


def limit_torques(tau_r: float, tau_l: float, limit_nm: float) -> tuple[float, float, bool]:
    """(tau_r, tau_l, limited): scaled together so that max(|tau_r|, |tau_l|) <= limit_nm."""
    if not (math.isfinite(tau_r) and math.isfinite(tau_l)):
        return 0.0, 0.0, True
    peak = max(abs(tau_r), abs(tau_l))
    if peak <= limit_nm:
        return tau_r, tau_l, False
    k = limit_nm / peak
    return tau_r * k, tau_l * k, True


def overspeed_brake(
    tau_r: float, tau_l: float, psi_r_dot: float, psi_l_dot: float, speed_limit_radps: float
) -> tuple[float, float, bool]:
    """Above the wheel-speed limit, torque that would speed a wheel up further is removed from both."""
    peak = max(abs(psi_r_dot), abs(psi_l_dot))
    if peak <= speed_limit_radps:
        return tau_r, tau_l, False
    # Keep only the components that slow the wheels down.
    r = tau_r if tau_r * psi_r_dot < 0.0 else 0.0
    left = tau_l if tau_l * psi_l_dot < 0.0 else 0.0
    return r, left, True
