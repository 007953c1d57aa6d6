"""What the figures of ``wmr sim --plot`` hold, read off the matplotlib objects: the panels, the true
lumped disturbance beside the ESO's estimate, the slip and safety shading, the filtered torque; and the
true D against what the ESO converges to under a constant slip."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from matplotlib.axes import Axes
from wmr.control.disturbance import true_lumped_disturbance
from wmr.control.simulation import SimResult
from wmr.runtime.sim.plot_data import intervals, moving_average, plot_result, safety_intervals
from wmr.runtime.sim.report import Run
from wmr.runtime.sim.runs import run_one
from wmr.runtime.sim.scenario import load_scenario

plt = pytest.importorskip("matplotlib.pyplot")

# A step slip (an icy patch) from 0.6 s to 1.2 s, raised-cosine ramps of 0.1 s, under model mismatch.
SLIP_YAML = """\
name: short-icy
duration_s: 2.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 1.0, vy_mps: 0.0}
slip: {kind: step, t1_s: 0.6, t2_s: 1.2, u_mps: 0.1, theta_r_radps: 2.0, theta_l_radps: 1.0, ramp_s: 0.1}
initial: reference
plant: {mass_scale: 1.2}
controller:
  kind: eso-asmc
  asmc: {switching: tanh, boundary_layer: 0.05}
"""
# A bumper press at 0.5 s: ESTOP; reset at 1.2 s (STOP), start at 1.3 s (RUN).
EVENT_YAML = """\
name: short-touch
duration_s: 2.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}
slip: {kind: none}
initial: reference
plant: {rolling_resistance: 0.015}
controller:
  kind: eso-asmc
  asmc: {switching: tanh, boundary_layer: 0.05}
events:
  - {kind: touch, at_s: 0.5, duration_s: 0.2}
  - {kind: command, at_s: 1.2, command: reset}
  - {kind: command, at_s: 1.3, command: start}
"""
# A constant slip (a sinusoid of zero amplitude: only its offsets), a drag torque and model mismatch,
# on a circle: D is constant once the robot runs on the reference.
CONSTANT_YAML = """\
name: constant-slip
duration_s: 5.0
dt_s: 0.002
trajectory: {kind: circle, radius_m: 1.0, omega_radps: -0.5}
slip: {kind: sinusoid, freq_hz: 0.5, u_offset: 0.05, theta_r_offset: 1.0, theta_l_offset: 0.4}
initial: reference
plant: {mass_scale: 1.2, inertia_scale: 1.3, load_torque_nm: [0.4, 0.4]}
controller:
  kind: eso-asmc
  asmc: {switching: tanh, boundary_layer: 0.05}
