"""Tests for bridge.mavlink: the SPEC §4 wire mapping, its fast path and the Decoder."""

from __future__ import annotations

import math
import random

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from bridge import frames as f
from bridge import mavlink as wire
from quadctl.state import VehicleState

LTP = f.LocalTangentPlane()
# Quantisation of one HIL_STATE field step, per ENU axis (m): 1e-7 deg of longitude (east)
# and latitude (north), 1 mm of altitude.
_H = f.DEFAULT_HOME
LON_STEP_M = f.geodetic_to_enu(_H.lat_deg, _H.lon_deg + 1e-7, _H.alt_m)[0]
LAT_STEP_M = f.geodetic_to_enu(_H.lat_deg + 1e-7, _H.lon_deg, _H.alt_m)[1]
HALF_STEP = (0.5 * LON_STEP_M + 1e-5, 0.5 * LAT_STEP_M + 1e-5, 0.0005 + 1e-5)
FLOAT32 = 1e-6  # relative precision of a float32 field, generously


def random_state(rng: random.Random, t: float = 1.234) -> VehicleState:
    def vec(scale):
        return tuple(rng.uniform(-scale, scale) for _ in range(3))

    attitude = (rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), rng.uniform(-math.pi, math.pi))
    return VehicleState(t, vec(150.0), vec(15.0), attitude, vec(5.0))


def pymavlink_parse(frame: bytes):
    mav = mavlink2.MAVLink(None)
    msg = mav.parse_char(frame)
    assert msg is not None and msg.get_type() != "BAD_DATA", msg
    return msg


def decode_one(frame: bytes):
    items = wire.Decoder(wire.new_mavlink(9, 9)).feed(frame)
    assert len(items) == 1
    return items[0]


# --- the fast path is pymavlink's format, byte for byte ------------------------------------


def test_fast_pack_is_byte_identical_to_pymavlink():
    rng = random.Random(1)
    for _ in range(200):
        s = random_state(rng)
        sf = tuple(rng.uniform(-30, 30) for _ in range(3))
        ours, theirs = wire.new_mavlink(3, 25), wire.new_mavlink(3, 25)
        ours.seq = theirs.seq = rng.randrange(256)
        frame = wire.encode_hil_state(ours, LTP, s, sf)
        values = decode_one(frame)[1]
        reference = mavlink2.MAVLink_hil_state_message(*values).pack(theirs)
        assert frame == reference

        omega = [rng.uniform(0, 1100) for _ in range(4)]
        ours.seq = theirs.seq
        cmd = wire.encode_actuator_controls(ours, 12345, omega, 1100.0, True, True)
        controls = [w / 1100.0 for w in omega] + [0.0] * 12
        reference = mavlink2.MAVLink_hil_actuator_controls_message(
            12345, controls, wire.HIL_ENABLED | wire.ARMED, wire.LOCKSTEP
        ).pack(theirs)
        assert cmd == reference


def test_quaternion_pack_is_byte_identical_to_pymavlink():
    rng = random.Random(2)
    for _ in range(100):
        ours, theirs = wire.new_mavlink(1, 25), wire.new_mavlink(1, 25)
        frame = wire.encode_hil_state_quaternion(ours, LTP, random_state(rng), (0.0, 0.0, 9.8))
        msg = pymavlink_parse(frame)
        assert msg.pack(theirs) == frame


def test_fast_unpack_equals_pymavlink_values():
    rng = random.Random(3)
    mav = wire.new_mavlink(1, 25)
    for encode in (wire.encode_hil_state, wire.encode_hil_state_quaternion):
        for _ in range(50):
            frame = encode(mav, LTP, random_state(rng), (1.0, -2.0, 9.0))
            kind, values, raw = decode_one(frame)
            assert raw == frame
            assert values == kind.values_of(pymavlink_parse(frame))


