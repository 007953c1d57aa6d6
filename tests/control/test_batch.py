"""The vectorised Monte Carlo (control/batch_*.py, control/mc_draws.py, control/montecarlo.py)
reproduces the scalar classes, is deterministic per seed and counts divergence."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from wmr.control.batch_plant import Array, BatchPlant
from wmr.control.mc_draws import TRAJECTORIES, BatchSlip, draw_runs, noise_ticks, run_noise
from wmr.control.metrics import compute_metrics, divergence_bound_m
from wmr.control.montecarlo import KINDS, run_monte_carlo, run_setup, scalar_run
from wmr.control.plant import Plant

DURATION_S = 1.5


@pytest.fixture(scope="module")
def batch3():  # type: ignore[no-untyped-def]
    draws = draw_runs(3, 11, DURATION_S)
    return draws, run_monte_carlo(draws, record=True)


def test_draws_differ_between_runs(batch3) -> None:  # type: ignore[no-untyped-def]
    draws, _ = batch3
    assert len(set(draws.mass_scale.tolist())) == 3
    assert np.all((draws.mass_scale >= 0.8) & (draws.mass_scale <= 1.3))
    assert np.all((draws.inertia_scale >= 0.8) & (draws.inertia_scale <= 1.4))
    assert np.all(np.abs(draws.load_r) <= 2.0)


@pytest.mark.parametrize("kind", KINDS)
def test_batch_reproduces_the_scalar_classes(batch3, kind: str) -> None:  # type: ignore[no-untyped-def]
    """Every run and its twin, both ways: Plant + the scalar controller against the batch, to 1e-9."""
    draws, res = batch3
    c = res.kinds.index(kind)
    for i in range(draws.n):
        for twin in (0, 1):
            ref = scalar_run(draws, i, kind, twin=bool(twin))
            for key, values in ref.items():
                got = res.signals[key][:, twin, c, i]
                assert got.shape == values.shape
                np.testing.assert_allclose(got, values, rtol=0.0, atol=1e-9, err_msg=f"{kind} run {i} {key}")


@pytest.mark.parametrize("kind", KINDS)
def test_batch_metrics_are_control_metrics(batch3, kind: str) -> None:  # type: ignore[no-untyped-def]
    draws, res = batch3
    c = res.kinds.index(kind)
    n = round(DURATION_S / res.dt_s)
    t = np.arange(n + 1) * res.dt_s
    r, b = 0.06, 0.20
    for i in range(draws.n):
        run, twin = scalar_run(draws, i, kind), scalar_run(draws, i, kind, twin=True)
        traj = TRAJECTORIES[int(draws.trajectory[i])]
        xd = np.array([traj.sample(tk).x_m for tk in t])
        yd = np.array([traj.sample(tk).y_m for tk in t])
        zeros = np.zeros_like(t)
        m = compute_metrics(
            t, run["x"], run["y"], xd, yd, zeros, zeros, run["tau_r"], run["tau_l"],
            (run["v"] + b * run["w"]) / r, (run["v"] - b * run["w"]) / r,
        )  # fmt: skip
        e = np.hypot(xd - run["x"], yd - run["y"])
        dist = np.hypot(run["x"] - twin["x"], run["y"] - twin["y"])
        k_ss = round(0.8 * n)
        expected = {
            "rmse_m": m.rmse_m,
            "max_error_m": m.max_error_m,
            "torque_tv": m.torque_tv,
            "energy_j": m.energy_j,
            "steady_state_error_m": float(np.sqrt(np.mean(e[k_ss:] ** 2))),
            "disturbance_rms_m": float(np.sqrt(np.mean(dist**2))),
            "disturbance_max_m": float(dist.max()),
        }
        for name, value in expected.items():
            assert res.metrics[name][c, i] == pytest.approx(value, rel=1e-9, abs=1e-12), name
        assert not res.diverged[c, i]


def test_batch_plant_substeps_match_plant() -> None:
    """Open loop, dt = 5 ms in 1 ms substeps, slip, load, ripple and rolling resistance."""
    draws = draw_runs(2, 5, 2.0)
    bs = BatchSlip(draws)

    def slip(t: float, out: Array) -> None:
        out[:] = bs.sample(t)

    setups = [run_setup(draws, i, 0.005) for i in range(2)]
    p = setups[0].plant_params.robot
    batch = BatchPlant(
        (2,),
        p,
        mass_kg=np.array([s.plant_params.robot.mass_kg for s in setups]),
        inertia_kgm2=np.array([s.plant_params.robot.inertia_kgm2 for s in setups]),
        slip=slip,
        slip_shape=(2,),
        load_torque_nm=(draws.load_r, draws.load_l),
        load_ripple_nm=(draws.ripple_nm, draws.ripple_nm),
        load_ripple_hz=draws.ripple_hz,
        rolling_resistance=draws.rolling,
    )
    plants = []
    for s in setups:
        pl = Plant(s.plant_params, s.slip)
        pl.reset(0.1, -0.2, 0.3, 0.5, -0.4)
        plants.append(pl)
    batch.reset(0.1, -0.2, 0.3, 0.5, -0.4)
    for k in range(400):
        tr, tl = 3.0 * math.sin(0.01 * k), 2.0 * math.cos(0.013 * k)
        batch.step(np.array([tr, tr]), np.array([tl, tl]), 0.005)
        for pl in plants:
            pl.step(tr, tl, 0.005)
    for i, pl in enumerate(plants):
        st = pl.state()
        got = (batch.x_p[i], batch.y_p[i], batch.phi[i], batch.v[i], batch.w[i])
        assert got == pytest.approx((st.x_p_m, st.y_p_m, st.phi_rad, st.v_mps, st.w_radps), abs=1e-9)
    assert batch.t == pytest.approx(2.0)


def test_deterministic_per_seed_and_independent_of_run_count() -> None:
    a = run_monte_carlo(draw_runs(4, 3, 0.5))
    b = run_monte_carlo(draw_runs(4, 3, 0.5))
    c = run_monte_carlo(draw_runs(2, 3, 0.5))  # the first two runs of the same seed
    d = run_monte_carlo(draw_runs(4, 4, 0.5))
    for name in a.metrics:
        np.testing.assert_array_equal(a.metrics[name], b.metrics[name])
        np.testing.assert_allclose(c.metrics[name], a.metrics[name][:, :2], rtol=1e-12, atol=1e-15)
    assert not np.array_equal(a.metrics["rmse_m"], d.metrics["rmse_m"])
    # A shard (what each process of --jobs runs) is the same runs.
    draws = draw_runs(4, 3, 0.5)
    e = run_monte_carlo(draws.shard(2, 4))
    np.testing.assert_allclose(e.metrics["rmse_m"], a.metrics["rmse_m"][:, 2:], rtol=1e-12)


def _absurd(draws, value: tuple[float, float, float]):  # type: ignore[no-untyped-def]
    """Run 1 of ``draws`` with an icy patch of ``value`` (u, theta_r, theta_l) from 0.2 s to the end."""
    icy = draws.icy_value.copy()
    icy[:, 1] = value
    return replace(
        draws, icy_value=icy, icy_t1=np.full(draws.n, 0.2), icy_t2=np.full(draws.n, draws.duration_s)
    )


def test_divergence_is_counted() -> None:
    """Wheels spinning 300 rad/s faster than rolling (delta_v = 18 m/s) for 6 s: the body barely moves
    while the path goes on at >= 1 m/s; the paper's controllers and PI end more than 5 m behind it.
    slip-asmc feeds the slip forward and keeps up; a lateral skid of 10 m/s loses it too."""
    draws = draw_runs(3, 1, 7.0)
    res = run_monte_carlo(_absurd(draws, (0.0, 300.0, 300.0)))
    slip_asmc = res.kinds.index("slip-asmc")
    assert [res.diverged[c, 1] for c in range(len(res.kinds))] == [
        c != slip_asmc for c in range(len(res.kinds))
    ]
    summary = res.summary()
    for kind in KINDS:
        assert summary[kind]["diverged"] == (0 if kind == "slip-asmc" else 1)
        assert summary[kind]["rmse_m"]["max"] is not None  # the others still have statistics
    skid = run_monte_carlo(_absurd(draws, (10.0, 0.0, 0.0)), ("slip-asmc",))
    assert skid.diverged[0].tolist() == [False, True, False]


def test_the_divergence_bound_is_twice_the_initial_error_beyond_5_m() -> None:
    """wmr.control.metrics.divergence_bound_m, as wmr sim: a run that starts 6 m off its reference and
    converges is not diverged for starting there (the bound is 12 m); 5 m alone would flag it."""
    draws = draw_runs(2, 2, 3.0)
    far = draws.offset.copy()
    far[:, 0] = (6.0, 0.0, 0.0)
    res = run_monte_carlo(replace(draws, offset=far), ("pi",))
    assert res.metrics["max_error_m"][0, 0] > 5.0
    assert not res.diverged[0, 0]
    assert divergence_bound_m(6.0) == 12.0


def test_batch_slip_and_noise_are_the_runs_own() -> None:
    """BatchSlip at the plant's sample times is each run's DrawnSlip; noise_ticks is run_noise."""
    draws = draw_runs(6, 9, 2.0)
    bs = BatchSlip(draws)
    for k in range(4001):
        t = k * 0.0005
        got = bs.sample(t)
        if k % 97 == 0:
            for i in range(draws.n):
                np.testing.assert_allclose(
                    got[:, i], tuple(draws.run_slip(i).sample(t)), rtol=0.0, atol=1e-12
                )
    ticks = np.array(list(noise_ticks(draws, 2500, chunk=1000)))  # (2500, 8, N)
    for i in range(draws.n):
        np.testing.assert_array_equal(ticks[:, :, i], run_noise(draws, i, 2500) * draws.noise_sigma[:, i])
