"""The Monte Carlo's distributions: what each run draws, and its slip both vectorised and scalar.

Run i draws everything from its own generators, ``numpy.random.SeedSequence(seed, spawn_key=(i,))``
spawned in two (parameters, sensor noise), so run i is the same whatever the number of runs: a
20-run Monte Carlo is the first 20 runs of the 1000-run one. The distributions (docs/model.md,
"Monte Carlo"), with T the run's duration:

- trajectory: uniform among the paper's circle (x = sin t, y = cos t), the paper's line (x = y = t)
  and a figure-eight (Gerono, a = 2 m, period 20 s);
- start: moving on the reference at its velocity; half the runs exactly on it, half offset by
  U(-0.1, 0.1) m in x and y and U(-0.1, 0.1) rad in heading;
- random slip (wmr.control.slip.RandomSlip's construction): each channel a sum of 4 sinusoids, frequency
  U(0, B], B ~ U(0.1, 2) Hz, random phases, amplitudes summing to the bound: |u| <= U(0, 0.2) m/s,
  |theta_r|, |theta_l| <= U(0, 2) rad/s;
- an icy patch with probability 1/2 (wmr.control.slip.StepSlip, 0.1 s raised-cosine edges): from
  U(0.2, 0.7) T for U(0.05, 0.15) T, u ~ U(-0.2, 0.2) m/s, theta_r, theta_l ~ U(0, 3) rad/s each;
- plant mismatch: mass x U(0.8, 1.3), yaw inertia x U(0.8, 1.4) (the controllers keep Table 1);
- load: a constant torque U(-2, 2) N m on each wheel (independent), a ripple of U(0, 0.5) N m at
  U(0.5, 2) Hz on both, rolling resistance U(0, 0.02);
- sensor noise, white and Gaussian at every tick, its sigma drawn per run: wheel rates U(0, 0.05)
  rad/s each, position U(0, 2) mm, heading U(0, 2) mrad, gyro U(0, 0.01) rad/s, the slip and skid
  estimates U(0, 0.01) m/s.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
from wmr.control.batch_plant import Array
from wmr.control.params import PAPER_ROBOT, PlantParams
from wmr.control.trajectories import PAPER_CIRCLE, PAPER_LINE, FigureEight
from wmr.control.types import SlipSample, Trajectory

#: The trajectories a run picks from (index = McDraws.trajectory).
TRAJECTORIES: tuple[Trajectory, ...] = (PAPER_CIRCLE, PAPER_LINE, FigureEight(a_m=2.0, period_s=20.0))
N_COMPONENTS = 4
ICY_RAMP_S = 0.1
#: Noise channels, in this order: wheel rates (right, left), x, y, phi, v_slip, u_skid, gyro.
NOISE_CHANNELS = ("psi_r_dot", "psi_l_dot", "x", "y", "phi", "v_slip", "u_skid", "yaw_rate")
_TWO_PI = 2.0 * math.pi
NDArrayInt = np.ndarray[tuple[int], np.dtype[np.int64]]


@dataclass(frozen=True, slots=True)
class McDraws:
    """What N runs drew; every field an array over the runs (slip components: (3, K, N))."""

    seed: int
    duration_s: float
    trajectory: NDArrayInt
    offset: Array  # (3, N): x, y, phi added to the reference's start pose
    amp: Array  # (3, K, N) channels u, theta_r, theta_l
    omega: Array
    phase: Array
    bound: Array  # (3, N)
    icy_t1: Array
    icy_t2: Array
    icy_value: Array  # (3, N), zero without a patch
    mass_scale: Array
    inertia_scale: Array
    load_r: Array
    load_l: Array
    ripple_nm: Array
    ripple_hz: Array
    rolling: Array
    noise_sigma: Array  # (8, N), NOISE_CHANNELS
    first_run: int = 0  # index of the first run (a shard of a larger Monte Carlo)

    @property
    def n(self) -> int:
        return int(self.mass_scale.size)

    def shard(self, start: int, stop: int) -> McDraws:
        """Runs start .. stop - 1 (same draws, same noise streams: the runs are independent)."""
        cut: dict[str, Any] = {
            f.name: getattr(self, f.name)[..., start:stop]
            for f in fields(self)
            if isinstance(getattr(self, f.name), np.ndarray)
        }
        return replace(self, **cut, first_run=self.first_run + start)

    def plant_params(self, i: int) -> PlantParams:
        """Run i's plant as one scalar value (for wmr.control.plant.Plant): the nominal robot scaled,
        its load, ripple and rolling resistance (the batch plant takes the same draws as arrays)."""
        return PlantParams(
            PAPER_ROBOT.scaled(float(self.mass_scale[i]), float(self.inertia_scale[i])),
            (float(self.load_r[i]), float(self.load_l[i])),
            (float(self.ripple_nm[i]), float(self.ripple_nm[i])),
            float(self.ripple_hz[i]),
            float(self.rolling[i]),
        )

    def run_slip(self, i: int) -> DrawnSlip:
        """Run i's slip as a scalar SlipProfile (for wmr.control.plant.Plant)."""
        return DrawnSlip(
            tuple(
                tuple((float(a), float(w), float(p)) for a, w, p in zip(*comps, strict=True))
                for comps in zip(self.amp[:, :, i], self.omega[:, :, i], self.phase[:, :, i], strict=True)
            ),
            tuple(float(b) for b in self.bound[:, i]),
            float(self.icy_t1[i]),
            float(self.icy_t2[i]),
            tuple(float(v) for v in self.icy_value[:, i]),
        )


