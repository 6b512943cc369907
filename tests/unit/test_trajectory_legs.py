"""Waypoint paths keep to their legs (issue 26): straight legs, corners rounded within the
acceptance radius, C2, within the speed and acceleration limits, the last point exact and
at rest — on generated waypoint sets as well as on the issue's own flight."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from quadctl.fleet.separation import sample_plan
from quadctl.flight.mission import MissionItem, mission_trajectory
from quadctl.params import LimitParams
from quadctl.state import Reference, wrap_pi
from quadctl.trajectory import DEFAULT_ACCEPTANCE_RADIUS, PASS_SHARE, waypoint_trajectory

SLACK = 1e-9


def polyline_distance(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Each point's distance from the polyline through `vertices`."""
    best = np.full(len(points), np.inf)
    for a, b in itertools.pairwise(vertices):
        ab = b - a
        u = np.clip((points - a) @ ab / max(ab @ ab, 1e-300), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(points - (a + u[:, None] * ab), axis=1))
    return best


def sampled(traj, per_piece: int = 33):
    """Positions, velocities and accelerations at `per_piece` points of every piece."""
    edges = (*traj.breaks, traj.end_time)
    ts = np.concatenate([np.linspace(a, b, per_piece) for a, b in itertools.pairwise(edges)])
    refs = [traj.sample(float(t)) for t in ts]
    return tuple(
        np.array([getattr(r, f) for r in refs]) for f in ("position", "velocity", "acceleration")
    )


def worst_gaps(traj, eps: float = 1e-9) -> tuple[float, float, float]:
    """The largest jump of position, velocity and acceleration across any piece boundary
    (and the end), sampled eps either side."""
    gaps = [0.0, 0.0, 0.0]
    for tb in (*traj.breaks[1:], traj.end_time):
        lo, hi = traj.sample(tb - eps), traj.sample(tb + eps)
        for i in range(3):
            gaps[i] = max(gaps[i], float(np.abs(np.subtract(lo[i], hi[i])).max()))
    return tuple(gaps)


def fd_worst(traj, n: int = 3000, h: float = 1e-6) -> tuple[float, float]:
    """Worst gap between the sampled velocity/acceleration and central differences of the
    position/velocity, on a fine grid over the whole flight."""
    worst_v = worst_a = 0.0
    for t in np.linspace(traj.start_time + h, traj.end_time - h, n):
        lo, mid, hi = traj.sample(t - h), traj.sample(t), traj.sample(t + h)
        fd_v = (np.subtract(hi.position, lo.position)) / (2 * h)
        fd_a = (np.subtract(hi.velocity, lo.velocity)) / (2 * h)
        worst_v = max(worst_v, float(np.abs(fd_v - mid.velocity).max()))
        worst_a = max(worst_a, float(np.abs(fd_a - mid.acceleration).max()))
    return worst_v, worst_a


@st.composite
def flights(draw, radius=None):
    """The issue's goal: 3–10 waypoints 1–10 m apart at 0.5–5 m/s (accel 1–8 m/s²)."""
    n = draw(st.integers(3, 10))
    axis = st.floats(-1.0, 1.0)
    dirs = draw(
        st.lists(
            st.tuples(axis, axis, axis).filter(lambda d: math.hypot(*d) > 0.1),
            min_size=n,
            max_size=n,
        )
    )
    lengths = draw(st.lists(st.floats(1.0, 10.0), min_size=n, max_size=n))
    p, points = np.array([0.0, 0.0, 2.0]), []
    for d, length in zip(dirs, lengths, strict=True):
        p = p + length * np.array(d) / math.hypot(*d)
        points.append(tuple(float(c) for c in p))
    speed = draw(st.floats(0.5, 5.0))
    accel = draw(st.floats(1.0, 8.0))
    return points, speed, accel, DEFAULT_ACCEPTANCE_RADIUS if radius is None else draw(radius)


def fly(points, speed, accel, radius, start=None):
    start = start or Reference((0.0, 0.0, 2.0))
    wps = [(p, 0.0) for p in points]
    return waypoint_trajectory(start, 0.0, wps, speed, accel, acceptance_radius=radius)


@settings(max_examples=80, deadline=None)
@given(flights(radius=st.one_of(st.just(DEFAULT_ACCEPTANCE_RADIUS), st.floats(0.02, 1.0))))
def test_generated_paths_keep_to_their_legs_within_the_limits(flight):
    points, speed, accel, radius = flight
    traj = fly(points, speed, accel, radius)
    p, v, a = sampled(traj)
    vertices = np.array([(0.0, 0.0, 2.0), *points])
    assert polyline_distance(p, vertices).max() <= PASS_SHARE * radius + SLACK
    assert np.linalg.norm(v, axis=1).max() <= speed * (1 + SLACK)
    assert np.linalg.norm(a, axis=1).max() <= accel * (1 + SLACK)
    times = traj.waypoint_times
    assert all(b > a for a, b in zip((0.0, *times), times[1:], strict=False))
    for wp, tk in zip(points, times, strict=True):
        passed = np.subtract(traj.sample(tk).position, wp)
        assert np.linalg.norm(passed) <= PASS_SHARE * radius + SLACK


