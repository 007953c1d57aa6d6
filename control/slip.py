"""Skid/slip profiles p0(t) = (u, theta_r, theta_l) with their exact time derivatives.

The observer and the closed-loop tests need disturbances that are bounded with a bounded derivative
(the paper's assumption on p0), so every profile here is smooth or piecewise linear and its
derivative is given analytically. sample() is plain float math, cheap enough for a 1 kHz loop.

Every profile also says when its slip ends, ``active_until_s`` (the settling time of ``wmr sim`` is
measured from there): 0 when it never slips, inf when it never ends (periodic, random), the time
after which the profile is exactly zero (step, csv), and for the paper's decaying exponentials the
time its slowest channel (e^-t) has fallen to 1 % of its start, ln 100 = 4.61 s.
"""

from __future__ import annotations

import math
import random
from bisect import bisect_right
from collections.abc import Iterable, Mapping
from dataclasses import MISSING, dataclass, field, fields
from typing import Any

from wmr.control.checks import check_finite_init_fields as _check_finite
from wmr.control.timed_csv import MAX_CSV_ROWS, check_timed_columns, parse_timed_csv
from wmr.control.types import NO_SLIP, SlipProfile, SlipSample

#: ``_new(SlipSample, (...))`` is ``SlipSample(...)`` without the NamedTuple's generated __new__ (a Python
#: frame, a third of a sample's cost): every field given, in order.
_new = tuple.__new__
_exp = math.exp  # one global read a call, not two

__all__ = [
    "MAX_CSV_ROWS",
    "PAPER_SLIP_END_S",
    "CsvSlip",
    "NoSlip",
    "PaperSlip",
    "RandomSlip",
    "ScaledSlip",
    "SinusoidSlip",
    "StepSlip",
    "make_slip",
    "parse_slip_csv",
    "slip_active_until_s",
]

_TWO_PI = 2.0 * math.pi
#: When the paper's slip counts as ended: its slowest channel, e^-t, is down to 1 % (t = ln 100).
PAPER_SLIP_END_S = math.log(100.0)


def slip_active_until_s(profile: SlipProfile) -> float:
    """When ``profile``'s slip ends (its ``active_until_s``); a profile that does not say: never (inf)."""
    value = getattr(profile, "active_until_s", math.inf)
    return float(value) if isinstance(value, int | float) else math.inf


@dataclass(frozen=True, slots=True)
class NoSlip:
    """Pure rolling: p0 = 0."""

    @property
    def name(self) -> str:
        return "none"

    @property
    def active_until_s(self) -> float:
        return 0.0

    def sample(self, t_s: float) -> SlipSample:
        return NO_SLIP


@dataclass(frozen=True, slots=True)
class PaperSlip:
    """Section 5 of the paper: u = 0.5 e^-t, theta_r/l = 0.5 e^-3t +/- 0.1 e^-t; zero for t < 0."""

    @property
    def name(self) -> str:
        return "paper"

    @property
    def active_until_s(self) -> float:
        """Never exactly zero: taken to end when e^-t (the slowest channel) reaches 1 % of its start."""
        return PAPER_SLIP_END_S

    def sample(self, t_s: float) -> SlipSample:
        if t_s < 0.0:
            return NO_SLIP
        e1 = _exp(-t_s)
        e3 = e1 * e1 * e1
        return _new(
            SlipSample,
            (
                0.5 * e1,
                0.5 * e3 + 0.1 * e1,
                0.5 * e3 - 0.1 * e1,
                -0.5 * e1,
                -1.5 * e3 - 0.1 * e1,
                -1.5 * e3 + 0.1 * e1,
            ),
        )