"""


def _run(tmp_path: Path, text: str, kind: str = "eso-asmc", loop: bool = False) -> Run:
    path = tmp_path / f"{text.split()[1]}.yaml"
    path.write_text(text)
    return run_one(load_scenario(str(path)), kind, loop=loop, twin=False)


def _result(run: Run) -> SimResult:
    res = plot_result(run)
    assert res is not None
    return res


@pytest.fixture(scope="module")
def slip_results(tmp_path_factory: pytest.TempPathFactory) -> list[SimResult]:
    d = tmp_path_factory.mktemp("slip")
    return [_result(_run(d, SLIP_YAML, kind)) for kind in ("asmc", "eso-asmc")]


@pytest.fixture(scope="module")
def event_result(tmp_path_factory: pytest.TempPathFactory) -> SimResult:
    return _result(_run(tmp_path_factory.mktemp("event"), EVENT_YAML))


@pytest.fixture(autouse=True)
def _closed() -> Iterator[None]:
    yield
    plt.close("all")


def _legend_texts(ax: Axes) -> list[str]:
    legend = ax.get_legend()
    return [t.get_text() for t in legend.get_texts()] if legend is not None else []


def test_comparison_figure_panels_and_slip_shading(slip_results: list[SimResult]) -> None:
    from wmr.runtime.sim.plot_style import SLIP_LABEL
    from wmr.runtime.sim.plots import comparison_figure

    fig = comparison_figure(slip_results, "short-icy")
    assert len(fig.axes) == 8  # a, b, c, d, e (2 stacked), f (2 stacked)
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert titles == [
        "(a) Trajectory",
        "(b) Position error",
        "(c) Linear velocity",
        "(d) Angular velocity",
        "(e) Velocity tracking error",
        "(f) Wheel torque",
    ]
    assert all(ax.get_ylabel().endswith(")") for ax in fig.axes)  # every axis has a unit
    time_axes = fig.axes[1:]
    for ax in time_axes:  # every time axis: the slip hatched over [0.5, 1.3] (its ramps included)
        hatched = [p for p in ax.patches if p.get_hatch() == "///"]
        assert len(hatched) == 1, ax.get_ylabel()
        x0, x1 = hatched[0].get_x(), hatched[0].get_x() + hatched[0].get_width()
        assert 0.45 < x0 < 0.55 and 1.25 < x1 < 1.35, (x0, x1)
    assert not fig.axes[0].patches  # the trajectory is not a time axis
    assert SLIP_LABEL in _legend_texts(fig.axes[1])
    assert not any(t.startswith("supervisor") for t in _legend_texts(fig.axes[1]))  # a pure run: no states


def test_torque_panel_raw_and_filtered(slip_results: list[SimResult]) -> None:
    from wmr.runtime.sim.plots import comparison_figure

    fig = comparison_figure(slip_results, "short-icy", "f")
    top, bottom = fig.axes
    assert (top.get_ylabel(), bottom.get_ylabel()) == ("tau_r (N m)", "tau_l (N m)")
    texts = _legend_texts(top)
    assert "raw (thin)" in texts
    assert any("20 ms centred moving average (11 samples)" in t for t in texts)  # 2 ms steps: 11 samples
    for ax, key in ((top, "tau_r"), (bottom, "tau_l")):
        for r in slip_results:
            raw = [ln for ln in ax.lines if np.array_equal(ln.get_ydata(), r.signals[key])]
            assert len(raw) == 1 and raw[0].get_linewidth() < 1.0 and raw[0].get_alpha() < 0.5
            bold = [ln for ln in ax.lines if ln.get_label() == r.controller]
            assert len(bold) == 1 and bold[0].get_linewidth() > 1.5
            smooth, n = moving_average(r.signals["t"], r.signals[key], 0.020)
            assert n == 11
            np.testing.assert_allclose(bold[0].get_ydata(), smooth)


def test_disturbance_figure_truth_and_estimate(slip_results: list[SimResult]) -> None:
    from wmr.runtime.sim.plots import disturbance_figure
    from wmr.runtime.sim.plots_disturbance import TRUTH_LABEL, estimate_label

    assert disturbance_figure(slip_results[:1], "short-icy") is None  # asmc has no ESO
    fig = disturbance_figure(slip_results, "short-icy")
    assert fig is not None
    assert len(fig.axes) == 3  # one column (eso-asmc): D_v, D_w, the adaptive gains
    eso = slip_results[1]
    for ax, ch, unit in zip(fig.axes[:2], "vw", ("m/s²", "rad/s²"), strict=True):
        assert ax.get_ylabel() == f"D_{ch} ({unit})"
        lines = {ln.get_label(): ln for ln in ax.lines}
        assert {TRUTH_LABEL, estimate_label(ch)} <= set(lines)
        np.testing.assert_array_equal(lines[TRUTH_LABEL].get_ydata(), eso.signals[f"d_true_{ch}"])
        np.testing.assert_array_equal(lines[estimate_label(ch)].get_ydata(), eso.signals[f"d_hat_{ch}"])
        assert lines[estimate_label(ch)].get_zorder() > lines[TRUTH_LABEL].get_zorder()  # over the truth
        assert [p.get_hatch() for p in ax.patches] == ["///"]  # the slip shaded here too
    # The truth is what the ESO sees: on the icy patch the estimate follows it.
    s = eso.signals
    patch = (s["t"] > 0.8) & (s["t"] < 1.1)
    assert np.abs(s["d_true_w"][patch]).max() > 0.1
    assert (
        np.abs(s["d_hat_w"][patch] - s["d_true_w"][patch]).mean() < 0.2 * np.abs(s["d_true_w"][patch]).mean()
    )


def test_event_run_shades_the_supervisor_states(event_result: SimResult) -> None:
    from wmr.runtime.sim.plot_style import STATE_COLOURS
    from wmr.runtime.sim.plots import comparison_figure, disturbance_figure

    spans = safety_intervals(event_result.signals)
    assert [state for _, _, state in spans] == ["ESTOP", "STOP"]
    (e0, e1, _), (s0, s1, _) = spans
    assert 0.49 < e0 < 0.52 and e1 == pytest.approx(s0) and 1.19 < s0 < 1.23 and 1.29 < s1 < 1.33
    from matplotlib.colors import to_rgba

    fig = comparison_figure([event_result], "short-touch")
    for ax in fig.axes[1:]:
        colours = [p.get_facecolor()[:3] for p in ax.patches]
        assert colours == [to_rgba(STATE_COLOURS["ESTOP"])[:3], to_rgba(STATE_COLOURS["STOP"])[:3]]
        assert not [p for p in ax.patches if p.get_hatch()]  # no slip in this scenario
    assert {"supervisor ESTOP", "supervisor STOP"} <= set(_legend_texts(fig.axes[1]))
    dist = disturbance_figure([event_result], "short-touch")
    assert dist is not None and len(dist.axes) == 3
    assert len(dist.axes[0].patches) == 2 and "supervisor ESTOP" in _legend_texts(dist.axes[0])


def test_runs_that_differ_get_a_strip_each(event_result: SimResult) -> None:
    from wmr.runtime.sim.plots import comparison_figure

    other = SimResult("pi", event_result.dt_s, dict(event_result.signals))
    codes = other.signals["safety_state"].copy()
    codes[other.signals["t"] > 1.0] = 0.0  # back to RUN earlier than the first run
    other.signals["safety_state"] = codes
    fig = comparison_figure([event_result, other], "short-touch", "b")
    ax = fig.axes[0]
    heights = sorted({round(p.get_height(), 3) for p in ax.patches})
    assert heights == [0.08]  # strips in axes fraction, not full height
    assert {t.get_text() for t in ax.texts} == {"eso-asmc", "pi"}


def test_constant_slip_truth_is_what_the_eso_converges_to(tmp_path: Path) -> None:
    """Constant slip, drag and mismatch: the linear ESO is unbiased for a constant D, so once it has
    converged (w_o = 20 rad/s: ~0.5 s; the last 2 s are taken) its estimate is the true D to within
    0.5 % at every sample in the pure simulation (measured: < 0.08 %), and on the mean within 1 % in the
    loop (noisy, quantised encoders; measured: 0.1 %). A wrong truth (the slip alone, without the
    mismatch and the drag) misses by more than 100 %."""
    for loop, tol in ((False, 0.005), (True, 0.01)):
        run = _run(tmp_path, CONSTANT_YAML, loop=loop)
        s = _result(run).signals
        late = s["t"] > 3.0
        for ch in "vw":
            truth, est = s[f"d_true_{ch}"][late], s[f"d_hat_{ch}"][late]
            assert abs(truth.mean()) > 0.1, (loop, ch)  # a disturbance worth estimating
            if loop:
                assert abs(est.mean() - truth.mean()) < tol * abs(truth.mean()), (
                    ch,
                    est.mean(),
                    truth.mean(),
                )
            else:
                assert np.abs(est - truth).max() < tol * abs(truth.mean()), (ch, est, truth)
        if not loop:
            sc = run.scenario
            wrong_v, _ = true_lumped_disturbance(
                sc.setup.plant_params.unloaded(sc.model), sc.setup.slip, sc.model, s["t"], s["phi"], s["v"],
                s["w"], s["tau_r"], s["tau_l"],
            )  # fmt: skip
            miss = np.abs(wrong_v[late] - s["d_hat_v"][late]).mean()
            assert miss > abs(s["d_true_v"][late].mean())


def test_intervals_and_moving_average() -> None:
    t = np.arange(10) * 0.1
    mask = np.array([0, 1, 1, 0, 0, 1, 0, 0, 1, 1], dtype=bool)
    np.testing.assert_allclose(intervals(t, mask), [(0.1, 0.3), (0.5, 0.6), (0.8, 1.0)])
    assert intervals(t, np.zeros(10, dtype=bool)) == []
    y = np.where(np.arange(101) < 50, 0.0, 1.0)
    tt = np.arange(101) * 0.002
    smooth, n = moving_average(tt, y, 0.020)
    assert n == 11 and smooth[0] == 0.0 and smooth[-1] == 1.0
    assert smooth[49] == pytest.approx(5 / 11) and smooth[50] == pytest.approx(6 / 11)  # centred: no lag
    flat, _ = moving_average(tt, np.full(101, 3.0), 0.020)
    np.testing.assert_allclose(flat, 3.0)  # the shortened windows at the ends are not biased


def test_a_lone_peak_clips_the_disturbance_axis_and_says_so(slip_results: list[SimResult]) -> None:
    from wmr.runtime.sim.plots import disturbance_figure

    eso = slip_results[1]
    sig = dict(eso.signals)
    sig["d_true_v"] = sig["d_true_v"].copy()
    sig["d_true_v"][400] = 1e3  # one tick: a quick stop's brake torque the controller was not told of
    fig = disturbance_figure([SimResult("eso-asmc", eso.dt_s, sig)], "spike")
    assert fig is not None
    ax_v, ax_w = fig.axes[:2]
    assert "y clipped to the 0.5-99.5 % range" in ax_v.get_title() and "1e+03" in ax_v.get_title()
    assert ax_v.get_ylim()[1] < 10.0
    assert "clipped" not in ax_w.get_title()  # the other channel keeps its full range
