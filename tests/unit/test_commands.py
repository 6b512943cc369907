"""Commands in flight: planning from the current reference and switching without a jump."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from bridge.schemas import (
    FlightVolume,
    SetpointCommand,
    TrajectoryCommand,
    Waypoint,
    WaypointsCommand,
)
from quadctl.flight.references import ReferenceManager
from quadctl.params import LimitParams
from quadctl.state import Reference
from quadctl.trajectory import Helix, Hover, transition

DT = 0.002
LIMITS = LimitParams()


class Outcome:
    """What `done(ok, error)` reported, with an event to wait on."""

    def __init__(self):
        self.result = None
        self.event = threading.Event()

    def __call__(self, ok, error):
        self.result = (ok, error)
        self.event.set()


def fly(manager, t0, steps):
    return [(t0 + k * DT, manager.sample(t0 + k * DT)) for k in range(steps)]


def fly_until(manager, t0, done, steps):
    """Step until the command is settled (commands arrive asynchronously), then `steps` more."""
    t, samples = t0, []
    for _ in range(100_000):
        if done.event.is_set():
            break
        samples.append((t, manager.sample(t)))
        t += DT
        done.event.wait(0.0002)
    return samples + fly(manager, t, steps)


def max_jump(samples):
    """Largest step-to-step change of p, v, a (a smooth reference moves O(dt) per step)."""
    jumps = []
    for field in ("position", "velocity", "acceleration"):
        arr = np.array([getattr(ref, field) for _, ref in samples])
        jumps.append(np.abs(np.diff(arr, axis=0)).max())
    return jumps


@pytest.fixture
def helix_manager():
    m = ReferenceManager(Helix(), LIMITS, FlightVolume(), DT, lockstep=True)
    yield m
    m.close()


def test_waypoints_mid_helix_switch_without_a_jump(helix_manager):
    m = helix_manager
    before = fly(m, 0.0, 2500)  # 5 s along the helix, moving at several m/s
    done = Outcome()
    cmd = WaypointsCommand((Waypoint((0.0, 0.0, 5.0)), Waypoint((3.0, 3.0, 5.0))), speed=2.0)
    m.submit("waypoints", cmd, done)
    after = fly_until(m, 5.0, done, 2000)
    assert done.result == (True, None)
    assert m.mode == "waypoints"
    # per-step change stays that of a smooth reference across the switch: position under
    # 10 m/s, velocity under 15 m/s², acceleration under 500 m/s³ (2 ms steps)
    dp, dv, da = max_jump(before[-5:] + after[:50])
    assert dp < 0.02 and dv < 0.03 and da < 1.0
    assert [e["event"] for e in m.events][:1] == ["accepted"]


def test_the_switch_is_exactly_continuous(helix_manager):
    m = helix_manager
    fly(m, 0.0, 500)
    done = Outcome()
    m.submit("setpoint", SetpointCommand((2.0, 2.0, 3.0)), done)
    fly_until(m, 1.0, done, 3)
    assert done.result == (True, None)
    t_switch = m.events[0]["t"]
    helix_ref = Helix().sample(t_switch)
    ref = m.active.sample(t_switch)  # the new trajectory's first sample
    assert ref.position == pytest.approx(helix_ref.position, abs=1e-12)
    assert ref.velocity == pytest.approx(helix_ref.velocity, abs=1e-12)
    assert ref.acceleration == pytest.approx(helix_ref.acceleration, abs=1e-12)


def test_waypoints_are_reached_and_reported():
    m = ReferenceManager(Hover((0.0, 0.0, 1.0)), LIMITS, FlightVolume(), DT)
    try:
        fly(m, 0.0, 2)
        done = Outcome()
        points = (Waypoint((1.0, 0.0, 1.0)), Waypoint((1.0, 1.0, 1.5)), Waypoint((0.0, 1.0, 1.0)))
        m.submit("waypoints", WaypointsCommand(points, 1.0), done)
        samples = fly_until(m, 2 * DT, done, 10000)
        assert done.result == (True, None)
        reached = [e for e in m.events if e["event"] == "waypoint_reached"]
        assert [e["index"] for e in reached] == [0, 1, 2]
        assert any(e["event"] == "trajectory_finished" for e in m.events)
        assert samples[-1][1].position == pytest.approx((0.0, 1.0, 1.0))
    finally:
        m.close()


def test_what_was_flown_is_logged_for_the_report():
    """The start, then each command from its first step: when it arrived (flight time) and
    began, its latency, the points it flies to with the reference's time at each."""
    m = ReferenceManager(Hover((0.0, 0.0, 1.0)), LIMITS, FlightVolume(), DT)
    try:
        fly(m, 0.0, 500)
        done = Outcome()
        points = (Waypoint((1.0, 0.0, 1.0)), Waypoint((1.0, 1.0, 1.5)))
        m.submit("waypoints", WaypointsCommand(points, 1.0), done)
        samples = fly_until(m, 500 * DT, done, 5)
        done = Outcome()
        m.submit("setpoint", SetpointCommand((0.0, 0.0, 2.0)), done, route="mavlink")
        fly_until(m, samples[-1][0] + DT, done, 5)
        start, waypoints, setpoint = m.flown
        assert start == {"kind": "hover", "route": "start", "mode": "hover", "t_start": 0.0}
        assert waypoints["kind"] == "waypoints" and waypoints["route"] == "zenoh"
        assert waypoints["t_received"] == pytest.approx(499 * DT)
        assert waypoints["t_received"] < waypoints["t_start"] and waypoints["latency_s"] > 0
        targets = waypoints["targets"]
        assert [w["position"] for w in targets] == [[1.0, 0.0, 1.0], [1.0, 1.0, 1.5]]
        assert waypoints["t_start"] < targets[0]["t"] < targets[1]["t"]
        assert targets[0]["radius"] == LIMITS.acceptance_radius
        assert setpoint["route"] == "mavlink" and setpoint["mode"] == "setpoint"
        (end,) = setpoint["targets"]
        assert end["position"] == [0.0, 0.0, 2.0]
        assert m.active.sample(end["t"]).position == pytest.approx((0.0, 0.0, 2.0))
        assert m.active.sample(end["t"] - 0.1).position != pytest.approx((0.0, 0.0, 2.0))
    finally:
        m.close()


