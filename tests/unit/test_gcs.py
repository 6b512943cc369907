"""The ground station's services alone (quadctl.flight.gcs): real MAVLink 2 frames, packed by a
pymavlink GCS and parsed back, against a FlightComputer on the ground, no sockets."""

from __future__ import annotations

import math

import pytest

from bridge import mavlink as wire
from bridge.frames import LocalTangentPlane
from bridge.schemas import DEFAULT_VOLUME, SchemaError
from quadctl.flight.computer import FlightComputer
from quadctl.flight.gcs import GcsServer, ParamError, ParameterStore, offboard
from quadctl.flight.gcs.missions import RETRIES, RETRY_S
from quadctl.flight.gcs.params import BY_NAME, PARAMETERS, load
from quadctl.flight.modes import FlightState, Mode
from quadctl.params import load_gains, load_vehicle
from quadctl.state import VehicleState

m2 = wire.mavlink2
LTP = LocalTangentPlane()
NAN = math.nan


class Link:
    """A GCS (system 255) and the vehicle's server, frames both ways through parsers."""

    def __init__(self, params: ParameterStore | None = None):
        self.fc = FlightComputer(
            load_vehicle(), load_gains(), "hover", DEFAULT_VOLUME, on_ground=True
        )
        self.fc.measure(VehicleState(0.0, (0.0, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3))
        self.fc.command(0.0)
        self.server = GcsServer(wire.new_mavlink(1, 1), 1, LTP, DEFAULT_VOLUME, params)
        self.gcs = wire.new_mavlink(255, 190)
        self.to_vehicle = wire.new_mavlink(0, 0)
        self.to_gcs = wire.new_mavlink(0, 0)
        self.now = 100.0

    def send(self, msg, dt: float = 0.01) -> list:
        """`msg` (a pymavlink message) to the vehicle; the messages it answers with."""
        self.now += dt
        (parsed,) = self.to_vehicle.parse_buffer(msg.pack(self.gcs))
        frames = self.server.handle(self.fc, parsed, self.fc.t, self.now)
        return self.parse(frames)

    def parse(self, frames: list[bytes]) -> list:
        return [m for f in frames for m in self.to_gcs.parse_buffer(f) or []]

    def command(self, command: int, *params: float, dt: float = 0.01) -> list:
        p = [*params, *([0.0] * (7 - len(params)))]
        return self.send(self.gcs.command_long_encode(1, 1, command, 0, *p), dt)


def of(kind: str, msgs: list) -> list:
    return [m for m in msgs if m.get_type() == kind]


def ack(msgs: list) -> int:
    (a,) = of("COMMAND_ACK", msgs)
    return a.result


def texts(msgs: list) -> str:
    return "".join(m.text for m in of("STATUSTEXT", msgs))  # chunks of 50 joined


@pytest.fixture
def link():
    return Link()


# --- commands -------------------------------------------------------------------------


def test_takeoff_disarmed_is_denied_with_the_reason_then_armed_it_is_accepted(link):
    out = link.command(m2.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, 3.0)
    assert ack(out) == m2.MAV_RESULT_DENIED and "not armed" in texts(out)
    assert link.fc.commander.state is FlightState.DISARMED  # a refusal changes nothing
    assert ack(link.command(m2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)) == m2.MAV_RESULT_ACCEPTED
    out = link.command(m2.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, 3.0)
    assert ack(out) == m2.MAV_RESULT_ACCEPTED
    assert link.fc.commander.mode is Mode.TAKEOFF


def test_a_resent_command_gets_the_same_ack_and_no_second_effect(link):
    """MAVSDK resends an unacknowledged command (4 times in 2 s): one effect only."""
    link.command(m2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    first = link.command(m2.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, 3.0)
    commands = link.server.commands
    again = link.command(m2.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, 3.0, dt=0.5)
    assert [m.get_msgbuf() for m in again] != [] and ack(again) == ack(first)
    assert link.server.commands == commands  # not executed twice
    later = link.command(m2.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, 3.0, dt=5.0)  # a new request
    assert ack(later) == m2.MAV_RESULT_DENIED and "already flying" in texts(later)


def test_unknown_commands_are_unsupported_and_counted(link):
    assert ack(link.command(m2.MAV_CMD_DO_SET_SERVO, 1, 1500)) == m2.MAV_RESULT_UNSUPPORTED
    assert link.server.unsupported == {m2.MAV_CMD_DO_SET_SERVO: 1}


def test_do_set_mode_takes_pxs_numbers_and_refuses_others(link):
    custom = m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    out = link.command(m2.MAV_CMD_DO_SET_MODE, custom, 7, 0)  # STABILIZED: not flown here
    assert ack(out) == m2.MAV_RESULT_DENIED and "7.0" in texts(out)
    out = link.command(m2.MAV_CMD_DO_SET_MODE, 0, 4, 3)  # no custom flag
    assert ack(out) == m2.MAV_RESULT_DENIED
    assert ack(link.command(m2.MAV_CMD_DO_SET_MODE, custom, 4, 3)) == m2.MAV_RESULT_DENIED


def test_reposition_outside_the_volume_is_denied(link):
    link.command(m2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    lat, lon, alt = LTP.to_geodetic(0.0, 0.0, 500.0)
    msg = link.gcs.command_int_encode(
        1, 1, m2.MAV_FRAME_GLOBAL_INT, m2.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0, NAN,
        round(lat * 1e7), round(lon * 1e7), alt,
    )  # fmt: skip
    out = link.send(msg)
    assert ack(out) == m2.MAV_RESULT_DENIED and "flight volume" in texts(out)


def test_autopilot_version_on_request_and_message_intervals(link):
    out = link.command(m2.MAV_CMD_REQUEST_MESSAGE, m2.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack(out) == m2.MAV_RESULT_ACCEPTED
    (version,) = of("AUTOPILOT_VERSION", out)
    assert version.capabilities & m2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert version.capabilities & m2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    interval = m2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
    assert ack(link.command(m2.MAV_CMD_SET_MESSAGE_INTERVAL, interval, 100_000)) == 0
    state = link.fc.estimate
    sent = []
    for k in range(100):  # 1 s of simulated time at 100 Hz
        sent += link.parse(link.server.tick(link.fc, k * 0.01, state))
    assert 9 <= len(of("EXTENDED_SYS_STATE", sent)) <= 11  # 10 Hz, as asked
    assert 24 <= len(of("ATTITUDE", sent)) <= 26  # 25 Hz by default
    assert ack(link.command(m2.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000)) == 3  # unsupported


def test_heartbeat_says_quadrotor_generic_px4_modes_and_armed():
    from quadctl.flight.gcs import telemetry

    mav = wire.new_mavlink(1, 1)
    (hb,) = wire.new_mavlink(0, 0).parse_buffer(
        telemetry.heartbeat(mav, Mode.MISSION.custom_mode, True, m2.MAV_STATE_ACTIVE)
    )
    assert (hb.type, hb.autopilot) == (m2.MAV_TYPE_QUADROTOR, m2.MAV_AUTOPILOT_GENERIC)
    assert hb.base_mode == m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m2.MAV_MODE_FLAG_SAFETY_ARMED
    assert (hb.custom_mode >> 16 & 0xFF, hb.custom_mode >> 24) == (4, 4)


# --- missions -------------------------------------------------------------------------


def items_for(link, points, frame=m2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=16):
    out = []
    for seq, (x, y, z) in enumerate(points):
        lat, lon, _ = LTP.to_geodetic(x, y, 0.0)
        out.append(
            link.gcs.mission_item_int_encode(
                1, 1, seq, frame, command, 0, 1, 0.0, 0.5, 0.0, NAN,
                round(lat * 1e7), round(lon * 1e7), z, 0,
            )
        )  # fmt: skip
    return out


def upload(link, items) -> list:
    out = link.send(link.gcs.mission_count_encode(1, 1, len(items), 0))
    for item in items:
        (request,) = of("MISSION_REQUEST_INT", out)
        assert request.seq == item.seq
        out = link.send(item)
    return out


def test_a_mission_uploaded_downloaded_and_the_commander_holds_it(link):
    points = [(0.0, 0.0, 3.0), (5.0, 0.0, 3.0), (5.0, 5.0, 4.0)]
    out = upload(link, items_for(link, points))
    (result,) = of("MISSION_ACK", out)
    assert result.type == m2.MAV_MISSION_ACCEPTED
    mission = link.fc.commander.mission
    assert [round(i.position[0], 2) for i in mission] == [0.0, 5.0, 5.0]
    assert [round(i.position[2], 3) for i in mission] == [3.0, 3.0, 4.0]
    (count,) = of("MISSION_COUNT", link.send(link.gcs.mission_request_list_encode(1, 1, 0)))
    assert count.count == 3
    (item,) = of("MISSION_ITEM_INT", link.send(link.gcs.mission_request_int_encode(1, 1, 2, 0)))
    sent = items_for(link, points)[2]
    assert (item.x, item.y, item.z, item.command) == (sent.x, sent.y, sent.z, 16)


def test_a_mission_leaving_the_volume_is_denied_and_the_old_one_kept(link):
    upload(link, items_for(link, [(0.0, 0.0, 3.0)]))
    out = upload(link, items_for(link, [(0.0, 0.0, 3.0), (0.0, 0.0, 300.0)]))
    (result,) = of("MISSION_ACK", out)
    assert result.type == m2.MAV_MISSION_DENIED
    assert "mission item 1" in texts(out)
    assert len(link.fc.commander.mission) == 1


def test_unsupported_mission_items_and_frames_say_so(link):
    out = upload(link, items_for(link, [(0.0, 0.0, 3.0)], command=m2.MAV_CMD_DO_SET_SERVO))
    assert of("MISSION_ACK", out)[0].type == m2.MAV_MISSION_UNSUPPORTED
    out = upload(link, items_for(link, [(0.0, 0.0, 3.0)], frame=m2.MAV_FRAME_BODY_FRD))
    assert of("MISSION_ACK", out)[0].type == m2.MAV_MISSION_UNSUPPORTED_FRAME


def test_an_item_not_answered_is_asked_for_again_then_the_upload_given_up(link):
    out = link.send(link.gcs.mission_count_encode(1, 1, 2, 0))
    assert of("MISSION_REQUEST_INT", out)[0].seq == 0
    assert link.server.missions.poll(link.now + 0.5 * RETRY_S) == []
    again = link.parse(link.server.missions.poll(link.now + 1.1 * RETRY_S))
    assert of("MISSION_REQUEST_INT", again)[0].seq == 0
    later = []
    for k in range(2, 20):
        later += link.parse(link.server.missions.poll(link.now + k * 1.1 * RETRY_S))
    (cancelled,) = of("MISSION_ACK", later)
    assert cancelled.type == m2.MAV_MISSION_OPERATION_CANCELLED
    assert len(of("MISSION_REQUEST_INT", later)) == RETRIES - 1  # asked 8 times in all


# --- parameters -----------------------------------------------------------------------


def test_every_parameter_listed_with_its_index_and_the_count(link):
    values = of("PARAM_VALUE", link.send(link.gcs.param_request_list_encode(1, 1)))
    assert [v.param_index for v in values] == list(range(len(PARAMETERS)))
    assert {v.param_count for v in values} == {len(PARAMETERS)}
    assert {v.param_type for v in values} == {m2.MAV_PARAM_TYPE_REAL32}
    assert all(len(v.param_id) <= 16 for v in values)
    gamma = next(v for v in values if v.param_id == "ATT_GAMMA_R")
    assert gamma.param_value == pytest.approx(link.fc.gains.gamma[0])


def test_a_set_takes_effect_a_bad_one_is_refused_and_the_file_keeps_them(tmp_path):
    path = tmp_path / "params.toml"
    link = Link(ParameterStore(path))
    out = link.send(link.gcs.param_set_encode(1, 1, b"POS_ALPHA1", 7.5, 9))
    (echo,) = of("PARAM_VALUE", out)
    assert echo.param_value == 7.5 and link.fc.gains.alpha1 == 7.5
    before = link.fc.gains.max_tilt_deg
    out = link.send(link.gcs.param_set_encode(1, 1, b"MPC_TILTMAX_AIR", 120.0, 9))
    (echo,) = of("PARAM_VALUE", out)
    assert echo.param_value == pytest.approx(before) and link.fc.gains.max_tilt_deg == before
    assert "outside [5, 85]" in texts(out)
    assert "no such parameter" in texts(link.send(link.gcs.param_set_encode(1, 1, b"NOPE", 1, 9)))
    assert load(path) == {"POS_ALPHA1": 7.5}
    fresh = FlightComputer(load_vehicle(), load_gains(), "hover")  # a new flight with the file
    assert fresh.gains.alpha1 != 7.5
    ParameterStore(path).apply(fresh)
    assert fresh.gains.alpha1 == 7.5


def test_nav_acc_rad_is_the_acceptance_radius_of_the_next_plans(link):
    assert BY_NAME["NAV_ACC_RAD"].get(link.fc) == link.fc.limits.acceptance_radius == 0.2
    (echo,) = of("PARAM_VALUE", link.send(link.gcs.param_set_encode(1, 1, b"NAV_ACC_RAD", 0.5, 9)))
    assert echo.param_value == 0.5 and link.fc.limits.acceptance_radius == 0.5
    out = link.send(link.gcs.param_set_encode(1, 1, b"NAV_ACC_RAD", -1.0, 9))
    assert "outside [0, 50]" in texts(out) and link.fc.limits.acceptance_radius == 0.5


def test_a_parameters_file_that_cannot_be_used_is_one_clear_error(tmp_path):
    path = tmp_path / "bad.toml"
    for text, words in (
        ("[params]\nPOS_ALPHA1 = 'x'\n", "expected a number"),
        ("[params]\nNOPE = 1.0\n", "NOPE: no such parameter"),
        ("[params]\nATT_BETA = 99.0\n", "outside"),
        ("[other]\n", "unknown table"),
        ("not toml [", "not a parameters file"),
    ):
        path.write_text(text)
        with pytest.raises(ParamError, match=words):
            ParameterStore(path)


# --- offboard -------------------------------------------------------------------------

IGNORE_VEL_ACC = 0b111111 << 3
IGNORE_POS_ACC = 0b111 | 0b111 << 6


def local(mask, frame=m2.MAV_FRAME_LOCAL_NED, p=(1.0, 2.0, -3.0), v=(0.5, 0.0, 0.0), yaw=0.0):
    mav = wire.new_mavlink(255, 190)
    msg = mav.set_position_target_local_ned_encode(0, 1, 1, frame, mask, *p, *v, 0, 0, 0, yaw, 0)
    (parsed,) = wire.new_mavlink(0, 0).parse_buffer(msg.pack(mav))
    return parsed


def test_offboard_setpoints_by_type_mask_and_frame():
    home = LTP.home
    sp = offboard.setpoint(local(IGNORE_VEL_ACC), (0, 0, 2), 0.3, home, (0, 0, 0), DEFAULT_VOLUME)
    assert sp.position == (2.0, 1.0, 3.0) and sp.velocity is None  # NED → ENU
    assert sp.yaw == pytest.approx(math.pi / 2)  # north → ENU yaw π/2
    sp = offboard.setpoint(local(IGNORE_POS_ACC), (1, 1, 2), 0.3, home, (0, 0, 0), DEFAULT_VOLUME)
    assert sp.velocity == (0.0, 0.5, -0.0)
    assert sp.position == pytest.approx((1.0, 1.0 + 0.5 * offboard.VELOCITY_LEAD_S, 2.0))
    sp = offboard.setpoint(
        local(IGNORE_VEL_ACC | 1 << 10, m2.MAV_FRAME_LOCAL_OFFSET_NED), (1, 1, 2), 0.3, home,
        (0, 0, 0), DEFAULT_VOLUME,
    )  # fmt: skip
    assert sp.position == (3.0, 2.0, 5.0) and sp.yaw == 0.3  # yaw ignored: kept


def test_offboard_setpoints_that_cannot_be_flown_are_refused():
    home = LTP.home
    with pytest.raises(SchemaError):
        offboard.setpoint(local(0b111111111), (0, 0, 2), 0, home, (0, 0, 0), DEFAULT_VOLUME)
    with pytest.raises(SchemaError):
        far = local(IGNORE_VEL_ACC, p=(0.0, 0.0, -900.0))
        offboard.setpoint(far, (0, 0, 2), 0, home, (0, 0, 0), DEFAULT_VOLUME)
    with pytest.raises(SchemaError):
        offboard.setpoint(
            local(IGNORE_VEL_ACC, m2.MAV_FRAME_BODY_FRD), (0, 0, 2), 0, home, (0, 0, 0),
            DEFAULT_VOLUME,
        )  # fmt: skip


def test_pos_dob_ff_feeds_the_observer_forward_in_the_flying_law(link):
    from quadctl.control.position import IP_FEEDFORWARD

    assert BY_NAME["POS_DOB_FF"].get(link.fc) == 0.0  # the paper's law by default
    (echo,) = of("PARAM_VALUE", link.send(link.gcs.param_set_encode(1, 1, b"POS_DOB_FF", 1.0, 9)))
    assert echo.param_value == 1.0 and link.fc.gains.disturbance_feedforward == 1.0
    assert link.fc.law.position.P[IP_FEEDFORWARD] == 1.0  # retuned in flight
    out = link.send(link.gcs.param_set_encode(1, 1, b"POS_DOB_FF", 1.5, 9))
    assert "outside [0, 1]" in texts(out) and link.fc.gains.disturbance_feedforward == 1.0