@dataclass(frozen=True, slots=True)
class StepSlip:
    """An icy patch: full values on [t1_s, t2_s], raised-cosine edges on [t1 - ramp, t1], [t2, t2 + ramp].

    The cosine edges keep the derivative bounded (peak pi/(2 ramp) times the value); zero outside
    [t1_s - ramp_s, t2_s + ramp_s].
    """

    t1_s: float
    t2_s: float
    u_mps: float
    theta_r_radps: float
    theta_l_radps: float
    ramp_s: float = 0.1

    def __post_init__(self) -> None:
        _check_finite(self)
        if not self.ramp_s > 0.0:
            raise ValueError(f"ramp_s must be > 0, got {self.ramp_s!r}")
        if not self.t2_s >= self.t1_s:
            raise ValueError(f"t2_s must be >= t1_s ({self.t1_s!r}), got {self.t2_s!r}")

    @property
    def name(self) -> str:
        return "step"

    @property
    def active_until_s(self) -> float:
        """The end of the falling edge, t2 + ramp (0 when every value is zero)."""
        if self.u_mps == 0.0 and self.theta_r_radps == 0.0 and self.theta_l_radps == 0.0:
            return 0.0
        return self.t2_s + self.ramp_s

    def _envelope(self, t_s: float) -> tuple[float, float]:
        """(e, de/dt) of the 0..1 window."""
        r = self.ramp_s
        if t_s <= self.t1_s - r or t_s >= self.t2_s + r:
            return 0.0, 0.0
        if t_s < self.t1_s:
            a = math.pi * (t_s - self.t1_s + r) / r
            return 0.5 - 0.5 * math.cos(a), 0.5 * math.pi / r * math.sin(a)
        if t_s > self.t2_s:
            a = math.pi * (t_s - self.t2_s) / r
            return 0.5 + 0.5 * math.cos(a), -0.5 * math.pi / r * math.sin(a)
        return 1.0, 0.0

    def sample(self, t_s: float) -> SlipSample:
        e, de = self._envelope(t_s)
        if e == 0.0:
            return NO_SLIP
        u, tr, tl = self.u_mps, self.theta_r_radps, self.theta_l_radps
        return _new(SlipSample, (e * u, e * tr, e * tl, de * u, de * tr, de * tl))


@dataclass(frozen=True, slots=True)
class SinusoidSlip:
    """Periodic slip, one frequency for all channels: value = offset + amp sin(2 pi f t + phase)."""

    # Float fields with defaults, as the trajectories declare theirs: declarations, not logic.
    freq_hz: float
    u_amp: float = 0.0
    theta_r_amp: float = 0.0
    theta_l_amp: float = 0.0
    u_offset: float = 0.0
    theta_r_offset: float = 0.0
    theta_l_offset: float = 0.0
    phase_rad: float = 0.0
    _w: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_finite(self)
        if not self.freq_hz > 0.0:
            raise ValueError(f"freq_hz must be > 0, got {self.freq_hz!r}")
        object.__setattr__(self, "_w", _TWO_PI * self.freq_hz)

    @property
    def name(self) -> str:
        return "sinusoid"

    @property
    def active_until_s(self) -> float:
        """Periodic: never ends (0 when every amplitude and offset is zero)."""
        values = (self.u_amp, self.theta_r_amp, self.theta_l_amp, self.u_offset)
        if all(v == 0.0 for v in (*values, self.theta_r_offset, self.theta_l_offset)):
            return 0.0
        return math.inf

    def sample(self, t_s: float) -> SlipSample:
        w = self._w
        a = w * t_s + self.phase_rad
        s, c = math.sin(a), w * math.cos(a)
        return _new(
            SlipSample,
            (
                self.u_offset + self.u_amp * s,
                self.theta_r_offset + self.theta_r_amp * s,
                self.theta_l_offset + self.theta_l_amp * s,
                self.u_amp * c,
                self.theta_r_amp * c,
                self.theta_l_amp * c,
            ),
        )


# One band-limited channel: amplitudes, angular frequencies (rad/s), phases (rad).
_Components = tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]


