"""Extended state observers for one velocity channel of (10): zeta_i_dot = g_i + D_i.

g_i = f_i(zeta) + (S2 tau_applied)_i is the known part; the observer estimates zeta_i (z1) and the
lumped disturbance D_i (z2). (10) is first order in zeta, so the consistent observer has two states
per channel; the paper's (19)-(20) write a third-order one (docs/model.md, "Observer").

Two forms:
- ``LinearEso``: Gao's bandwidth parameterisation (double pole at -w_o), designed in discrete time on
  the exact discrete model of the channel, so it is stable at any loop period and unbiased.
- ``FalEso``: Han's fal() form as in (20), beta2 fal(e, alpha, sigma), forward Euler. Its linear zone has
  the same gains as LinearEso; the discrete update is checked for stability at construction and at
  every new dt (ObserverUnstable names the limit).
"""

from __future__ import annotations

import math


class ObserverUnstable(ValueError):
    """The requested observer is not stable at this loop period."""


def fal(e: float, alpha: float, sigma: float) -> float:
    """Han's fal(): |e|^alpha sign(e) outside the linear zone |e| <= sigma, e / sigma^(1-alpha) inside."""
    ae = abs(e)
    if ae <= sigma:
        return e / float(sigma ** (1.0 - alpha))
    return math.copysign(float(ae**alpha), e)


def _check_positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")


class LinearEso:
    """Two-state linear ESO for one channel, designed in discrete time on the exact channel model.

    With g held over the period and D constant, the channel is exactly
    zeta[k+1] = zeta[k] + h (g[k] + D[k]), D[k+1] = D[k]. The observer is a current estimator on that
    model (predict with g, correct with the new measurement) whose two error poles are those of Gao's
    continuous bandwidth design mapped by z = e^{s h}: a double pole at p = e^{-w_o h}. That needs
    l1 = 1 - p^2, l2 = (1 - p)^2 / h; as h -> 0 these tend to 2 w_o h and w_o^2 h (beta1 = 2 w_o,
    beta2 = w_o^2). Stable for any period, and unbiased: a constant D is recovered exactly.
    """

    def __init__(self, bandwidth_radps: float) -> None:
        _check_positive("bandwidth_radps", bandwidth_radps)
        self.bandwidth_radps = bandwidth_radps
        self.z1 = 0.0
        self.z2 = 0.0
        self._dt = -1.0
        self._l1 = 0.0
        self._l2 = 0.0

    def reset(self, zeta: float, disturbance: float = 0.0) -> None:
        self.z1 = zeta
        self.z2 = disturbance

    def _discretise(self, dt: float) -> None:
        p = math.exp(-self.bandwidth_radps * dt)
        self._l1 = 1.0 - p * p
        self._l2 = (1.0 - p) ** 2 / dt
        self._dt = dt

    def update(self, y: float, g: float, dt: float) -> float:
        """Advance by dt with the known input g held over the past period; y is the new measurement.

        Returns D_hat.
        """
        if dt != self._dt:
            self._discretise(dt)
        d = self.z2
        predicted = self.z1 + dt * (g + d)
        innovation = y - predicted
        self.z1 = predicted + self._l1 * innovation
        self.z2 = d + self._l2 * innovation
        return self.z2


class FalEso:
    """Two-state nonlinear ESO of Han's form (20): z1_dot = z2 + g - b1 e, z2_dot = -b2 fal(e)."""

    def __init__(self, bandwidth_radps: float, alpha: float = 0.5, sigma: float = 0.01) -> None:
        _check_positive("bandwidth_radps", bandwidth_radps)
        _check_positive("sigma", sigma)
        if not (0.0 < alpha <= 1.0):
            raise ValueError(f"alpha must be in (0, 1], got {alpha!r}")
        self.bandwidth_radps = bandwidth_radps
        self.alpha = alpha
        self.sigma = sigma
        self.beta1 = 2.0 * bandwidth_radps
        # Same gain as the linear form inside the linear zone, lower outside (less peaking).
        self.beta2 = bandwidth_radps**2 * sigma ** (1.0 - alpha)
        self._lin = 1.0 / sigma ** (1.0 - alpha)
        self.z1 = 0.0
        self.z2 = 0.0
        self._dt_checked = -1.0

    def reset(self, zeta: float, disturbance: float = 0.0) -> None:
        self.z1 = zeta
        self.z2 = disturbance

    def check_stable(self, dt: float) -> None:
        """Forward Euler is stable iff |1 + lambda dt| < 1 for the poles of the linear zone (the steepest part).

        The linear zone has a double pole at -w_o, so the condition is w_o dt < 2 (and w_o dt < 1 for no
        oscillation of the discrete error, which is what we require: a ringing observer is no use).
        """
        w = self.bandwidth_radps
        if not (math.isfinite(dt) and dt > 0.0) or w * dt >= 1.0:
            raise ObserverUnstable(
                f"fal ESO with bandwidth {w:g} rad/s at dt = {dt:g} s: forward Euler needs "
                f"bandwidth * dt < 1 (here {w * dt:.3g}); lower the bandwidth or raise the loop rate"
            )

    def update(self, y: float, g: float, dt: float) -> float:
        if dt != self._dt_checked:
            self.check_stable(dt)
            self._dt_checked = dt
        e = self.z1 - y
        ae = abs(e)
        fe = e * self._lin if ae <= self.sigma else math.copysign(ae**self.alpha, e)
        z2 = self.z2
        self.z1 += dt * (z2 + g - self.beta1 * e)
        self.z2 = z2 - dt * self.beta2 * fe
        return self.z2


Eso = LinearEso | FalEso


def make_eso(kind: str, bandwidth_radps: float, alpha: float = 0.5, sigma: float = 0.01) -> Eso:
    if kind == "linear":
        return LinearEso(bandwidth_radps)
    if kind == "fal":
        return FalEso(bandwidth_radps, alpha, sigma)
    raise ValueError(f"observer kind must be 'linear' or 'fal', got {kind!r}")