@settings(max_examples=80, deadline=None)
@given(flights())
# its yaw's last piece ended an ulp after the motion (the same instant summed another way)
@example(([(0.0, 0.0, 3.0), (0.0, 1.0, 3.0), (0.0, 1.0, 9.0)], 2.0, 2.0, 0.2))
def test_generated_paths_are_c2_and_end_exactly_at_rest(flight):
    points, speed, accel, radius = flight
    traj = fly(points, speed, accel, radius)
    dp, dv, da = worst_gaps(traj)
    assert dp < 1e-7 and dv < 1e-7 and da < 1e-5
    last = traj.sample(traj.waypoint_times[-1])
    assert last == Reference(points[-1], (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    assert traj.end_time == traj.waypoint_times[-1]
    assert traj.sample(traj.end_time + 10.0) == last
    assert np.linalg.norm(traj.sample(traj.end_time - 1e-6).velocity) < 1e-6


@settings(max_examples=40, deadline=None)
@given(flights(), st.lists(st.floats(-math.pi, math.pi), min_size=10, max_size=10))
def test_yaw_is_each_waypoints_as_it_is_passed_within_the_rate_limit(flight, yaws):
    points, speed, accel, _ = flight
    wps = list(zip(points, yaws, strict=False))
    traj = waypoint_trajectory(Reference((0.0, 0.0, 2.0)), 0.0, wps, speed, accel)
    for (_, yaw), tk in zip(wps, traj.waypoint_times, strict=True):
        assert wrap_pi(traj.sample(tk).yaw - yaw) == pytest.approx(0.0, abs=1e-9)
    ts = np.linspace(0.0, traj.end_time, 20001)
    yaw = np.unwrap([traj.sample(float(t)).yaw for t in ts])
    assert np.abs(np.diff(yaw) / np.diff(ts)).max() <= 1.0 * 1.001
    _, v, _ = sampled(traj)
    assert np.linalg.norm(v, axis=1).max() <= speed * (1 + SLACK)


def test_derivatives_are_consistent_on_a_fine_grid():
    points = [(3.0, 0.0, 2.0), (3.0, 4.0, 3.0), (-1.0, 4.0, 2.0), (0.0, 0.0, 2.0)]
    traj = fly(points, 3.0, 4.0, 0.3)
    worst_v, worst_a = fd_worst(traj)
    # a stencil straddling a piece boundary sees the jump of the jerk: h-sized error
    assert worst_v < 1e-6
    assert worst_a < 1e-3


@settings(max_examples=60, deadline=None)
@given(
    flights(),
    st.tuples(*[st.floats(-6.0, 6.0)] * 3),
    st.tuples(*[st.floats(-6.0, 6.0)] * 3),
)
def test_a_moving_start_joins_the_first_leg_smoothly(flight, velocity, acceleration):
    """Any start not already speeding up (a start accelerating at its top speed cannot
    stay within it; the lead-in then takes the least violating time)."""
    assume(np.dot(velocity, acceleration) <= 0.0)
    points, speed, accel, radius = flight
    start = Reference((0.0, 0.0, 2.0), velocity, acceleration, 0.3)
    traj = fly(points, speed, accel, radius, start)
    assert traj.sample(0.0) == start
    dp, dv, da = worst_gaps(traj)
    assert dp < 1e-7 and dv < 1e-7 and da < 1e-5
    _, v, a = sampled(traj)
    # the lead-in's quintic is timed on a sampled grid: its true peak is a hair higher
    assert np.linalg.norm(v, axis=1).max() <= max(speed, math.hypot(*velocity)) * 1.02
    assert np.linalg.norm(a, axis=1).max() <= max(accel, math.hypot(*acceleration)) * 1.02
    on_legs = np.concatenate(
        [np.linspace(a, b, 33) for a, b in itertools.pairwise(traj.breaks[1:])]
    )
    after = np.array([traj.sample(float(t)).position for t in on_legs])
    vertices = np.array([(0.0, 0.0, 2.0), *points])
    assert polyline_distance(after, vertices).max() <= PASS_SHARE * radius + SLACK
    assert traj.sample(traj.end_time).position == points[-1]


def test_the_issues_flight_keeps_to_its_legs():
    """`send waypoints --point 2 0 2 --point 2 2 3 --point 0 2 2 --speed 1.5` from a hover
    at the origin: the bisector plan swung 0.43 m off (y = −0.38, x = 2.37)."""
    points = [(2.0, 0.0, 2.0), (2.0, 2.0, 3.0), (0.0, 2.0, 2.0)]
    traj = waypoint_trajectory(
        Reference((0.0, 0.0, 0.0)), 0.0, [(p, 0.0) for p in points], 1.5, LimitParams().max_accel
    )
    p, _, _ = sampled(traj, 201)
    deviation = polyline_distance(p, np.array([(0.0, 0.0, 0.0), *points]))
    assert deviation.max() <= PASS_SHARE * DEFAULT_ACCEPTANCE_RADIUS
    assert p[:, 1].min() >= -1e-12 and p[:, 0].max() <= 2.0 + 1e-12


def test_a_zero_radius_stops_at_every_waypoint():
    points = [(2.0, 0.0, 2.0), (2.0, 2.0, 2.0), (0.0, 2.0, 3.0)]
    traj = fly(points, 2.0, 4.0, 0.0)
    for wp, tk in zip(points, traj.waypoint_times, strict=True):
        ref = traj.sample(tk)
        assert ref.position == pytest.approx(wp, abs=1e-12)
        assert np.abs(ref.velocity).max() < 1e-12
    p, _, _ = sampled(traj)
    assert polyline_distance(p, np.array([(0.0, 0.0, 2.0), *points])).max() < 1e-12


def test_each_waypoint_has_its_own_radius():
    points = [(4.0, 0.0, 2.0), (4.0, 4.0, 2.0), (0.0, 4.0, 2.0)]
    radii = [0.5, 0.05, 0.3]
    traj = fly(points, 3.0, 4.0, radii)
    passed = [np.linalg.norm(np.subtract(traj.sample(t).position, wp)) for wp, t in
              zip(points, traj.waypoint_times, strict=True)]  # fmt: skip
    assert passed[0] == pytest.approx(PASS_SHARE * 0.5)
    assert passed[1] == pytest.approx(PASS_SHARE * 0.05)
    assert passed[2] == 0.0


def test_straight_on_through_collinear_waypoints_at_full_speed():
    points = [(2.0, 0.0, 2.0), (5.0, 0.0, 2.0), (9.0, 0.0, 2.0)]
    traj = fly(points, 2.0, 4.0, 0.2)
    for tk in traj.waypoint_times[:-1]:
        assert traj.sample(tk).velocity == pytest.approx((2.0, 0.0, 0.0), abs=1e-9)
    p, _, _ = sampled(traj)
    assert np.abs(p[:, 1:] - (0.0, 2.0)).max() < 1e-12


def test_a_missions_waypoints_are_passed_within_their_own_radius_or_the_vehicles():
    items = (
        MissionItem("waypoint", (0.0, 0.0, 3.0)),
        MissionItem("waypoint", (5.0, 0.0, 3.0), acceptance=0.5),
        MissionItem("waypoint", (5.0, 5.0, 3.0)),
        MissionItem("waypoint", (0.0, 5.0, 3.0)),
    )
    start = Reference((0.0, 0.0, 3.0))
    mission = mission_trajectory(items, 0, start, 0.0, 3.0, 4.0, 1.0, 0.0, False, 2.5, 0.2)
    passed = [np.subtract(mission.sample(mission.item_times[i]).position, items[i].position)
              for i in range(4)]  # fmt: skip
    want = [0.0, 0.5 * PASS_SHARE, 0.2 * PASS_SHARE, 0.0]
    assert np.linalg.norm(passed, axis=1) == pytest.approx(want)


def test_the_fleets_separation_plan_follows_the_legs():
    """The plan a vehicle publishes to the fleet is its reference sampled: on the legs."""
    points = [(6.0, 0.0, 2.0), (6.0, 6.0, 4.0), (0.0, 6.0, 2.0)]
    samples = sample_plan(fly(points, 4.0, 4.0, 0.2), 0.0, step=0.01)
    p = np.array([s[1:] for s in samples])
    legs = np.array([(0.0, 0.0, 2.0), *points])
    assert polyline_distance(p, legs).max() <= 0.2 * PASS_SHARE + SLACK
    assert p[:, 0].max() <= 6.0 + SLACK and p[:, 1].min() >= -SLACK  # inside every corner


def test_the_default_radius_is_the_vehicles():
    assert DEFAULT_ACCEPTANCE_RADIUS == LimitParams().acceptance_radius == 0.2


@pytest.mark.parametrize(
    ("radius", "match"),
    [
        (-0.1, "acceptance_radius"),
        (math.nan, "acceptance_radius"),
        ([0.2, 0.2], r"acceptance_radius: expected one per waypoint \(3\)"),
        ([0.2, -1.0, 0.2], r"acceptance_radius\[1\]"),
    ],
)
def test_radius_validation(radius, match):
    with pytest.raises(ValueError, match=match):
        fly([(1.0, 0.0, 2.0), (1.0, 1.0, 2.0), (0.0, 1.0, 2.0)], 1.0, 4.0, radius)