def _streams(seed: int, i: int) -> tuple[np.random.Generator, np.random.Generator]:
    params, noise = np.random.SeedSequence(seed, spawn_key=(i,)).spawn(2)
    return np.random.Generator(np.random.PCG64(params)), np.random.Generator(np.random.PCG64(noise))


def _draw_one(g: np.random.Generator, duration_s: float) -> dict[str, object]:
    u = g.uniform
    traj = int(g.integers(len(TRAJECTORIES)))
    offset = [u(-0.1, 0.1), u(-0.1, 0.1), u(-0.1, 0.1)] if u() < 0.5 else [0.0, 0.0, 0.0]
    bw = u(0.1, 2.0)
    bound = [u(0.0, 0.2), u(0.0, 2.0), u(0.0, 2.0)]
    amp, omega, phase = [], [], []
    for b in bound:
        freqs = _TWO_PI * bw * (1.0 - g.random(N_COMPONENTS))
        phases = _TWO_PI * g.random(N_COMPONENTS)
        weights = 0.25 + g.random(N_COMPONENTS)
        amp.append(b * weights / weights.sum())
        omega.append(freqs)
        phase.append(phases)
    icy = u() < 0.5
    t1 = u(0.2, 0.7) * duration_s
    t2 = t1 + u(0.05, 0.15) * duration_s
    icy_value = [u(-0.2, 0.2), u(0.0, 3.0), u(0.0, 3.0)]
    if not icy:
        icy_value = [0.0, 0.0, 0.0]
    return {
        "trajectory": traj,
        "offset": offset,
        "amp": amp,
        "omega": omega,
        "phase": phase,
        "bound": bound,
        "icy_t1": t1,
        "icy_t2": t2,
        "icy_value": icy_value,
        "mass_scale": u(0.8, 1.3),
        "inertia_scale": u(0.8, 1.4),
        "load_r": u(-2.0, 2.0),
        "load_l": u(-2.0, 2.0),
        "ripple_nm": u(0.0, 0.5),
        "ripple_hz": u(0.5, 2.0),
        "rolling": u(0.0, 0.02),
        "noise_sigma": [
            u(0, 0.05),
            u(0, 0.05),
            u(0, 2e-3),
            u(0, 2e-3),
            u(0, 2e-3),
            u(0, 0.01),
            u(0, 0.01),
            u(0, 0.01),
        ],
    }


def draw_runs(n: int, seed: int, duration_s: float) -> McDraws:
    """The parameters of runs 0 .. n-1 for ``seed`` (the module docstring lists the distributions)."""
    if n < 1:
        raise ValueError(f"the Monte Carlo needs at least 1 run, got {n}")
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f"duration_s must be > 0, got {duration_s!r}")
    runs = [_draw_one(_streams(seed, i)[0], duration_s) for i in range(n)]

    def col(key: str) -> Array:
        stacked: Array = np.array([r[key] for r in runs], dtype=np.float64)
        return np.moveaxis(stacked, 0, -1).copy()

    trajectory: NDArrayInt = np.array([r["trajectory"] for r in runs], dtype=np.int64)
    return McDraws(
        seed=seed,
        duration_s=duration_s,
        trajectory=trajectory,
        offset=col("offset"),
        amp=col("amp"),
        omega=col("omega"),
        phase=col("phase"),
        bound=col("bound"),
        icy_t1=col("icy_t1"),
        icy_t2=col("icy_t2"),
        icy_value=col("icy_value"),
        mass_scale=col("mass_scale"),
        inertia_scale=col("inertia_scale"),
        load_r=col("load_r"),
        load_l=col("load_l"),
        ripple_nm=col("ripple_nm"),
        ripple_hz=col("ripple_hz"),
        rolling=col("rolling"),
        noise_sigma=col("noise_sigma"),
    )