def test_hover_without_position_holds_where_the_reference_is():
    m = ReferenceManager(Hover((3.0, -2.0, 4.0)), LIMITS, FlightVolume(), DT)
    try:
        fly(m, 0.0, 2)
        done = Outcome()
        m.submit("trajectory", TrajectoryCommand("hover"), done)
        samples = fly_until(m, 2 * DT, done, 100)
        assert done.result == (True, None) and m.mode == "hover"
        assert samples[-1][1].position == pytest.approx((3.0, -2.0, 4.0))
    finally:
        m.close()


def test_a_setpoint_whose_stopping_point_leaves_the_volume_is_refused():
    m = ReferenceManager(Hover((0.0, 0.0, 1.0)), LIMITS, FlightVolume(), DT)
    try:
        fly(m, 0.0, 2)
        done = Outcome()
        m.submit("setpoint", SetpointCommand((95.0, 0.0, 5.0), velocity=(10.0, 0.0, 0.0)), done)
        samples = fly_until(m, 2 * DT, done, 10)
        ok, error = done.result
        assert not ok and error.startswith("velocity[0]:")
        assert m.mode == "hover" and samples[-1][1].position == (0.0, 0.0, 1.0)
    finally:
        m.close()


def test_latest_command_wins_and_the_older_one_is_told():
    m = ReferenceManager(Hover((0.0, 0.0, 1.0)), LIMITS, FlightVolume(), DT)
    try:
        first, second = Outcome(), Outcome()
        # no sample yet: the planner waits for the first control step, so both queue up
        m.submit("setpoint", SetpointCommand((1.0, 0.0, 1.0)), first)
        m.submit("setpoint", SetpointCommand((0.0, 1.0, 1.0)), second)
        fly_until(m, 0.0, second, 5000)
        assert first.result == (False, "superseded by a newer command")
        assert second.result == (True, None)
        assert m.sample(10.0).position == pytest.approx((0.0, 1.0, 1.0))
    finally:
        m.close()


def test_real_time_mode_switches_at_a_planned_future_time():
    m = ReferenceManager(Helix(), LIMITS, FlightVolume(), DT, lockstep=False)
    try:
        fly(m, 0.0, 10)
        done = Outcome()
        m.submit("setpoint", SetpointCommand((0.0, 0.0, 2.0)), done)
        t = 10 * DT
        while not done.event.is_set() and t < 5.0:  # the loop never waits for the planner
            m.sample(t)
            t += DT
            done.event.wait(0.001)
        assert done.result == (True, None)
        t_switch = m.events[0]["t"]
        assert t_switch > 10 * DT  # planned ahead, with a margin
        ref = m.active.sample(t_switch)
        assert ref.position == pytest.approx(Helix().sample(t_switch).position, abs=1e-12)
    finally:
        m.close()


def test_a_command_that_flew_briefly_before_the_next_is_logged_too():
    """Issue 26: a setpoint accepted, then, before its switch time had come, waypoints that
    take over later (their planning margin is longer): both flew, both are logged, in
    order."""
    m = ReferenceManager(Hover((0.0, 0.0, 1.0)), LIMITS, FlightVolume(), DT, lockstep=False)
    try:
        fly(m, 0.0, 500)
        done = Outcome()
        m.submit("setpoint", SetpointCommand((0.0, 0.0, 2.0)), done, route="mavlink")
        t_next = 500 * DT
        while not done.event.wait(0.05):  # a step at a time: none once the setpoint is taken
            m.sample(t_next)
            t_next += DT
        assert done.result == (True, None)
        done = Outcome()
        points = tuple(Waypoint((0.1 * k, 0.0, 1.0)) for k in range(1, 21))
        m.submit("waypoints", WaypointsCommand(points, 1.0), done)
        time.sleep(0.2)  # planned meanwhile: the next step takes it
        m.sample(t_next)
        assert done.event.wait(2.0) and done.result == (True, None)
        fly(m, t_next + DT, 500)
        t_setpoint, t_waypoints = (e["t"] for e in m.events if e["event"] == "accepted")
        assert t_next < t_setpoint < t_waypoints  # the setpoint flew between the two
        kinds = [entry["kind"] for entry in m.flown]
        assert kinds == ["hover", "setpoint", "waypoints"]
        assert [m.flown[1]["t_start"], m.flown[2]["t_start"]] == [t_setpoint, t_waypoints]
    finally:
        m.close()