def test_trailing_zero_truncation_round_trips():
    s = VehicleState(1.0, (1.0, 2.0, 3.0), (0.1, 0.2, 0.3), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    mav = wire.new_mavlink(1, 25)
    frame = wire.encode_hil_state(mav, LTP, s, (0.0, 0.0, 0.0))  # xacc, yacc, zacc = 0
    assert frame[1] == wire.HIL_STATE.size - 6  # MAVLink 2 cut the zero bytes off
    kind, values, _ = decode_one(frame)
    assert kind is wire.HIL_STATE
    assert values[-3:] == (0, 0, 0)
    assert values == kind.values_of(pymavlink_parse(frame))


# --- state round trips within the MAVLink quantisation ---------------------------------------


@pytest.mark.parametrize(
    ("encode", "convert"),
    [
        (wire.encode_hil_state, wire.state_from_hil_state),
        (wire.encode_hil_state_quaternion, wire.state_from_hil_state_quaternion),
    ],
)
def test_state_round_trip_within_quantisation(encode, convert):
    rng = random.Random(4)
    mav = wire.new_mavlink(1, 25)
    for _ in range(300):
        s = random_state(rng, t=rng.uniform(0, 1000))
        values = decode_one(encode(mav, LTP, s, (0.0, 0.0, 9.81)))[1]
        back = convert(values, LTP)
        assert back.t == pytest.approx(s.t, abs=0.5e-6)
        for axis in range(3):
            assert abs(back.position[axis] - s.position[axis]) <= HALF_STEP[axis]
            assert abs(back.velocity[axis] - s.velocity[axis]) <= 0.005 + 1e-9
            d = math.remainder(back.attitude[axis] - s.attitude[axis], 2 * math.pi)
            assert abs(d) <= 4 * FLOAT32
            assert back.rates[axis] == pytest.approx(s.rates[axis], rel=FLOAT32, abs=1e-9)


def test_hil_state_known_values():
    """ENU/FLU roll, pitch, yaw 0.1, 0.2, 0.3 is 0.1, -0.2, pi/2 - 0.3 in NED/FRD; east is
    MAVLink's y, up is -z; a vehicle at rest reads -1 g on its FRD z axis."""
    s = VehicleState(2.5, (10.0, 20.0, 5.0), (1.0, 2.0, 3.0), (0.1, 0.2, 0.3), (0.01, 0.02, 0.03))
    msg = pymavlink_parse(wire.encode_hil_state(wire.new_mavlink(1, 25), LTP, s, (0, 0, f.G0)))
    assert msg.time_usec == 2_500_000
    assert (msg.roll, msg.pitch, msg.yaw) == pytest.approx((0.1, -0.2, math.pi / 2 - 0.3))
    assert (msg.rollspeed, msg.pitchspeed, msg.yawspeed) == pytest.approx((0.01, -0.02, -0.03))
    assert (msg.vx, msg.vy, msg.vz) == (200, 100, -300)
    assert (msg.xacc, msg.yacc, msg.zacc) == (0, 0, -1000)
    lat, lon, alt = f.enu_to_geodetic((10.0, 20.0, 5.0))
    assert (msg.lat, msg.lon, msg.alt) == (
        f.deg_to_degE7(lat),
        f.deg_to_degE7(lon),
        f.m_to_mm(alt),
    )
    assert wire.specific_force_from(decode_one(msg.get_msgbuf())[1]) == pytest.approx(
        (0.0, 0.0, f.G0)
    )


def test_state_values_finite():
    mav = wire.new_mavlink(1, 25)
    good = decode_one(wire.encode_hil_state(mav, LTP, random_state(random.Random(5)), (0, 0, 0)))
    assert wire.state_values_finite(good[1])
    for bad in (math.nan, math.inf, -math.inf):
        for i in range(1, 7):
            v = list(good[1])
            v[i] = bad
            assert not wire.state_values_finite(tuple(v))
    q = wire.encode_hil_state_quaternion(mav, LTP, random_state(random.Random(6)), (0, 0, 0))
    v = list(decode_one(q)[1])
    assert wire.state_values_finite(tuple(v))
    v[7] = math.nan  # yawspeed
    assert not wire.state_values_finite(tuple(v))


# --- motor commands ------------------------------------------------------------------------


def test_controls_and_omega_round_trip():
    mav = wire.new_mavlink(1, 1)
    omega = (630.0, 0.0, 1100.0, 812.5)
    kind, v, _ = decode_one(wire.encode_actuator_controls(mav, 42, omega, 1100.0, True, True))
    assert kind is wire.HIL_ACTUATOR_CONTROLS
    assert v[0] == 42
    assert v[1] & wire.LOCKSTEP
    assert v[18] == wire.HIL_ENABLED | wire.ARMED
    assert v[6:18] == (0.0,) * 12
    back, armed = wire.actuator_command(v, 1100.0)
    assert armed
    assert back == pytest.approx(omega, rel=1e-7)


def test_controls_clamped_and_nan_is_zero():
    assert wire.controls_from_omega((-5.0, 2000.0, math.nan, 550.0), 1100.0)[:5] == (
        0.0,
        1.0,
        0.0,
        0.5,
        0.0,
    )
    v = (0, 0, -0.5, 1.5, math.nan, 0.25, *([0.0] * 12), wire.ARMED)
    assert wire.actuator_command(v, 1000.0) == ((0.0, 1000.0, 0.0, 250.0), True)


def test_disarmed_is_all_zero_and_real_time_clears_the_flag():
    mav = wire.new_mavlink(1, 1)
    frame = wire.encode_actuator_controls(mav, 7, (900.0,) * 4, 1100.0, False, False)
    msg = pymavlink_parse(frame)
    assert list(msg.controls) == [0.0] * 16
    assert not msg.mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    assert msg.flags == 0
    # A command that arrives with motors set but the armed bit clear still means motors off.
    v = (7, 0, 0.9, 0.9, 0.9, 0.9, *([0.0] * 12), wire.HIL_ENABLED)
    assert wire.actuator_command(v, 1100.0) == ((0.0, 0.0, 0.0, 0.0), False)


# --- GCS messages ------------------------------------------------------------------------------


def test_telemetry_frames():
    s = VehicleState(12.345, (3.0, 4.0, 10.0), (0.5, -0.5, 1.0), (0.0, 0.0, 0.0), (0, 0, 0))
    mav = wire.new_mavlink(1, 1)
    attitude, local, glob = (pymavlink_parse(x) for x in wire.encode_telemetry(mav, LTP, s))
    assert attitude.get_type() == "ATTITUDE" and attitude.time_boot_ms == 12345
    assert attitude.yaw == pytest.approx(math.pi / 2)  # ENU yaw 0 faces east: heading 90°
    assert local.get_type() == "LOCAL_POSITION_NED"
    assert (local.x, local.y, local.z) == pytest.approx((4.0, 3.0, -10.0))
    assert (local.vx, local.vy, local.vz) == pytest.approx((-0.5, 0.5, -1.0))
    assert glob.get_type() == "GLOBAL_POSITION_INT"
    assert glob.relative_alt == pytest.approx(10000, abs=1)
    assert glob.hdg == 9000
    back = f.geodetic_to_enu(glob.lat / 1e7, glob.lon / 1e7, glob.alt / 1000.0)
    assert back == pytest.approx(s.position, abs=0.006)


def test_heartbeat():
    frame = wire.encode_heartbeat(
        wire.new_mavlink(2, 1),
        mavlink2.MAV_TYPE_QUADROTOR,
        wire.HIL_ENABLED | wire.ARMED,
        mavlink2.MAV_STATE_ACTIVE,
    )
    msg = pymavlink_parse(frame)
    assert msg.type == mavlink2.MAV_TYPE_QUADROTOR
    assert msg.autopilot == mavlink2.MAV_AUTOPILOT_GENERIC
    assert msg.get_srcSystem() == 2


# --- the Decoder's fault handling ------------------------------------------------------------


def test_decoder_counts_garbage_and_bad_crc_and_recovers():
    mav = wire.new_mavlink(1, 1)
    good = wire.encode_actuator_controls(mav, 1, (600.0,) * 4, 1100.0, True, True)
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    truncated = good[:20]
    d = wire.Decoder(wire.new_mavlink(1, 25))
    assert d.feed(b"not mavlink at all") == []
    assert d.feed(bytes(bad_crc)) == []
    assert d.feed(truncated) == []
    assert d.feed(b"\xfd") == []
    assert d.counters() == {"garbage": 3, "bad_crc": 1, "unknown": 0}
    # The truncated frame did not swallow the next datagram.
    (kind, v, _) = d.feed(good)[0]
    assert kind is wire.HIL_ACTUATOR_CONTROLS and v[0] == 1


def test_decoder_slow_path_for_several_frames_and_other_messages():
    mav = wire.new_mavlink(1, 1)
    hb = wire.encode_heartbeat(mav, mavlink2.MAV_TYPE_QUADROTOR, 0, 0)
    cmd = wire.encode_actuator_controls(mav, 5, (100.0,) * 4, 1100.0, True, True)
    d = wire.Decoder(wire.new_mavlink(1, 25))
    items = d.feed(hb + cmd + b"junk")
    assert [k for k, _, _ in items] == [wire.HEARTBEAT, wire.HIL_ACTUATOR_CONTROLS]
    assert items[0][1].type == mavlink2.MAV_TYPE_QUADROTOR
    assert items[1][1] == decode_one(cmd)[1]  # wire tuple, as on the fast path
    assert items[1][2] == cmd
    assert d.garbage == 1


def test_decoder_counts_unknown_messages():
    # A frame with a message id outside the common dialect (and a CRC nobody can check).
    frame = bytes([0xFD, 1, 0, 0, 0, 1, 1, 0x39, 0x30, 0x00, 0x00, 0x12, 0x34])
    d = wire.Decoder(wire.new_mavlink(1, 25))
    assert d.feed(frame) == []
    assert d.unknown == 1


def test_decoder_on_a_stream_keeps_partial_frames():
    mav = wire.new_mavlink(1, 1)
    cmd = wire.encode_actuator_controls(mav, 9, (100.0,) * 4, 1100.0, True, True)
    d = wire.Decoder(wire.new_mavlink(1, 25), datagram=False)
    assert d.feed(cmd[:30]) == []
    (kind, v, _) = d.feed(cmd[30:])[0]
    assert kind is wire.HIL_ACTUATOR_CONTROLS and v[0] == 9
    assert d.counters() == {"garbage": 0, "bad_crc": 0, "unknown": 0}


def test_decoder_never_raises_on_random_bytes():
    rng = random.Random(7)
    d = wire.Decoder(wire.new_mavlink(1, 25))
    for _ in range(2000):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 120)))
        if rng.random() < 0.5:
            data = b"\xfd" + data
        d.feed(data)
    assert d.garbage + d.bad_crc + d.unknown > 0