def noise_ticks(draws: McDraws, steps: int, chunk: int = 1000) -> Iterator[Array]:
    """Sensor noise for ``steps`` ticks, scaled by each run's sigma: one (8, N) array per tick.

    Run i's noise is its own generator's stream, so it does not depend on the number of runs. Each
    generator fills its run's row of a (N, chunk, 8) buffer in place (one call per run and chunk);
    a tick gathers its (N, 8) slice, 64 contiguous bytes per run, into a new (8, N) array.
    """
    gens = [_streams(draws.seed, draws.first_run + i)[1] for i in range(draws.n)]
    raw: Array = np.empty((draws.n, chunk, len(NOISE_CHANNELS)))
    sigma = draws.noise_sigma
    done = 0
    while done < steps:
        m = min(chunk, steps - done)
        for i, g in enumerate(gens):
            g.standard_normal(out=raw[i, :m])
        for j in range(m):
            yield np.multiply(raw[:, j].T, sigma)
        done += m


def run_noise(draws: McDraws, i: int, steps: int) -> Array:
    """Run i's unit noise, (steps, 8): what noise_chunks gives run i."""
    out: Array = _streams(draws.seed, draws.first_run + i)[1].standard_normal((steps, len(NOISE_CHANNELS)))
    return out


def _envelope(t: float | Array, t1: Array, t2: Array) -> tuple[Array, Array]:
    """wmr.control.slip.StepSlip._envelope over arrays of t1 <= t2: (e, de/dt), the product of the rising
    edge (0 before t1 - ramp, 1 from t1) and the falling edge (1 until t2, 0 from t2 + ramp)."""
    r = ICY_RAMP_S
    a = np.minimum(np.maximum((t - t1 + r) / r, 0.0), 1.0)
    a *= np.pi
    f = np.minimum(np.maximum((t - t2) / r, 0.0), 1.0)
    f *= np.pi
    up, down = 0.5 - 0.5 * np.cos(a), 0.5 + 0.5 * np.cos(f)
    k = 0.5 * math.pi / r
    return up * down, k * (np.sin(a) * down - up * np.sin(f))


def _sum_first(a: Array, out: Array) -> None:
    """out = the sum of a over its first axis (a few components: additions beat a reduction)."""
    np.add(a[0], a[1], out=out)
    for part in a[2:]:
        out += part


