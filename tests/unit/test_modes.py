"""The flight's state machine alone (quadctl.flight.modes.Commander): its transitions,
its refusals and their reasons, and PX4's mode encoding."""

from __future__ import annotations

import pytest

from quadctl.flight.mission import MissionItem
from quadctl.flight.modes import (
    AUTO_DISARM_S,
    Commander,
    FlightState,
    Goto,
    Hold,
    Land,
    MissionPlan,
    Mode,
    Motors,
    ReturnHome,
    Takeoff,
)
from quadctl.state import VehicleState


def at(t, z=0.0, vz=0.0, x=0.0):
    return VehicleState(t, (x, 0.0, z), (0.0, 0.0, vz), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def on_ground() -> Commander:
    c = Commander(armed=False)
    c.update(at(0.0))
    return c


def test_pxs_custom_mode_encoding():
    assert Mode.POSCTL.custom_mode == 3 << 16
    assert Mode.HOLD.custom_mode == 4 << 16 | 3 << 24
    assert Mode.OFFBOARD.custom_mode == 6 << 16
    assert Mode.of(4, 4) is Mode.MISSION and Mode.of(6, 0) is Mode.OFFBOARD
    assert Mode.of(4, 9) is None
    assert Mode.of(4, 0) is Mode.MISSION  # PX4: AUTO alone starts the mission


def test_arm_take_off_hold_land_and_disarm_by_itself():
    c = on_ground()
    assert (c.state, c.motors, c.landed_state) == (FlightState.DISARMED, Motors.OFF, "on_ground")
    assert c.takeoff(3.0).reason == "not armed"
    assert c.arm().ok and (c.state, c.motors) == (FlightState.IDLE, Motors.IDLE)
    v = c.takeoff(3.0)
    assert v.ok and v.plan == Takeoff(3.0)
    assert (c.state, c.mode, c.landed_state) == (FlightState.TAKEOFF, Mode.TAKEOFF, "takeoff")
    c.update(at(1.0, z=1.0, vz=1.0))
    assert c.state is FlightState.TAKEOFF  # not at its height yet
    c.plan_finished()
    c.update(at(3.5, z=3.0))
    assert (c.state, c.mode, c.landed_state) == (FlightState.FLYING, Mode.HOLD, "in_air")
    assert c.disarm().reason.startswith("in the air")
    assert c.land().plan == Hold()  # brake to rest first ...
    assert (c.state, c.mode) == (FlightState.LANDING, Mode.LAND)
    assert c.update(at(4.0, z=3.0)) is None
    c.plan_finished()
    assert c.update(at(4.1, z=3.0)) == Land()  # ... then straight down
    assert (c.state, c.mode) == (FlightState.LANDING, Mode.LAND)
    c.update(at(5.0, z=0.01))
    c.update(at(5.2, z=0.01))
    assert c.state is FlightState.LANDING  # on the ground, not yet for long enough
    c.update(at(5.31, z=0.0))
    assert (c.state, c.motors) == (FlightState.LANDED, Motors.IDLE)
    c.update(at(5.31 + AUTO_DISARM_S - 0.01))
    assert c.armed
    c.update(at(5.31 + AUTO_DISARM_S))
    assert (c.state, c.motors) == (FlightState.DISARMED, Motors.OFF)
    assert list(c.notices) == ["landed", f"disarmed {AUTO_DISARM_S:g} s after landing"]


def test_refusals_have_reasons():
    c = Commander(armed=False)
    assert c.arm().reason == "no state from the plant yet"
    c.update(at(0.0))
    assert c.command("setpoint").reason == "not armed"  # a zenoh command, disarmed
    c.arm()
    assert c.goto((1.0, 0.0, 2.0)).reason == "on the ground: take off first"
    assert c.start_mission().reason == "no mission uploaded"
    assert c.offboard().reason.startswith("no offboard setpoints")
    c.set_failsafe(True)
    for request in (c.arm, c.takeoff, c.hold, c.return_home):
        assert request().reason == "failsafe: no state from the plant"
    c.set_failsafe(False)
    assert c.takeoff().ok and c.takeoff().reason == "already flying"


def test_a_zenoh_command_from_the_ground_takes_off_in_posctl():
    c = on_ground()
    c.arm()
    assert c.command("setpoint").ok
    assert (c.state, c.mode, c.motors) == (FlightState.TAKEOFF, Mode.POSCTL, Motors.FLY)
    c.update(at(1.0, z=0.5))
    assert c.state is FlightState.FLYING  # airborne: no takeoff plan to wait for


def test_return_home_lands_when_there():
    c = Commander()
    c.update(at(0.0, z=2.0, x=5.0))  # the first state is home
    c.update(at(1.0, z=3.0, x=20.0))
    v = c.return_home()
    assert v.plan == ReturnHome((5.0, 0.0, 2.0), c.rtl_height) and c.mode is Mode.RTL
    c.plan_finished()
    assert c.update(at(9.0, z=5.0, x=5.0)) == Land()
    assert (c.state, c.mode) == (FlightState.LANDING, Mode.LAND)


def test_offboard_needs_a_stream_and_holds_when_it_stops():
    c = Commander()
    c.update(at(0.0, z=2.0))
    setpoint = Goto((1.0, 1.0, 2.0))
    assert c.offboard_setpoint(setpoint, 0.0).plan is None  # not in offboard: kept
    v = c.offboard()
    assert v.ok and v.plan is setpoint and c.mode is Mode.OFFBOARD
    assert c.offboard_setpoint(setpoint, 0.3).plan is setpoint
    assert c.update(at(0.7, z=2.0)) is None  # 0.4 s since the last: still streaming
    assert c.update(at(0.9, z=2.0)) == Hold()
    assert c.mode is Mode.HOLD and "offboard setpoints stopped" in c.notices[-1]


def test_a_mission_from_the_ground_climbs_first_and_lands_at_its_end():
    c = on_ground()
    items = (
        MissionItem("waypoint", (0.0, 0.0, 3.0)),
        MissionItem("waypoint", (5.0, 0.0, 3.0), hold=1.0),
        MissionItem("land"),
    )
    assert c.set_mission(items).ok
    assert c.start_mission().reason == "not armed"
    c.arm()
    v = c.start_mission()
    assert v.plan == MissionPlan(items, 0, from_ground=True)
    assert (c.state, c.mode) == (FlightState.TAKEOFF, Mode.MISSION)
    c.update(at(2.0, z=1.0))
    assert c.state is FlightState.FLYING and c.mode is Mode.MISSION
    c.mission_progress(0)
    c.mission_progress(1)
    assert c.mission_current == 2
    c.plan_finished()
    assert c.update(at(9.0, z=3.0, x=5.0)) == Land()
    assert c.state is FlightState.LANDING


def test_set_mode_maps_pxs_modes_to_requests():
    c = Commander()
    c.update(at(0.0, z=2.0))
    assert c.set_mode(Mode.HOLD).plan == Hold() and c.mode is Mode.HOLD
    assert c.set_mode(Mode.LAND).plan == Hold() and c.mode is Mode.LAND  # braking first


@pytest.mark.parametrize("force", [False, True])
def test_disarming_in_the_air_needs_force(force):
    c = Commander()
    c.update(at(0.0, z=2.0))
    assert c.disarm(force=force).ok is force
