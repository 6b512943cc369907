"""Tests for quadctl.trajectory: helix derivatives, C2 waypoint plans, limits, yaw, setpoints."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadctl.state import Reference, wrap_pi
from quadctl.trajectory import (
    PASS_SHARE,
    Chain,
    Helix,
    Hover,
    MinimumJerkWaypoints,
    Trajectory,
    setpoint_trajectory,
    stopping_point,
    waypoint_trajectory,
)

REST = Reference((0.0, 0.0, 0.0))
SQUARE = [
    ((4.0, 0.0, 1.0), 0.0),
    ((4.0, 4.0, 2.0), 1.5),
    ((0.0, 4.0, 2.0), 3.0),
    ((0.0, 0.0, 1.0), -3.0),
]


def dense(traj, t_a: float, t_b: float, n: int = 20001):
    """Sample a trajectory on a dense grid; returns times, p, v, a (arrays) and yaws."""
    ts = np.linspace(t_a, t_b, n)
    refs = [traj.sample(float(t)) for t in ts]
    p = np.array([r.position for r in refs])
    v = np.array([r.velocity for r in refs])
    a = np.array([r.acceleration for r in refs])
    yaw = np.array([r.yaw for r in refs])
    return ts, p, v, a, yaw


def fd_check(traj, t_a: float, t_b: float, n: int = 400, h: float = 1e-5) -> tuple[float, float]:
    """Worst gap between analytic and central-difference velocity and acceleration."""
    worst_v = worst_a = 0.0
    for t in np.linspace(t_a, t_b, n):
        lo, mid, hi = traj.sample(t - h), traj.sample(t), traj.sample(t + h)
        fd_v = (np.array(hi.position) - np.array(lo.position)) / (2 * h)
        fd_a = (np.array(hi.velocity) - np.array(lo.velocity)) / (2 * h)
        worst_v = max(worst_v, float(np.abs(fd_v - mid.velocity).max()))
        worst_a = max(worst_a, float(np.abs(fd_a - mid.acceleration).max()))
    return worst_v, worst_a


# --- helix and hover -------------------------------------------------------------------------


def test_helix_start_point_and_velocity():
    ref = Helix(t0=2.0).sample(2.0)
    assert ref.position == pytest.approx((1.0, 0.0, 1.0), abs=1e-12)
    assert ref.velocity == pytest.approx((1.0, 2.0, 0.5), abs=1e-12)
    assert ref.acceleration == pytest.approx((-0.25, 0.1, 0.0), abs=1e-12)
    assert ref.yaw == 0.0


def test_helix_matches_paper_formula():
    h = Helix()
    for t in (0.0, 3.7, 12.0, 30.0):
        expect = ((1 + t) * math.cos(0.5 * t), (4 + 0.1 * t) * math.sin(0.5 * t), 1 + 0.5 * t)
        assert h.sample(t).position == pytest.approx(expect, abs=1e-12)


def test_helix_analytic_derivatives_match_finite_differences():
    worst_v, worst_a = fd_check(Helix(t0=1.0), 1.0, 31.0)
    assert worst_v < 1e-6
    assert worst_a < 1e-6


def test_helix_is_endless_trajectory():
    h = Helix()
    assert h.end_time is None
    assert h.name == "helix"
    assert isinstance(h, Trajectory)


def test_hover_is_constant():
    hv = Hover((1.0, -2.0, 3.0), yaw=0.5)
    for t in (0.0, 10.0, 1e4):
        ref = hv.sample(t)
        assert ref.position == (1.0, -2.0, 3.0)
        assert ref.velocity == (0.0, 0.0, 0.0)
        assert ref.acceleration == (0.0, 0.0, 0.0)
        assert ref.yaw == 0.5
    assert hv.end_time is None
    assert isinstance(hv, Trajectory)


def test_hover_rejects_non_finite():
    with pytest.raises(ValueError, match="position"):
        Hover((0.0, math.nan, 1.0))


# --- waypoints -----------------------------------------------------------------------------


def test_waypoints_are_c2_at_every_waypoint_and_piece():
    traj = waypoint_trajectory(REST, 1.0, SQUARE, speed=1.5, max_accel=3.0)
    assert isinstance(traj, MinimumJerkWaypoints)
    assert len(traj.waypoint_times) == len(SQUARE)
    eps = 1e-7
    for tk in (*traj.breaks, *traj.waypoint_times):
        lo, hi = traj.sample(tk - eps), traj.sample(tk + eps)
        for field in ("position", "velocity", "acceleration"):
            a, b = np.array(getattr(lo, field)), np.array(getattr(hi, field))
            scale = max(1.0, float(np.abs(a).max()))
            assert np.abs(a - b).max() < 1e-4 * scale, (tk, field, a, b)


def test_waypoints_derivatives_are_consistent():
    traj = waypoint_trajectory(REST, 0.0, SQUARE, speed=2.0)
    worst_v, worst_a = fd_check(traj, 0.0, traj.end_time, n=600, h=1e-6)
    # The finite-difference stencil straddles a waypoint in a few samples: jerk-sized error.
    assert worst_v < 1e-5
    assert worst_a < 1e-3


def test_waypoints_passed_within_the_acceptance_radius_at_their_times():
    traj = waypoint_trajectory(REST, 0.5, SQUARE, speed=1.0)
    times = traj.waypoint_times
    assert all(b > a for a, b in zip((0.5, *times[:-1]), times, strict=True))
    for (pos, yaw), tk in zip(SQUARE, times, strict=True):
        ref = traj.sample(tk)
        assert np.linalg.norm(np.subtract(ref.position, pos)) <= PASS_SHARE * 0.2 + 1e-12
        assert wrap_pi(ref.yaw - yaw) == pytest.approx(0.0, abs=1e-9)
    assert traj.sample(times[-1]).position == SQUARE[-1][0]  # the last one exactly
    assert traj.end_time == times[-1]


def test_waypoints_end_at_rest_and_hold():
    traj = waypoint_trajectory(REST, 0.0, SQUARE, speed=1.0)
    last_pos, last_yaw = SQUARE[-1]
    for t in (traj.end_time, traj.end_time + 0.01, traj.end_time + 100.0):
        ref = traj.sample(t)
        assert ref.position == pytest.approx(last_pos, abs=1e-12)
        assert ref.velocity == (0.0, 0.0, 0.0)
        assert ref.acceleration == (0.0, 0.0, 0.0)
        assert ref.yaw == pytest.approx(last_yaw, abs=1e-12)
    # Just before arrival the motion is already (almost) finished.
    ref = traj.sample(traj.end_time - 1e-6)
    assert np.linalg.norm(ref.velocity) < 1e-5


def test_before_start_returns_start_state():
    traj = waypoint_trajectory(REST, 5.0, SQUARE, speed=1.0)
    assert traj.sample(0.0) == traj.sample(5.0)
    assert traj.sample(5.0).position == REST.position


@pytest.mark.parametrize("speed", [0.5, 1.0, 3.0])
def test_peak_speed_respects_request_from_rest(speed):
    traj = waypoint_trajectory(REST, 0.0, SQUARE, speed=speed, max_accel=4.0)
    _, _, v, _, _ = dense(traj, 0.0, traj.end_time)
    peak = np.linalg.norm(v, axis=1).max()
    assert peak <= speed * 1.02
    # Not needlessly slow either: long legs reach close to the requested speed.
    assert peak >= 0.9 * speed


@pytest.mark.parametrize("max_accel", [0.5, 2.0])
def test_peak_acceleration_respects_limit(max_accel):
    traj = waypoint_trajectory(REST, 0.0, SQUARE, speed=5.0, max_accel=max_accel)
    _, _, v, a, _ = dense(traj, 0.0, traj.end_time)
    assert np.linalg.norm(a, axis=1).max() <= max_accel * 1.02
    assert np.linalg.norm(v, axis=1).max() <= 5.0 * 1.02


def test_collinear_waypoints_are_flown_at_constant_speed():
    wps = [((1.0, 0.0, 1.0), 0.0), ((2.0, 0.0, 1.0), 0.0), ((3.0, 0.0, 1.0), 0.0)]
    start = Reference((0.0, 0.0, 1.0), (1.0, 0.0, 0.0))
    traj = waypoint_trajectory(start, 0.0, wps, speed=1.0)
    for tk in traj.waypoint_times[:-1]:
        assert traj.sample(tk).velocity == pytest.approx((1.0, 0.0, 0.0), abs=1e-9)
    assert traj.waypoint_times[0] == pytest.approx(1.0, rel=0.05)
    _, _, v, _, _ = dense(traj, 0.0, traj.waypoint_times[1], n=2001)
    assert np.abs(v[:, 0] - 1.0).max() < 1e-6


def test_yaw_wraps_the_short_way():
    start = Reference((0.0, 0.0, 1.0), yaw=3.0)
    traj = waypoint_trajectory(start, 0.0, [((1.0, 0.0, 1.0), -3.0)], speed=1.0)
    _, _, _, _, yaw = dense(traj, 0.0, traj.end_time + 1.0)
    assert yaw[0] == 3.0
    assert yaw[-1] == pytest.approx(-3.0, abs=1e-12)
    assert np.all((yaw >= -math.pi) & (yaw < math.pi))
    # Never near 0: it goes through ±pi.
    assert np.abs(yaw).min() > 2.9
    unwrapped = np.unwrap(yaw)
    assert unwrapped[-1] - unwrapped[0] == pytest.approx(2 * math.pi - 6.0, abs=1e-9)
    assert np.all(np.diff(unwrapped) >= -1e-12)  # monotonic, no back-and-forth


def test_yaw_turn_on_the_spot_is_rate_limited():
    start = Reference((0.0, 0.0, 1.0), yaw=0.0)
    traj = waypoint_trajectory(start, 0.0, [((0.0, 0.0, 1.0), 3.0)], speed=1.0, max_yaw_rate=1.0)
    ts, p, _, _, yaw = dense(traj, 0.0, traj.end_time)
    rate = np.diff(np.unwrap(yaw)) / np.diff(ts)
    assert np.abs(rate).max() <= 1.0 * 1.02
    assert np.abs(p - (0.0, 0.0, 1.0)).max() == 0.0


def test_moving_start_has_no_jump():
    start = Reference((1.0, 2.0, 3.0), (1.5, -0.5, 0.3), (0.5, 1.0, -0.2), 0.4)
    traj = waypoint_trajectory(start, 7.0, [((0.0, 0.0, 2.0), 0.0)], speed=1.0)
    assert traj.sample(7.0) == start
    eps = 1e-7
    lo, hi = np.array(traj.sample(7.0 + eps).acceleration), np.array(start.acceleration)
    assert np.abs(lo - hi).max() < 1e-4
    end = traj.sample(traj.end_time)
    assert end.position == (0.0, 0.0, 2.0)
    assert end.velocity == (0.0, 0.0, 0.0)
    _, p, v, a, _ = dense(traj, 7.0, traj.end_time)
    assert np.all(np.isfinite(p)) and np.all(np.isfinite(v)) and np.all(np.isfinite(a))


def test_fast_start_only_limited_by_start_speed():
    start = Reference((0.0, 0.0, 1.0), (3.0, 0.0, 0.0))
    traj = waypoint_trajectory(start, 0.0, [((10.0, 0.0, 1.0), 0.0)], speed=1.0)
    _, _, v, a, _ = dense(traj, 0.0, traj.end_time)
    assert np.linalg.norm(v, axis=1).max() <= 3.0 * 1.02
    assert np.linalg.norm(a, axis=1).max() <= 4.0 * 1.02


def test_single_waypoint_at_start_position():
    start = Reference((1.0, 1.0, 1.0))
    traj = waypoint_trajectory(start, 0.0, [((1.0, 1.0, 1.0), 0.0)], speed=1.0)
    assert math.isfinite(traj.end_time) and traj.end_time > 0.0
    _, p, v, a, yaw = dense(traj, -1.0, traj.end_time + 1.0, n=501)
    assert np.all(np.isfinite(p)) and np.all(np.isfinite(yaw))
    assert np.abs(p - (1.0, 1.0, 1.0)).max() == 0.0
    assert np.abs(v).max() == 0.0 and np.abs(a).max() == 0.0


def test_repeated_waypoints_do_not_produce_nan():
    wps = [((2.0, 0.0, 1.0), 0.0), ((2.0, 0.0, 1.0), 0.0), ((2.0, 2.0, 1.0), 0.0)]
    traj = waypoint_trajectory(REST, 0.0, wps, speed=1.0)
    _, p, v, a, _ = dense(traj, 0.0, traj.end_time, n=2001)
    assert np.all(np.isfinite(p)) and np.all(np.isfinite(v)) and np.all(np.isfinite(a))
    first, again = traj.waypoint_times[:2]
    assert first == again  # one corner, passed once
    passed = np.subtract(traj.sample(again).position, (2.0, 0.0, 1.0))
    assert np.linalg.norm(passed) <= PASS_SHARE * 0.2 + 1e-12


@pytest.mark.parametrize(
    ("waypoints", "speed", "max_accel", "match"),
    [
        ([], 1.0, 4.0, "waypoints"),
        (SQUARE, 0.0, 4.0, "speed"),
        (SQUARE, -1.0, 4.0, "speed"),
        (SQUARE, math.nan, 4.0, "speed"),
        (SQUARE, math.inf, 4.0, "speed"),
        (SQUARE, 1.0, 0.0, "max_accel"),
        ([((0.0, math.nan, 1.0), 0.0)], 1.0, 4.0, r"waypoints\[0\]\.position"),
        ([((0.0, 1.0), 0.0)], 1.0, 4.0, r"waypoints\[0\]\.position"),
        ([((0.0, 0.0, 1.0), math.inf)], 1.0, 4.0, r"waypoints\[0\]\.yaw"),
    ],
)
def test_waypoint_validation(waypoints, speed, max_accel, match):
    with pytest.raises(ValueError, match=match):
        waypoint_trajectory(REST, 0.0, waypoints, speed=speed, max_accel=max_accel)


# --- setpoints -----------------------------------------------------------------------------


def test_plain_setpoint_is_smooth_transition_then_hold():
    start = Reference((0.0, 0.0, 1.0), (0.5, 0.0, 0.0), (0.0, 0.2, 0.0), 0.0)
    traj = setpoint_trajectory(start, 2.0, (3.0, -1.0, 2.0), 1.0, max_speed=1.0)
    assert traj.name == "setpoint"
    assert traj.sample(2.0) == start
    _, _, v, a, _ = dense(traj, 2.0, traj.end_time)
    assert np.linalg.norm(v, axis=1).max() <= 1.0 * 1.02
    assert np.linalg.norm(a, axis=1).max() <= 4.0 * 1.02
    held = traj.sample(traj.end_time + 50.0)
    assert held == Reference((3.0, -1.0, 2.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1.0)


def test_setpoint_with_feed_forward_passes_the_state_then_brakes_to_rest():
    ff_v, ff_a = (0.3, 0.0, -0.1), (0.0, 0.2, 0.0)
    traj = setpoint_trajectory(REST, 0.0, (2.0, 0.0, 1.0), 0.0, velocity=ff_v, acceleration=ff_a)
    t_pass = traj.waypoint_times[0]
    at = traj.sample(t_pass)
    assert at.position == pytest.approx((2.0, 0.0, 1.0))
    assert at.velocity == pytest.approx(ff_v) and at.acceleration == pytest.approx(ff_a)
    stop = stopping_point((2.0, 0.0, 1.0), ff_v, 4.0)
    eps = 1e-7
    for t in (t_pass, traj.end_time):
        before, after = traj.sample(t - eps), traj.sample(t + eps)
        for field in ("position", "velocity", "acceleration"):
            gap = np.abs(np.array(getattr(before, field)) - getattr(after, field)).max()
            assert gap < 1e-4, field
    for t in (traj.end_time, traj.end_time + 100.0):
        ref = traj.sample(t)
        assert ref.position == pytest.approx(stop)
        assert ref.velocity == (0.0, 0.0, 0.0) and ref.acceleration == (0.0, 0.0, 0.0)


def test_setpoint_velocity_only_feed_forward():
    traj = setpoint_trajectory(REST, 0.0, (0.0, 0.0, 1.0), 0.0, velocity=(0.0, 0.0, 0.5))
    assert traj.sample(traj.waypoint_times[0]).velocity == pytest.approx((0.0, 0.0, 0.5))
    ref = traj.sample(traj.end_time + 1.0)
    assert ref.position == pytest.approx((0.0, 0.0, 1.0 + 0.5 * 0.5 / 4.0))
    assert ref.velocity == (0.0, 0.0, 0.0)


def test_chain_switches_at_its_time():
    first, second = Hover((0.0, 0.0, 1.0)), Hover((0.0, 0.0, 2.0))
    chain = Chain(first, second, 5.0)
    assert chain.sample(4.999).position == (0.0, 0.0, 1.0)
    assert chain.sample(5.0).position == (0.0, 0.0, 2.0)
    assert chain.name == "hover" and chain.end_time is None


def test_setpoint_validation():
    with pytest.raises(ValueError, match="max_speed"):
        setpoint_trajectory(REST, 0.0, (1.0, 0.0, 1.0), 0.0, max_speed=0.0)
    with pytest.raises(ValueError, match="velocity"):
        setpoint_trajectory(REST, 0.0, (1.0, 0.0, 1.0), 0.0, velocity=(math.nan, 0.0, 0.0))


def test_samples_are_plain_float_tuples():
    for traj in (Helix(), waypoint_trajectory(REST, 0.0, SQUARE, speed=1.0)):
        ref = traj.sample(0.3)
        for vec in (ref.position, ref.velocity, ref.acceleration):
            assert type(vec) is tuple and all(type(c) is float for c in vec)
        assert type(ref.yaw) is float


def test_wrap_pi():
    assert wrap_pi(0.5) == 0.5
    assert wrap_pi(math.pi) == pytest.approx(-math.pi)
    assert wrap_pi(3 * math.pi + 0.1) == pytest.approx(-math.pi + 0.1)
    assert wrap_pi(-6.0) == pytest.approx(2 * math.pi - 6.0)
