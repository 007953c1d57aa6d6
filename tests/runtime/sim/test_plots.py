"""Tests for wmr.runtime.sim.plots: PNGs written and valid, per-panel files, disturbance figure, no matplotlib."""

from __future__ import annotations

import importlib
import pathlib
import sys

import numpy as np
import pytest
from wmr.control.simulation import SIGNALS, SimResult

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
PANEL_FILES = (
    "a-trajectory",
    "b-position-error",
    "c-linear-velocity",
    "d-angular-velocity",
    "e-velocity-error",
    "f-torque",
)


def _synthetic(name: str, lag: float, eso: bool, n: int = 200) -> SimResult:
    """A plausible circle-tracking run: the robot converges from the origin onto x = sin t, y = cos t."""
    t = np.linspace(0.0, 10.0, n)
    decay = np.exp(-lag * t)
    s = {k: np.zeros(n) for k in SIGNALS}
    s["t"] = t
    s["x_d"], s["y_d"], s["phi_d"] = np.sin(t), np.cos(t), -t
    s["x"], s["y"] = s["x_d"] * (1.0 - decay), s["y_d"] * (1.0 - decay)
    s["phi"] = -t * (1.0 - decay)
    s["v_d"], s["w_d"] = np.ones(n), -np.ones(n)
    s["v"], s["w"] = 1.0 - decay, -(1.0 - decay)
    s["v_c"], s["w_c"] = s["v"] + 0.1 * decay, s["w"] - 0.1 * decay
    s["v_body"], s["w_body"] = s["v"], s["w"]
    s["tau_r"] = 0.5 * decay + 0.02 * np.sin(40.0 * t)
    s["tau_l"] = 0.3 * decay - 0.02 * np.sin(40.0 * t)
    s["psi_r_dot"], s["psi_l_dot"] = 10.0 * s["v"], 10.0 * s["v"]
    s["mu_v"], s["mu_w"] = 1.5 + 0.1 * (1.0 - decay), 1.5 + 0.05 * (1.0 - decay)
    if eso:
        s["d_hat_v"], s["d_hat_w"] = 0.5 * np.exp(-t), 0.3 * np.exp(-3.0 * t)
    return SimResult(name, float(t[1] - t[0]), s)


@pytest.fixture
def results() -> list[SimResult]:
    return [
        _synthetic("asmc", 0.8, eso=False),
        _synthetic("eso-asmc", 1.5, eso=True),
        _synthetic("pi", 0.5, eso=False),
    ]


def _assert_png(path: pathlib.Path) -> None:
    assert path.is_file(), path
    data = path.read_bytes()
    assert len(data) > len(PNG_MAGIC)
    assert data[:8] == PNG_MAGIC, path


def test_comparison_figures_written(tmp_path: pathlib.Path, results: list[SimResult]) -> None:
    pytest.importorskip("matplotlib")
    plt = pytest.importorskip("matplotlib.pyplot")
    from wmr.runtime.sim.plots import write_comparison_figures

    before = set(plt.get_fignums())
    out = tmp_path / "nested" / "figs"  # created on demand
    paths = write_comparison_figures(results, out, "circle")

    expected = [out / "circle.png"] + [out / f"circle-{p}.png" for p in PANEL_FILES]
    assert paths == expected
    for p in paths:
        _assert_png(p)
    assert sorted(out.iterdir()) == sorted(expected)
    assert set(plt.get_fignums()) == before  # every figure closed


def test_single_result_and_unknown_controller(tmp_path: pathlib.Path) -> None:
    pytest.importorskip("matplotlib")
    from wmr.runtime.sim.plots import write_comparison_figures

    paths = write_comparison_figures([_synthetic("custom", 1.0, eso=False, n=50)], tmp_path, "s1")
    assert len(paths) == 7
    for p in paths:
        _assert_png(p)


def test_colours_fixed_per_controller(results: list[SimResult]) -> None:
    from wmr.runtime.sim.plots import CONTROLLER_COLOURS, _colours

    c = _colours(results)
    assert c == {k: CONTROLLER_COLOURS[k] for k in ("asmc", "eso-asmc", "pi")}
    # order of the runs does not change the colours; unknown names get distinct spare colours
    assert _colours(results[::-1]) == c
    extra = _colours([*results, _synthetic("foo", 1.0, False, 10), _synthetic("bar", 1.0, False, 10)])
    assert len(set(extra.values())) == 5


def test_disturbance_figure_only_with_estimate(tmp_path: pathlib.Path, results: list[SimResult]) -> None:
    pytest.importorskip("matplotlib")
    from wmr.runtime.sim.plots import write_disturbance_figure

    assert write_disturbance_figure(results[0], tmp_path, "circle") is None  # asmc: d_hat == 0
    assert write_disturbance_figure(results[2], tmp_path, "circle") is None  # pi
    assert list(tmp_path.iterdir()) == []
    path = write_disturbance_figure(results[1], tmp_path / "d", "circle")
    assert path == tmp_path / "d" / "circle-disturbance.png"
    _assert_png(path)


def test_bad_input_rejected(tmp_path: pathlib.Path) -> None:
    from wmr.runtime.sim.plots import write_comparison_figures

    with pytest.raises(ValueError, match="at least one"):
        write_comparison_figures([], tmp_path, "x")
    bad = _synthetic("asmc", 1.0, eso=False, n=20)
    del bad.signals["tau_l"]
    with pytest.raises(ValueError, match="tau_l"):
        write_comparison_figures([bad], tmp_path, "x")
    assert list(tmp_path.iterdir()) == []


def test_missing_matplotlib(
    tmp_path: pathlib.Path, results: list[SimResult], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    monkeypatch.setitem(sys.modules, "matplotlib.pyplot", None)
    monkeypatch.delitem(sys.modules, "wmr.runtime.sim.plots", raising=False)
    plots = importlib.import_module("wmr.runtime.sim.plots")  # the import itself must not need matplotlib

    msg = r"plotting needs matplotlib: pip install 'wmr-runtime\[plot\]'"
    with pytest.raises(RuntimeError, match=msg):
        plots.write_comparison_figures(results, tmp_path / "out", "circle")
    with pytest.raises(RuntimeError, match=msg):
        plots.write_disturbance_figure(results[1], tmp_path / "out", "circle")
    assert not (tmp_path / "out").exists()