def _draw_channel(rng: random.Random, bound: float, bandwidth_hz: float, n: int) -> _Components:
    """n sinusoids, frequency uniform in (0, bandwidth], amplitudes summing to the bound."""
    freqs = [_TWO_PI * bandwidth_hz * (1.0 - rng.random()) for _ in range(n)]
    phases = [_TWO_PI * rng.random() for _ in range(n)]
    weights = [0.25 + rng.random() for _ in range(n)]
    total = sum(weights)
    return tuple(bound * wt / total for wt in weights), tuple(freqs), tuple(phases)


def _eval_channel(comp: _Components, bound: float, t_s: float) -> tuple[float, float]:
    value = rate = 0.0
    for amp, w, ph in zip(*comp, strict=True):
        a = w * t_s + ph
        value += amp * math.sin(a)
        rate += amp * w * math.cos(a)
    # The amplitudes sum to the bound; the clamp only absorbs float rounding of that sum.
    return min(bound, max(-bound, value)), rate


@dataclass(frozen=True, slots=True)
class RandomSlip:
    """Seeded, band-limited random slip: each channel is a sum of n_components sinusoids.

    |u| <= u_max and |theta_r|, |theta_l| <= theta_max hold exactly (amplitudes sum to the bound);
    the derivative is bounded by 2 pi bandwidth_hz times the bound. Same seed, same profile.
    """

    seed: int
    u_max: float
    theta_max: float
    bandwidth_hz: float
    n_components: int = 8
    _channels: tuple[_Components, _Components, _Components] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_finite(self)
        for label in ("u_max", "theta_max"):
            if not getattr(self, label) >= 0.0:
                raise ValueError(f"{label} must be >= 0, got {getattr(self, label)!r}")
        if not self.bandwidth_hz > 0.0:
            raise ValueError(f"bandwidth_hz must be > 0, got {self.bandwidth_hz!r}")
        if not self.n_components >= 1:
            raise ValueError(f"n_components must be >= 1, got {self.n_components!r}")
        rng = random.Random(self.seed)
        bounds = (self.u_max, self.theta_max, self.theta_max)
        chans = tuple(_draw_channel(rng, b, self.bandwidth_hz, self.n_components) for b in bounds)
        object.__setattr__(self, "_channels", chans)

    @property
    def name(self) -> str:
        return "random"

    @property
    def active_until_s(self) -> float:
        """Never ends (0 when both bounds are zero)."""
        return 0.0 if self.u_max == 0.0 and self.theta_max == 0.0 else math.inf

    def sample(self, t_s: float) -> SlipSample:
        cu, cr, cl = self._channels
        u, du = _eval_channel(cu, self.u_max, t_s)
        tr, dtr = _eval_channel(cr, self.theta_max, t_s)
        tl, dtl = _eval_channel(cl, self.theta_max, t_s)
        return _new(SlipSample, (u, tr, tl, du, dtr, dtl))


_CSV_COLUMNS = ("t", "u", "theta_r", "theta_l")


class CsvSlip:
    """Slip through timed points (t, u, theta_r, theta_l), linearly interpolated.

    The derivative is the segment slope (the right-hand segment at a knot, the last segment at the
    end). Outside [t0, tN] the profile is zero (NO_SLIP): recorded slip only exists where measured.
    """

    __slots__ = ("_name", "_slopes", "_t", "_v")

    def __init__(
        self,
        t: Iterable[float],
        u: Iterable[float],
        theta_r: Iterable[float],
        theta_l: Iterable[float],
        name: str = "csv",
    ) -> None:
        cols = [[float(v) for v in col] for col in (t, u, theta_r, theta_l)]
        ts = cols[0]
        if len({len(c) for c in cols}) != 1:
            raise ValueError(f"t, u, theta_r, theta_l must have equal lengths, got {[len(c) for c in cols]}")
        if len(ts) < 2:
            raise ValueError(f"need at least 2 points, got {len(ts)}")
        check_timed_columns(_CSV_COLUMNS, cols)
        self._name = name
        self._t = tuple(ts)
        self._v = tuple(zip(cols[1], cols[2], cols[3], strict=True))
        self._slopes = tuple(
            tuple((b - a) / (ts[i + 1] - ts[i]) for a, b in zip(self._v[i], self._v[i + 1], strict=True))
            for i in range(len(ts) - 1)
        )

    @classmethod
    def from_points(
        cls,
        t: Iterable[float],
        u: Iterable[float],
        theta_r: Iterable[float],
        theta_l: Iterable[float],
        name: str = "csv",
    ) -> CsvSlip:
        """Build from sequences or arrays of timed points (the caller reads any file)."""
        return cls(t, u, theta_r, theta_l, name)

    @property
    def name(self) -> str:
        return self._name

    @property
    def active_until_s(self) -> float:
        """The last time of the file: zero after it."""
        return self._t[-1]

    def sample(self, t_s: float) -> SlipSample:
        ts = self._t
        if not ts[0] <= t_s <= ts[-1]:
            return NO_SLIP
        i = min(bisect_right(ts, t_s) - 1, len(ts) - 2)
        dt = t_s - ts[i]
        (u, tr, tl), (du, dtr, dtl) = self._v[i], self._slopes[i]
        return _new(SlipSample, (u + du * dt, tr + dtr * dt, tl + dtl * dt, du, dtr, dtl))


