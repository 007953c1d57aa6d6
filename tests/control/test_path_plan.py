"""Tests for wmr.control.path_plan: every refusal with its reason, and over random polylines that the
sampled reference keeps the limits, starts at the start state, ends at rest on the last point, moves
continuously, reports consistent progress, splices without a jump and slows for slip.

Tolerances (stated once): speed, acceleration, lateral acceleration and wheel speed hold to 1e-9
(relative) at 1 ms samples, a 1 ms position step is at most v_max * 1 ms + 1e-8 m; the jerk is the second difference of the speed over 0.1 s (the
acceleration is constant between the plan's samples and steps by ~j_max times their spacing, so a
1 ms difference measures the step, not the jerk), within 1.5 j_max away from the ends (more than
1.5 s from them) and 4 j_max near them, where the smoothing window tapers to 0; from a moving start
the plan does not continue the start's own acceleration and, when it must brake at once, leaves the
first 3 a_max v_max / j_max metres unsmoothed, so there the jerk is not checked.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from wmr.control.path_plan import (
    JOIN_MERGE_M,
    PathError,
    PathLimits,
    SplicedTrajectory,
    TimedPath,
    check_path,
    plan_path,
)
from wmr.control.types import Reference, Trajectory

LIM = PathLimits()
REST = Reference(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
DT = 1e-3
REL = 1e-9
JERK_H_S = 0.1


def _samples(path: Trajectory, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
    ts = np.arange(t0, t1, DT)
    return ts, np.array([path.sample(float(t))[:7] for t in ts])


@st.composite
def polylines(draw: st.DrawFn) -> list[tuple[float, float]]:
    """2 to 8 points, the first ahead of the start (heading 0), each turn at most 115 degrees."""
    n = draw(st.integers(2, 8))
    heading = draw(st.floats(-1.0, 1.0))
    x, y = 0.0, 0.0
    out = []
    for _ in range(n):
        step = draw(st.floats(0.1, 1.0))
        x, y = x + step * math.cos(heading), y + step * math.sin(heading)
        out.append((x, y))
        heading += draw(st.floats(-2.0, 2.0))
    return out


# --- refusals ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("points", "speeds", "reason"),
    [
        ([(0.0, 0.0)], None, "at least 2 points"),
        ([(0.0, 0.0), (math.nan, 1.0)], None, "point 1 is not finite"),
        ([(0.0, 0.0), (1.0, math.inf)], None, "point 1 is not finite"),
        ([(1.0, 1.0), (1.0, 1.0), (1.0, 1.0)], None, "zero length"),
        ([(0.0, 0.0), (2000.0, 0.0)], None, "more than the 1000 m allowed"),
        ([(0.0, 0.0), (1.0, 2.0, 3.0)], None, "(x, y) pairs"),
        ([(0.0, 0.0), (1.0, 0.0)], [0.1], "one speed per point"),
        ([(0.0, 0.0), (1.0, 0.0)], [0.1, math.nan], "speed nan at point 1"),
        ([(0.0, 0.0), (1.0, 0.0)], [-0.1, 0.1], "speed -0.1 at point 0"),
        ([(0.0, 0.0), (1.0, 0.0)], [0.1, 0.0], "speed 0.0 at point 1"),
        ([(0.0, 0.0), (1.0, 0.0)], [0.1, 0.6], "<= v_max 0.5 m/s"),
    ],
)
def test_check_path_refuses_with_reason(
    points: list[tuple[float, ...]], speeds: list[float] | None, reason: str
) -> None:
    with pytest.raises(PathError) as e:
        check_path(points, speeds, LIM)
    assert reason in str(e.value)
    with pytest.raises(PathError):  # plan_path refuses the same
        plan_path(points, start=REST, limits=LIM, speeds=speeds)


def test_check_path_refuses_too_many_points() -> None:
    lim = PathLimits(max_points=5)
    with pytest.raises(PathError, match="at most 5 points, got 6"):
        check_path([(float(i), 0.0) for i in range(6)], limits=lim)


def test_check_path_drops_consecutive_duplicates_and_keeps_order() -> None:
    pts = [(0.0, 0.0), (0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 0.0)]
    assert check_path(pts) == [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 0.0)]
    assert isinstance(PathError("x"), ValueError)


@pytest.mark.parametrize(
    ("kwargs", "reason"),
    [
        ({"v_max_mps": 0.0}, "v_max_mps must be a finite number > 0"),
        ({"a_max_mps2": math.nan}, "a_max_mps2 must be a finite number > 0"),
        ({"half_track_m": -1.0}, "half_track_m must be"),
        ({"max_points": 1}, "max_points must be an integer >= 2"),
        ({"sample_step_m": 2.0}, "sample_step_m must be <= 1 m"),
    ],
)
def test_limits_are_validated(kwargs: dict[str, float], reason: str) -> None:
    with pytest.raises(ValueError, match=reason):
        PathLimits(**kwargs)  # type: ignore[arg-type]


def test_limits_default_to_the_paper_robot() -> None:
    assert (LIM.wheel_radius_m, LIM.half_track_m, LIM.wheel_speed_max_radps) == (0.06, 0.20, 30.0)


@pytest.mark.parametrize(
    ("start", "scale", "reason"),
    [
        (Reference(0.0, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0), 1.0, "must be finite"),
        (Reference(0.0, 0.0, 0.0, -0.1, 0.0, 0.0, 0.0), 1.0, "moves backwards"),
        (REST, 0.0, "slip_speed_scale must be in (0, 1]"),
        (REST, 1.5, "slip_speed_scale must be in (0, 1]"),
        (Reference(0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0), 1.0, "too fast for this path"),
    ],
)
def test_plan_refuses_bad_starts(start: Reference, scale: float, reason: str) -> None:
    with pytest.raises(PathError) as e:
        plan_path([(0.1, 0.0), (0.2, 0.0)], start=start, limits=LIM, slip_speed_scale=scale)
    assert reason in str(e.value)


def test_plan_refuses_a_path_already_reached_and_one_that_folds() -> None:
    with pytest.raises(PathError, match=f"within {JOIN_MERGE_M:g} m of the start"):
        plan_path([(0.01, 0.0), (0.0, 0.02)], start=REST, limits=LIM)
    with pytest.raises(PathError, match="turns back on itself from the start"):
        plan_path([(-1.0, 0.0), (-2.0, 0.0)], start=REST, limits=LIM)


# --- the planned motion ---------------------------------------------------------------------------


def _check_limits(path: TimedPath, scale: float = 1.0, from_rest: bool = True) -> np.ndarray:
    ts, r = _samples(path, -0.01, path.duration_s + 0.05)
    x, y, _, v, w, vd, _ = r.T
    tol = 1.0 + REL
    assert v.min() >= 0.0
    assert v.max() <= LIM.v_max_mps * scale * tol
    assert np.abs(vd).max() <= LIM.a_max_mps2 * tol
    assert np.abs(v * w).max() <= LIM.a_lat_max_mps2 * tol
    wheel = (
        np.maximum(np.abs(v + LIM.half_track_m * w), np.abs(v - LIM.half_track_m * w)) / LIM.wheel_radius_m
    )
    assert wheel.max() <= LIM.wheel_speed_max_radps * tol
    assert np.hypot(np.diff(x), np.diff(y)).max() <= LIM.v_max_mps * DT + 1e-8
    h = round(JERK_H_S / DT)
    jerk = np.abs(v[2 * h :] - 2.0 * v[h:-h] + v[: -2 * h]) / JERK_H_S**2
    tj = ts[h:-h]
    middle = (tj > 1.5) & (tj < path.duration_s - 1.5)
    if from_rest:
        assert jerk.max() <= 4.0 * LIM.j_max_mps3
        if middle.any():
            assert jerk[middle].max() <= 1.5 * LIM.j_max_mps3
    return r


@settings(max_examples=50, deadline=None)
@given(polylines(), st.sampled_from([0.0, 0.0, 0.15]))
def test_random_paths_keep_the_limits_and_end_at_rest(points: list[tuple[float, float]], v0: float) -> None:
    start = Reference(0.0, 0.0, 0.0, v0, 0.0, 0.0, 0.0)
    try:
        path = plan_path(points, start=start, limits=LIM)
    except PathError as e:  # only a start too fast for a sharp first turn may be refused
        assert v0 > 0.0 and "too fast" in str(e)
        return
    r = _check_limits(path, from_rest=v0 == 0.0)
    assert tuple(r[0][:5]) == pytest.approx(tuple(start[:5]))  # before t = 0: the start
    assert path.sample(0.0)[:4] == pytest.approx(start[:4], abs=1e-12)
    end = path.sample(path.duration_s + 1.0)
    assert (end.x_m, end.y_m) == pytest.approx(points[-1], abs=1e-9)
    assert end[3:7] == (0.0, 0.0, 0.0, 0.0)
    assert path.length_m >= math.dist((0.0, 0.0), points[-1]) - 1e-9


@settings(max_examples=30, deadline=None)
@given(polylines())
def test_reference_derivatives_are_consistent(points: list[tuple[float, float]]) -> None:
    path = plan_path(points, start=REST, limits=LIM)
    _, r = _samples(path, 0.0, path.duration_s)
    x, y, phi, v, w, _, _ = r.T
    # heading rate is w, position moves at v along the heading (central differences, 1 ms)
    assert np.abs(np.gradient(phi, DT)[1:-1] - w[1:-1]).max() < 5e-2
    vel = np.hypot(np.gradient(x, DT), np.gradient(y, DT))[1:-1]
    assert np.abs(vel - v[1:-1]).max() < 2e-3
    assert np.abs(np.diff(phi)).max() < 0.01  # continuous heading


@settings(max_examples=30, deadline=None)
@given(polylines(), st.floats(0.0, 1.0))
def test_progress_is_consistent(points: list[tuple[float, float]], frac: float) -> None:
    path = plan_path(points, start=REST, limits=LIM, path_id="p7")
    assert path.name == "path" and path.path_id == "p7"
    t = frac * path.duration_s
    s = path.arc_length_at(t)
    assert 0.0 <= s <= path.length_m
    assert path.remaining_m(t) == pytest.approx(path.length_m - s)
    assert path.time_to_go_s(t) == pytest.approx(path.duration_s - t)
    assert path.arc_length_at(-1.0) == 0.0 and path.remaining_m(path.duration_s + 1) == 0.0
    ts = np.linspace(0.0, path.duration_s, 200)
    arcs = [path.arc_length_at(float(u)) for u in ts]
    assert np.all(np.diff(arcs) >= -1e-12)
    # the distance covered between two times is the speed's integral
    fine = np.arange(0.0, path.duration_s, 5 * DT)
    speed = [path.sample(float(u)).v_mps for u in fine]
    assert float(np.sum(speed)) * 5 * DT == pytest.approx(path.length_m, rel=5e-3, abs=5e-3)


@settings(max_examples=20, deadline=None)
@given(polylines(), polylines(), st.floats(0.1, 0.9))
def test_splice_has_no_jump(
    first: list[tuple[float, float]], second: list[tuple[float, float]], frac: float
) -> None:
    before = plan_path(first, start=REST, limits=LIM)
    t_splice = frac * before.duration_s
    here = before.sample(t_splice)
    c, s_ = math.cos(here.phi_rad), math.sin(here.phi_rad)  # the second path, ahead of the robot
    points = [(here.x_m + c * (1.0 + px) - s_ * py, here.y_m + s_ * (1.0 + px) + c * py) for px, py in second]
    try:
        after = plan_path(points, start=here, limits=LIM)
    except PathError as e:
        assert "too fast" in str(e)
        return
    spliced = SplicedTrajectory(before, after, t_splice)
    assert spliced.name == "path"
    a, b = spliced.sample(t_splice - 1e-9), spliced.sample(t_splice)
    assert b[:5] == pytest.approx(a[:5], abs=1e-6)
    _, r = _samples(spliced, t_splice - 0.5, t_splice + 0.5)
    assert np.hypot(np.diff(r[:, 0]), np.diff(r[:, 1])).max() <= LIM.v_max_mps * DT + 1e-8
    assert np.abs(np.diff(r[:, 3])).max() <= LIM.a_max_mps2 * DT * (1 + 1e-6)


def test_splice_keeps_before_until_the_splice_time() -> None:
    before = plan_path([(1.0, 0.0), (2.0, 0.0)], start=REST, limits=LIM)
    after = plan_path(
        [(0.0, 3.0), (0.0, 4.0)], start=Reference(0.0, 2.0, math.pi / 2, 0.0, 0.0, 0.0, 0.0), limits=LIM
    )
    spliced = SplicedTrajectory(before, after, 1.0)
    assert spliced.sample(0.5) == before.sample(0.5)
    assert spliced.sample(1.5) == after.sample(0.5)
    with pytest.raises(ValueError, match="finite"):
        SplicedTrajectory(before, after, math.nan)


def test_slip_scale_lowers_the_speed() -> None:
    pts = [(1.0, 0.0), (4.0, 0.0), (4.0, 3.0)]
    full = plan_path(pts, start=REST, limits=LIM)
    slow = plan_path(pts, start=REST, limits=LIM, slip_speed_scale=0.5)
    _check_limits(slow, 0.5)
    top = max(slow.sample(float(t)).v_mps for t in np.arange(0.0, slow.duration_s, 0.01))
    assert (
        top
        <= 0.25 * (1 + REL)
        < max(full.sample(float(t)).v_mps for t in np.arange(0.0, full.duration_s, 0.01))
    )
    assert slow.duration_s > full.duration_s


def test_given_speeds_cap_the_profile() -> None:
    pts = [(1.0, 0.0), (3.0, 0.0), (5.0, 0.0), (7.0, 0.0)]
    path = plan_path(pts, start=REST, limits=LIM, speeds=[0.2, 0.2, 0.2, 0.2])
    assert max(path.sample(float(t)).v_mps for t in np.arange(0.0, path.duration_s, 0.01)) <= 0.2 * (1 + REL)
    # a straight path reaches v_max, then stops on its last point
    free = plan_path(pts, start=REST, limits=LIM)
    assert max(free.sample(float(t)).v_mps for t in np.arange(0.0, free.duration_s, 0.01)) == pytest.approx(
        0.5
    )
    assert free.length_m == pytest.approx(7.0, abs=1e-9)


def test_a_sharp_corner_slows_for_the_lateral_limit() -> None:
    path = plan_path([(1.0, 0.0), (3.0, 0.0), (3.0, 2.0)], start=REST, limits=LIM)
    _check_limits(path)
    t_corner = min(
        np.arange(0.0, path.duration_s, 0.01), key=lambda t: math.dist(path.sample(float(t))[:2], (3.0, 0.0))
    )
    corner = path.sample(float(t_corner))
    assert math.dist(corner[:2], (3.0, 0.0)) < 0.01  # the curve passes through the corner point
    assert corner.v_mps < 0.35 and abs(corner.v_mps * corner.w_radps) > 0.3  # slowed, turning at the limit


def test_sample_follows_increasing_and_random_times() -> None:
    path = plan_path([(1.0, 0.0), (2.0, 1.0), (0.0, 2.0)], start=REST, limits=LIM)
    ts = np.random.default_rng(0).uniform(0.0, path.duration_s, 200)
    forward = {float(t): path.sample(float(t)) for t in sorted(ts)}
    assert all(path.sample(t) == ref for t, ref in forward.items())  # the cursor is only a hint


def test_ten_thousand_points_plan_fast() -> None:
    s = np.linspace(0.0, 60.0, 10_000)
    pts = np.column_stack((np.linspace(0.5, 600.0, 10_000), 5.0 * np.sin(s)))
    plan_path(pts, start=REST, limits=LIM)  # warm
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        path = plan_path(pts, start=REST, limits=LIM)
        best = min(best, time.perf_counter() - t0)
    assert path.length_m > 600.0
    assert best < 0.1