def test_waypoints_on_the_edge_of_the_volume_are_flown_inside_it():
    """The legs are straight and the corners cut inside them: waypoints on the edge of the
    volume are taken, and the reference never leaves it."""
    m = ReferenceManager(Hover((90.0, 0.0, 5.0)), LIMITS, FlightVolume(), DT)
    try:
        fly(m, 0.0, 2)
        done = Outcome()
        points = (Waypoint((100.0, 0.0, 5.0)), Waypoint((100.0, 20.0, 5.0)))  # on the edge
        m.submit("waypoints", WaypointsCommand(points, 5.0), done)
        samples = fly_until(m, 2 * DT, done, 10)
        assert done.result == (True, None)
        end = m.active.end_time
        samples += fly(m, samples[-1][0] + DT, int((end - samples[-1][0]) / DT) + 10)
        assert all(FlightVolume().contains(ref.position) for _, ref in samples)
        assert max(ref.position[0] for _, ref in samples) <= 100.0
    finally:
        m.close()


def test_a_path_that_swings_out_of_the_volume_is_refused():
    """A reference rushing at the edge cannot turn onto a leg along it without swinging
    past: refused, and the vehicle keeps its reference."""
    rushing = transition(
        Reference((90.0, 0.0, 5.0)), 0.0, Reference((99.0, 0.0, 5.0), (5.0, 0.0, 0.0)), 5.0
    )
    m = ReferenceManager(rushing, LIMITS, FlightVolume(), DT)
    try:
        t = rushing.end_time
        fly(m, t, 2)
        done = Outcome()
        along = WaypointsCommand((Waypoint((99.0, 10.0, 5.0)), Waypoint((90.0, 10.0, 5.0))), 5.0)
        m.submit("waypoints", along, done)
        fly_until(m, t + 2 * DT, done, 10)
        ok, error = done.result
        assert not ok and error.startswith("waypoints: the smooth path to point 0 leaves")
        assert m.active is rushing
    finally:
        m.close()


def test_a_planner_failure_refuses_the_command_and_the_loop_goes_on():
    m = ReferenceManager(Hover((0.0, 0.0, 1.0)), LIMITS, FlightVolume(), DT)
    try:
        fly(m, 0.0, 2)
        broken = Outcome()
        m.submit("waypoints", WaypointsCommand(None, 1.0), broken)  # cannot be iterated
        fly_until(m, 2 * DT, broken, 2)
        ok, error = broken.result
        assert not ok and error.startswith("cannot plan this command: TypeError")
        good = Outcome()
        m.submit("setpoint", SetpointCommand((0.0, 0.0, 2.0)), good)
        fly_until(m, 0.1, good, 2)
        assert good.result == (True, None)
    finally:
        m.close()


def test_close_answers_every_command_it_has_not_taken():
    m = ReferenceManager(Hover((0.0, 0.0, 1.0)), LIMITS, FlightVolume(), DT)
    fly(m, 0.0, 2)
    big = WaypointsCommand(tuple(Waypoint((float(k % 7), 0.0, 1.0)) for k in range(400)), 1.0)
    planning, queued = Outcome(), Outcome()
    m.submit("waypoints", big, planning)  # ≈ 0.2 s of planning
    m.submit("setpoint", SetpointCommand((0.0, 0.0, 2.0)), queued)  # supersedes or waits
    m.close()
    late = Outcome()
    m.submit("setpoint", SetpointCommand((0.0, 0.0, 3.0)), late)
    for outcome in (planning, queued, late):
        assert outcome.event.wait(5.0)
        assert outcome.result[0] is False
    assert late.result == (False, "controller stopping")


def test_lockstep_switches_at_the_next_step_on_whole_microsecond_times():
    """The daemon's step times are whole µs (k · 2000 µs · 1e-6): every command must switch
    in at the step after it was planned, never late."""
    m = ReferenceManager(Hover((0.0, 0.0, 1.0)), LIMITS, FlightVolume(), DT)
    try:
        k = 0
        for n in range(120):
            done = Outcome()
            m.submit("setpoint", SetpointCommand((0.01 * (n % 2), 0.0, 1.0)), done)
            while not done.event.is_set():
                m.sample(k * 2000 * 1e-6)
                k += 1
                done.event.wait(0.0002)
            assert done.result == (True, None)
        assert m.late_plans == 0
    finally:
        m.close()