class BatchSlip:
    """The N runs' slip at t, vectorised: (6, N). Successive calls the same dt apart (as a plant step
    makes them, h/2) rotate the sinusoids' phasors in place instead of calling sin and cos,
    re-anchored exactly every ``REANCHOR`` calls (the rotation's rounding stays below 1e-13)."""

    REANCHOR = 64

    def __init__(self, draws: McDraws) -> None:
        # (K, 3, N): a sum over the components is K - 1 contiguous additions.
        self._amp = np.ascontiguousarray(np.moveaxis(draws.amp, 1, 0))
        self._omega = np.ascontiguousarray(np.moveaxis(draws.omega, 1, 0))
        self._phase = np.ascontiguousarray(np.moveaxis(draws.phase, 1, 0))
        self._ampw = self._amp * self._omega
        self._bound = draws.bound
        # Every run's patch (zero without one).
        self._has_icy = bool(np.any(draws.icy_value != 0.0))
        self._t1, self._t2 = draws.icy_t1, draws.icy_t2
        self._icy = draws.icy_value
        r = ICY_RAMP_S
        self._events = np.sort(np.concatenate((self._t1 - r, self._t1, self._t2, self._t2 + r)))
        self._patch_key = (-1, -1)
        self._plateau: Array = np.zeros_like(self._icy)
        self._edge: NDArrayInt = np.zeros(0, dtype=np.int64)
        self._t = math.nan
        self._since = 0
        self._sin: Array = np.zeros_like(self._amp)
        self._cos: Array = np.zeros_like(self._amp)
        self._tmp = (np.empty_like(self._amp), np.empty_like(self._amp))
        self._rot_dt = math.nan
        self._rot: tuple[Array, Array] = (self._sin, self._cos)

    def _phasors(self, t: float) -> tuple[Array, Array]:
        dt = t - self._t
        s, c = self._sin, self._cos
        if self._since < self.REANCHOR and dt > 0.0 and abs(dt - self._rot_dt) <= 1e-12 * max(1.0, dt):
            cr, sr = self._rot
            t1, t2 = self._tmp
            np.multiply(s, sr, out=t1)
            np.multiply(c, sr, out=t2)
            s *= cr
            s += t2  # sin(a + b) = sin a cos b + cos a sin b
            c *= cr
            c -= t1  # cos(a + b) = cos a cos b - sin a sin b
            self._since += 1
        else:
            a = self._omega * t + self._phase
            np.sin(a, out=s)
            np.cos(a, out=c)
            self._since = 0
            if dt > 0.0 and dt != self._rot_dt:
                self._rot_dt = dt
                self._rot = (np.cos(self._omega * dt), np.sin(self._omega * dt))
        self._t = t
        return s, c

    def sample(self, t: float, out: Array | None = None) -> Array:
        """The (6, N) sample at t, into ``out`` when given."""
        s, c = self._phasors(t)
        res: Array = np.empty((6, self._amp.shape[-1])) if out is None else out
        t1, _ = self._tmp
        value, rate = res[:3], res[3:]
        np.multiply(self._amp, s, out=t1)
        _sum_first(t1, value)
        np.maximum(value, -self._bound, out=value)
        np.minimum(value, self._bound, out=value)
        np.multiply(self._ampw, c, out=t1)
        _sum_first(t1, rate)
        if self._has_icy:
            plateau, edge = self._patch_state(t)
            value += plateau
            if edge.size:
                e, de = _envelope(t, self._t1[edge], self._t2[edge])
                icy = self._icy[:, edge]
                value[:, edge] += e * icy
                rate[:, edge] += de * icy
        return res

    def _patch_state(self, t: float) -> tuple[Array, NDArrayInt]:
        """The icy patches at t: the value of those on their plateau [t1, t2] (envelope 1, rate 0) and
        the runs on an edge (t1 - ramp, t1) or (t2, t2 + ramp). Both change only at the patches' edge
        times: cached between two consecutive ones."""
        key = (int(np.searchsorted(self._events, t, "left")), int(np.searchsorted(self._events, t, "right")))
        if key != self._patch_key:
            t1, t2, r = self._t1, self._t2, ICY_RAMP_S
            on = (t1 <= t) & (t <= t2)
            self._plateau = self._icy * on
            self._edge = np.flatnonzero(~on & (t > t1 - r) & (t < t2 + r) & np.any(self._icy != 0.0, axis=0))
            self._patch_key = key
        return self._plateau, self._edge


@dataclass(frozen=True, slots=True)
class DrawnSlip:
    """One run's slip as a scalar SlipProfile: RandomSlip-like channels plus a StepSlip patch."""

    channels: tuple[tuple[tuple[float, float, float], ...], ...]  # per channel: (amp, omega, phase)
    bound: tuple[float, ...]
    icy_t1: float
    icy_t2: float
    icy_value: tuple[float, ...]

    @property
    def name(self) -> str:
        return "monte-carlo"

    def sample(self, t_s: float) -> SlipSample:
        vals: list[float] = []
        rates: list[float] = []
        for comps, b in zip(self.channels, self.bound, strict=True):
            value = rate = 0.0
            for amp, w, ph in comps:
                a = w * t_s + ph
                value += amp * math.sin(a)
                rate += amp * w * math.cos(a)
            vals.append(min(b, max(-b, value)))
            rates.append(rate)
        env = _envelope(t_s, np.array([self.icy_t1]), np.array([self.icy_t2]))
        e, de = float(env[0][0]), float(env[1][0])
        iv = self.icy_value
        return SlipSample(
            vals[0] + e * iv[0],
            vals[1] + e * iv[1],
            vals[2] + e * iv[2],
            rates[0] + de * iv[0],
            rates[1] + de * iv[1],
            rates[2] + de * iv[2],
        )


def reference_table(duration_s: float, dt_s: float) -> Array:
    """Every trajectory sampled at t_k = k dt, k = 0..n: shape (n + 1, 7, len(TRAJECTORIES))."""
    n = round(duration_s / dt_s)
    out: Array = np.array(
        [[tuple(tr.sample(k * dt_s))[:7] for tr in TRAJECTORIES] for k in range(n + 1)], dtype=np.float64
    )
    return np.ascontiguousarray(np.swapaxes(out, 1, 2))