def parse_slip_csv(text: str, name: str = "csv", max_rows: int = MAX_CSV_ROWS) -> CsvSlip:
    """Parse CSV text with columns t,u,theta_r,theta_l (header optional; blank and '#' lines skipped).

    Raises ValueError naming the 1-based line of a bad row, a non-finite value, a non-increasing t,
    or the row past ``max_rows`` (the runtime also bounds the file's size; a bad line is echoed cut).
    """
    t, u, tr, tl = parse_timed_csv(text, _CSV_COLUMNS, max_rows, 2)
    return CsvSlip(t, u, tr, tl, name)


@dataclass(frozen=True, slots=True)
class ScaledSlip:
    """Another profile multiplied by a constant factor (for slip-magnitude sweeps)."""

    base: SlipProfile
    factor: float

    def __post_init__(self) -> None:
        if not math.isfinite(self.factor):
            raise ValueError(f"factor must be finite, got {self.factor!r}")

    @property
    def name(self) -> str:
        return f"{self.base.name}*{self.factor:g}"

    @property
    def active_until_s(self) -> float:
        return 0.0 if self.factor == 0.0 else slip_active_until_s(self.base)

    def sample(self, t_s: float) -> SlipSample:
        k = self.factor
        u, tr, tl, du, dtr, dtl = self.base.sample(t_s)
        return _new(SlipSample, (k * u, k * tr, k * tl, k * du, k * dtr, k * dtl))


_KINDS: dict[str, Any] = {
    "paper": PaperSlip,
    "none": NoSlip,
    "step": StepSlip,
    "sinusoid": SinusoidSlip,
    "random": RandomSlip,
}


def make_slip(kind: str, params: Mapping[str, float]) -> SlipProfile:
    """Build a slip profile by kind name (config files); unknown kinds or parameters are ValueErrors.

    Integer parameters (seed, n_components) must be integral numbers.
    """
    cls = _KINDS.get(kind)
    if cls is None:
        raise ValueError(f"unknown slip kind {kind!r}, expected one of {sorted(_KINDS)}")
    init = [f for f in fields(cls) if f.init]
    allowed = [f.name for f in init]
    for key in params:
        if key not in allowed:
            raise ValueError(f"unknown parameter {key!r} for slip {kind!r}, allowed: {allowed}")
    missing = [f.name for f in init if f.default is MISSING and f.name not in params]
    if missing:
        raise ValueError(f"missing parameters {missing} for slip {kind!r}")
    kwargs: dict[str, float | int] = {}
    for f in init:
        if f.name not in params:
            continue
        value = float(params[f.name])
        if f.type in ("int", int):
            if not value.is_integer():
                raise ValueError(f"{f.name} must be an integer, got {params[f.name]!r}")
            kwargs[f.name] = int(value)
        else:
            kwargs[f.name] = value
    profile: SlipProfile = cls(**kwargs)
    return profile
