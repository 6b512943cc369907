"""Tests of bridge.schemas: the zenoh wire contract of SPEC §5."""

from __future__ import annotations

import json
import math
import pickle

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bridge.schemas import (
    MAX_PAYLOAD_BYTES,
    MAX_WAYPOINTS,
    MAX_YAW,
    PAYLOAD_FIELD,
    FlightVolume,
    Keys,
    SchemaError,
    SetpointCommand,
    TrajectoryCommand,
    Waypoint,
    WaypointsCommand,
    ack_error,
    ack_ok,
    decode,
    decode_ack,
    decode_setpoint,
    decode_state,
    decode_trajectory,
    decode_waypoints,
    encode_command,
    encode_setpoint,
    encode_state,
    encode_status,
    encode_trajectory,
    encode_waypoints,
    keys,
)

WP = '{"position":[0,0,1]}'


def wps(*items: str, extra: str = "") -> str:
    """A waypoints payload built from waypoint JSON snippets."""
    return '{"waypoints":[' + ",".join(items) + "]" + extra + "}"


# (kind, payload, expected field)
BAD = [
    # payload as a whole
    ("setpoint", b"not json", PAYLOAD_FIELD),
    ("setpoint", b"", PAYLOAD_FIELD),
    ("setpoint", b'{"position":[0,0,1]', PAYLOAD_FIELD),
    ("setpoint", b'\xff{"position":[0,0,1]}', PAYLOAD_FIELD),
    ("setpoint", b'\xef\xbb\xbf{"position":[0,0,1]}', PAYLOAD_FIELD),
    ("setpoint", "[0,0,1]", PAYLOAD_FIELD),
    ("setpoint", '"position"', PAYLOAD_FIELD),
    ("setpoint", "null", PAYLOAD_FIELD),
    ("setpoint", "3", PAYLOAD_FIELD),
    ("setpoint", '{"position":[0,0,1],"position":[0,0,2]}', PAYLOAD_FIELD),
    ("setpoint", '{"position":[1' + "0" * 5000 + ",0,1]}", PAYLOAD_FIELD),
    ("setpoint", '{"position":' + "[" * 100_000 + "]" * 100_000 + "}", PAYLOAD_FIELD),
    # setpoint fields
    ("setpoint", "{}", "position"),
    ("setpoint", '{"yaw":0}', "position"),
    ("setpoint", '{"position":[0,0,1],"colour":"red"}', "colour"),
    ("setpoint", '{"colour":"red"}', "colour"),
    ("setpoint", '{"position":[0,0]}', "position"),
    ("setpoint", '{"position":[0,0,1,2]}', "position"),
    ("setpoint", '{"position":[]}', "position"),
    ("setpoint", '{"position":"0,0,1"}', "position"),
    ("setpoint", '{"position":{"x":0,"y":0,"z":1}}', "position"),
    ("setpoint", '{"position":null}', "position"),
    ("setpoint", '{"position":[0,true,1]}', "position[1]"),
    ("setpoint", '{"position":[false,0,1]}', "position[0]"),
    ("setpoint", '{"position":[0,"1",1]}', "position[1]"),
    ("setpoint", '{"position":[0,null,1]}', "position[1]"),
    ("setpoint", '{"position":[0,[1],1]}', "position[1]"),
    ("setpoint", '{"position":[NaN,0,1]}', "position[0]"),
    ("setpoint", '{"position":[0,Infinity,1]}', "position[1]"),
    ("setpoint", '{"position":[0,0,-Infinity]}', "position[2]"),
    ("setpoint", '{"position":[0,0,1e400]}', "position[2]"),
    ("setpoint", '{"position":[1' + "0" * 400 + ",0,1]}", "position[0]"),
    ("setpoint", '{"position":[100.01,0,1]}', "position[0]"),
    ("setpoint", '{"position":[-101,0,1]}', "position[0]"),
    ("setpoint", '{"position":[0,-100.5,1]}', "position[1]"),
    ("setpoint", '{"position":[0,0,-0.1]}', "position[2]"),
    ("setpoint", '{"position":[0,0,100.01]}', "position[2]"),
    ("setpoint", '{"position":[0,0,1],"yaw":"north"}', "yaw"),
    ("setpoint", '{"position":[0,0,1],"yaw":true}', "yaw"),
    ("setpoint", '{"position":[0,0,1],"yaw":null}', "yaw"),
    ("setpoint", '{"position":[0,0,1],"yaw":NaN}', "yaw"),
    ("setpoint", '{"position":[0,0,1],"yaw":-Infinity}', "yaw"),
    ("setpoint", '{"position":[0,0,1],"yaw":12.6}', "yaw"),
    ("setpoint", '{"position":[0,0,1],"yaw":-12.6}', "yaw"),
    ("setpoint", '{"position":[0,0,1],"velocity":[0,0]}', "velocity"),
    ("setpoint", '{"position":[0,0,1],"velocity":null}', "velocity"),
    ("setpoint", '{"position":[0,0,1],"velocity":[20.5,0,0]}', "velocity[0]"),
    ("setpoint", '{"position":[0,0,1],"velocity":[0,0,NaN]}', "velocity[2]"),
    ("setpoint", '{"position":[0,0,1],"velocity":[0,true,0]}', "velocity[1]"),
    ("setpoint", '{"position":[0,0,1],"acceleration":true}', "acceleration"),
    ("setpoint", '{"position":[0,0,1],"acceleration":[0,-20.5,0]}', "acceleration[1]"),
    ("setpoint", '{"position":[0,0,1],"acceleration":[0,0,Infinity]}', "acceleration[2]"),
    # waypoints
    ("waypoints", "[]", PAYLOAD_FIELD),
    ("waypoints", "{}", "waypoints"),
    ("waypoints", '{"speed":1}', "waypoints"),
    ("waypoints", '{"waypoints":[]}', "waypoints"),
    ("waypoints", '{"waypoints":{}}', "waypoints"),
    ("waypoints", '{"waypoints":null}', "waypoints"),
    ("waypoints", wps(WP, extra=',"extra":1'), "extra"),
    ("waypoints", wps("[0,0,1]"), "waypoints[0]"),
    ("waypoints", wps(WP, "null"), "waypoints[1]"),
    ("waypoints", wps('{"yaw":0}'), "waypoints[0].position"),
    ("waypoints", wps(WP, '{"position":[0,0,1],"colour":"red"}'), "waypoints[1].colour"),
    ("waypoints", wps(WP, WP, WP, '{"position":[0,0]}'), "waypoints[3].position"),
    ("waypoints", wps(WP, '{"position":[0,0,-0.1]}'), "waypoints[1].position[2]"),
    ("waypoints", wps('{"position":[0,250,1]}'), "waypoints[0].position[1]"),
    ("waypoints", wps('{"position":[0,NaN,1]}'), "waypoints[0].position[1]"),
    ("waypoints", wps('{"position":[0,0,1],"yaw":true}'), "waypoints[0].yaw"),
    ("waypoints", wps('{"position":[0,0,1],"yaw":Infinity}'), "waypoints[0].yaw"),
    ("waypoints", wps(WP, extra=',"speed":0'), "speed"),
    ("waypoints", wps(WP, extra=',"speed":-1.5'), "speed"),
    ("waypoints", wps(WP, extra=',"speed":20.5'), "speed"),
    ("waypoints", wps(WP, extra=',"speed":true'), "speed"),
    ("waypoints", wps(WP, extra=',"speed":"fast"'), "speed"),
    ("waypoints", wps(WP, extra=',"speed":null'), "speed"),
    ("waypoints", wps(WP, extra=',"speed":NaN'), "speed"),
    ("waypoints", wps(WP, extra=',"speed":Infinity'), "speed"),
    # trajectory
    ("trajectory", "[]", PAYLOAD_FIELD),
    ("trajectory", "{}", "type"),
    ("trajectory", '{"position":[0,0,1]}', "type"),
    ("trajectory", '{"type":"loop"}', "type"),
    ("trajectory", '{"type":"HELIX"}', "type"),
    ("trajectory", '{"type":3}', "type"),
    ("trajectory", '{"type":null}', "type"),
    ("trajectory", '{"type":"helix","t0":1}', "t0"),
    ("trajectory", '{"type":"helix","position":[0,0,1]}', "position"),
    ("trajectory", '{"type":"helix","yaw":0}', "yaw"),
    ("trajectory", '{"type":"hover","speed":1}', "speed"),
    ("trajectory", '{"type":"hover","position":[0,0,-1]}', "position[2]"),
    ("trajectory", '{"type":"hover","position":[0,0]}', "position"),
    ("trajectory", '{"type":"hover","position":null}', "position"),
    ("trajectory", '{"type":"hover","position":[0,0,1],"yaw":NaN}', "yaw"),
    ("trajectory", '{"type":"hover","yaw":false}', "yaw"),
]


@pytest.mark.parametrize(("kind", "payload", "field"), BAD)
def test_bad_payload_refused_naming_field(kind, payload, field):
    with pytest.raises(SchemaError) as info:
        decode(kind, payload)
    err = info.value
    assert err.field == field
    assert str(err).startswith(f"{field}: ")
    assert err.message and err.message in str(err)


@pytest.mark.parametrize(("kind", "payload", "field"), BAD)
def test_bad_payload_refused_by_specific_decoder(kind, payload, field):
    decoder = {
        "setpoint": decode_setpoint,
        "waypoints": decode_waypoints,
        "trajectory": decode_trajectory,
    }[kind]
    with pytest.raises(SchemaError) as info:
        decoder(payload)
    assert info.value.field == field


def test_schema_error_is_value_error_and_pickles():
    err = SchemaError("speed", "must be > 0 m/s")
    assert isinstance(err, ValueError)
    assert str(err) == "speed: must be > 0 m/s"
    copy = pickle.loads(pickle.dumps(err))
    assert (copy.field, copy.message, str(copy)) == (err.field, err.message, str(err))


@pytest.mark.parametrize(
    ("kind", "payload", "message"),
    [
        ("waypoints", wps(WP, WP, WP, '{"position":[0,0]}'), "expected 3 numbers, got 2"),
        ("waypoints", wps('{"position":[0,0,1],"colour":1}'), "unknown field"),
        ("setpoint", "{}", "missing required field"),
        ("setpoint", '{"position":[0,0,-0.1]}', "z=-0.1 is below the flight volume z_min=0.0"),
        ("setpoint", '{"position":[150,0,1]}', "|x| <= 100.0"),
        ("setpoint", '{"position":[0,true,1]}', "expected a number, got bool"),
        ("setpoint", '{"position":[NaN,0,1]}', "NaN"),
        ("setpoint", '{"position":[0,0,Infinity]}', "Infinity"),
        ("setpoint", '{"position":[0,0,1e400]}', "number is too large"),
        ("setpoint", '{"position":[0,0,1],"velocity":[1e999,0,0]}', "number is too large"),
        ("trajectory", '{"type":"loop"}', "allowed: helix, hover"),
        ("waypoints", wps(WP, extra=',"speed":0'), "must be > 0"),
    ],
)
def test_error_messages_are_clear(kind, payload, message):
    with pytest.raises(SchemaError) as info:
        decode(kind, payload)
    assert message in str(info.value)


def test_exact_message_for_short_vector():
    with pytest.raises(SchemaError) as info:
        decode_waypoints(wps(WP, WP, WP, '{"position":[0,0]}'))
    assert str(info.value) == "waypoints[3].position: expected 3 numbers, got 2"


def test_point_below_ground_refused():
    with pytest.raises(SchemaError) as info:
        decode_waypoints(wps('{"position":[0,0,-0.1]}'))
    assert info.value.field == "waypoints[0].position[2]"
    assert "z_min" in str(info.value)
    decode_waypoints(wps('{"position":[0,0,0]}'))  # on the floor is inside


# ------------------------------------------------------------------ payload level


def test_oversized_payload_refused_before_parsing():
    body = b'{"position":[0,0,1]}'
    at_limit = body + b" " * (MAX_PAYLOAD_BYTES - len(body))
    assert decode_setpoint(at_limit).position == (0.0, 0.0, 1.0)
    for raw in (at_limit + b" ", (at_limit + b" ").decode(), b"[" * (MAX_PAYLOAD_BYTES + 1)):
        with pytest.raises(SchemaError) as info:
            decode_setpoint(raw)
        assert info.value.field == PAYLOAD_FIELD
        assert "exceeds" in str(info.value)


def test_accepts_bytes_like_and_str():
    raw = b'{"position":[1,2,3]}'
    for payload in (raw, bytearray(raw), memoryview(raw), raw.decode()):
        assert decode_setpoint(payload) == SetpointCommand((1.0, 2.0, 3.0))


@pytest.mark.parametrize("raw", [None, 3, {"position": [0, 0, 1]}, "\ud800"])
def test_non_payload_types_refused(raw):
    with pytest.raises(SchemaError) as info:
        decode_setpoint(raw)
    assert info.value.field == PAYLOAD_FIELD


def test_unicode_payload_is_utf8():
    with pytest.raises(SchemaError) as info:
        decode_setpoint('{"position":[0,0,1],"cöl":1}'.encode())
    assert info.value.field == "cöl"
    with pytest.raises(SchemaError) as info:
        decode_setpoint('{"position":[0,0,1],"cöl":1}'.encode("latin-1"))
    assert info.value.field == PAYLOAD_FIELD


def test_long_unknown_key_is_truncated_in_error():
    with pytest.raises(SchemaError) as info:
        decode_setpoint(json.dumps({"position": [0, 0, 1], "k" * 10_000: 1}))
    assert len(str(info.value)) < 200


def test_unknown_kind_refused():
    with pytest.raises(SchemaError) as info:
        decode("hover", b'{"type":"hover"}')
    assert info.value.field == "kind"


# ------------------------------------------------------------------ valid payloads


def test_minimal_setpoint():
    cmd = decode_setpoint(b'{"position":[1,2,3]}')
    assert cmd == SetpointCommand((1.0, 2.0, 3.0), 0.0, None, None)
    assert all(type(c) is float for c in cmd.position)
    assert type(cmd.yaw) is float


def test_full_setpoint():
    raw = '{"position":[1.5,-2,3],"yaw":-1.25,"velocity":[0.5,0,-1],"acceleration":[0,0,0.25]}'
    cmd = decode("setpoint", raw)
    assert cmd == SetpointCommand((1.5, -2.0, 3.0), -1.25, (0.5, 0.0, -1.0), (0.0, 0.0, 0.25))
    assert isinstance(cmd.position, tuple)
    assert isinstance(cmd.velocity, tuple)


@pytest.mark.parametrize(
    "position", [[100, 0, 0], [-100, 100, 100], [0, -100, 50.5], [99.999, -99.999, 1e-9]]
)
def test_volume_bounds_inclusive(position):
    cmd = decode_setpoint(json.dumps({"position": position}))
    assert cmd.position == tuple(float(c) for c in position)


@pytest.mark.parametrize("yaw", [MAX_YAW, -MAX_YAW, 0, 3, -math.pi])
def test_yaw_limits(yaw):
    assert decode_setpoint(json.dumps({"position": [0, 0, 1], "yaw": yaw})).yaw == yaw


def test_feed_forward_limits_inclusive():
    raw = json.dumps({"position": [0, 0, 1], "velocity": [20, -20, 0], "acceleration": [-20] * 3})
    cmd = decode_setpoint(raw)
    assert cmd.velocity == (20.0, -20.0, 0.0)
    assert cmd.acceleration == (-20.0, -20.0, -20.0)


def test_custom_volume():
    small = FlightVolume(x_max=5, y_max=5, z_min=0.5, z_max=10)
    with pytest.raises(SchemaError) as info:
        decode_setpoint(b'{"position":[0,0,50]}', small)
    assert info.value.field == "position[2]"
    assert "z_max=10" in str(info.value)
    with pytest.raises(SchemaError):
        decode("trajectory", b'{"type":"hover","position":[6,0,1]}', small)
    assert decode_setpoint(b'{"position":[0,0,-1]}', FlightVolume(z_min=-5)).position[2] == -1.0


def test_waypoints_decode():
    raw = '{"waypoints":[{"position":[0,0,1]},{"position":[1,2,3],"yaw":1.5}],"speed":2.5}'
    cmd = decode_waypoints(raw)
    assert cmd == WaypointsCommand(
        (Waypoint((0.0, 0.0, 1.0), 0.0), Waypoint((1.0, 2.0, 3.0), 1.5)), 2.5
    )
    assert isinstance(cmd.waypoints, tuple)


def test_waypoints_default_speed():
    assert decode_waypoints(wps(WP)).speed == 1.0
    assert decode_waypoints(wps(WP, extra=',"speed":20')).speed == 20.0


def test_waypoint_count_limits():
    point = {"position": [1, 2, 3], "yaw": 0.0}
    cmd = decode_waypoints(json.dumps({"waypoints": [point] * MAX_WAYPOINTS}))
    assert len(cmd.waypoints) == MAX_WAYPOINTS == 1000
    with pytest.raises(SchemaError) as info:
        decode_waypoints(json.dumps({"waypoints": [point] * (MAX_WAYPOINTS + 1)}))
    assert info.value.field == "waypoints"
    assert "1001" in str(info.value)


def test_trajectory_decode():
    assert decode_trajectory(b'{"type":"helix"}') == TrajectoryCommand("helix", None, 0.0)
    assert decode_trajectory(b'{"type":"hover"}') == TrajectoryCommand("hover", None, 0.0)
    assert decode("trajectory", '{"type":"hover","position":[1,2,3],"yaw":0.5}') == (
        TrajectoryCommand("hover", (1.0, 2.0, 3.0), 0.5)
    )


def test_commands_are_frozen():
    cmd = decode_setpoint(b'{"position":[1,2,3]}')
    with pytest.raises(AttributeError):
        cmd.yaw = 1.0  # type: ignore[misc]


# ------------------------------------------------------------------ flight volume


def test_flight_volume_defaults_and_check():
    vol = FlightVolume()
    assert (vol.x_max, vol.y_max, vol.z_min, vol.z_max) == (100.0, 100.0, 0.0, 100.0)
    assert vol.check([1, 2, 3]) == (1.0, 2.0, 3.0)
    assert vol.contains((0, 0, 0))
    assert not vol.contains((0, 0, -0.1))
    assert not vol.contains((0, 100.1, 1))
    with pytest.raises(SchemaError) as info:
        vol.check((0, 0, -0.1), field="waypoints[7].position")
    assert info.value.field == "waypoints[7].position[2]"
    with pytest.raises(SchemaError) as info:
        vol.check((-100.5, 0, 1))
    assert info.value.field == "position[0]"
    assert "100.0" in str(info.value)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"x_max": 0},
        {"y_max": -1},
        {"z_min": 10, "z_max": 10},
        {"z_max": math.inf},
        {"x_max": math.nan},
        {"x_max": True},
    ],
)
def test_flight_volume_invalid(kwargs):
    with pytest.raises(ValueError):
        FlightVolume(**kwargs)


# ------------------------------------------------------------------ round trips


@pytest.mark.parametrize(
    "cmd",
    [
        SetpointCommand((1.0, 2.0, 3.0)),
        SetpointCommand((-99.5, 0.1, 0.0), -2.0, (1.0, -1.0, 0.5), (0.0, 0.0, -9.5)),
        SetpointCommand((0.1, 0.2, 0.3), 0.7, None, (1.0, 2.0, 3.0)),
        WaypointsCommand((Waypoint((0.0, 0.0, 1.0)),)),
        WaypointsCommand(
            tuple(Waypoint((i * 0.1, -i * 0.2, 1.0 + i), i * 0.01) for i in range(50)), 3.3
        ),
        TrajectoryCommand("helix"),
        TrajectoryCommand("hover"),
        TrajectoryCommand("hover", None, 1.0),
        TrajectoryCommand("hover", (1.0, -2.0, 3.25), -0.5),
    ],
)
def test_encode_command_round_trip(cmd):
    kind = {
        SetpointCommand: "setpoint",
        WaypointsCommand: "waypoints",
        TrajectoryCommand: "trajectory",
    }[type(cmd)]
    raw = encode_command(cmd)
    assert isinstance(raw, bytes)
    assert b" " not in raw
    assert decode(kind, raw) == cmd


def test_encoders_round_trip():
    raw = encode_setpoint((1, 2, 3), 0.5, velocity=[0.1, 0, 0])
    assert decode_setpoint(raw) == SetpointCommand((1.0, 2.0, 3.0), 0.5, (0.1, 0.0, 0.0))
    raw = encode_waypoints([((0, 0, 1), 0.0), ((5, 5, 2), 1.0)], speed=2.0)
    assert decode_waypoints(raw) == WaypointsCommand(
        (Waypoint((0.0, 0.0, 1.0), 0.0), Waypoint((5.0, 5.0, 2.0), 1.0)), 2.0
    )
    assert decode_trajectory(encode_trajectory("hover", (1, 1, 1))).position == (1.0, 1.0, 1.0)


def test_encoder_wire_format():
    assert encode_trajectory("helix") == b'{"type":"helix"}'
    assert json.loads(encode_setpoint((1, 2, 3))) == {"position": [1.0, 2.0, 3.0], "yaw": 0.0}
    assert json.loads(encode_waypoints([((0, 0, 1), 0.0)])) == {
        "waypoints": [{"position": [0.0, 0.0, 1.0], "yaw": 0.0}],
        "speed": 1.0,
    }


def test_out_of_volume_can_be_encoded_but_is_refused():
    raw = encode_setpoint((0, 0, -0.1))
    with pytest.raises(SchemaError) as info:
        decode_setpoint(raw)
    assert info.value.field == "position[2]"


def test_helix_with_yaw_encodes_but_is_refused():
    with pytest.raises(SchemaError) as info:
        decode_trajectory(encode_trajectory("helix", yaw=1.0))
    assert info.value.field == "yaw"


@pytest.mark.parametrize(
    "call",
    [
        lambda: encode_setpoint((0, 0, math.nan)),
        lambda: encode_setpoint((0, 0)),
        lambda: encode_setpoint((0, 0, 1), yaw=math.inf),
        lambda: encode_setpoint((0, 0, 1), velocity=(1, 2)),
        lambda: encode_waypoints([((0, 0, 1), 0.0)], speed=math.nan),
        lambda: encode_waypoints([((0, 0, 1, 2), 0.0)]),
        lambda: encode_trajectory("hover", (0, 0, math.inf)),
    ],
)
def test_encoders_refuse_invalid_numbers(call):
    with pytest.raises(ValueError):
        call()


# ------------------------------------------------------------------ acks


def test_acks():
    assert ack_ok() == b'{"ok":true}'
    assert json.loads(ack_error("speed: must be > 0")) == {
        "ok": False,
        "error": "speed: must be > 0",
    }
    assert decode_ack(ack_ok()) == (True, None)
    assert decode_ack(ack_error("z=-0.1 ≤ z_min")) == (False, "z=-0.1 ≤ z_min")
    assert len(decode_ack(ack_error("x" * 100_000))[1]) <= 1000


def test_ack_from_schema_error():
    with pytest.raises(SchemaError) as info:
        decode_setpoint(b"{}")
    assert decode_ack(ack_error(str(info.value))) == (False, "position: missing required field")


BAD_ACKS = [
    (b"nope", PAYLOAD_FIELD),
    (b"[true]", PAYLOAD_FIELD),
    (b"{}", "ok"),
    (b'{"ok":"yes"}', "ok"),
    (b'{"ok":1}', "ok"),
    (b'{"ok":false}', "error"),
    (b'{"ok":false,"error":3}', "error"),
    (b'{"ok":true,"error":"x"}', "error"),
    (b'{"ok":true,"extra":1}', "extra"),
    (b'{"ok":false,"error":NaN}', PAYLOAD_FIELD),
]


@pytest.mark.parametrize(("raw", "field"), BAD_ACKS)
def test_malformed_ack_refused(raw, field):
    with pytest.raises(SchemaError) as info:
        decode_ack(raw)
    assert info.value.field == field


# ------------------------------------------------------------------ state and status


def state_args(**over):
    args = {
        "t": 12.5,
        "position": (1.0, 2.0, 3.0),
        "velocity": (0.1, 0.2, 0.3),
        "attitude": (0.01, -0.02, 1.5),
        "setpoint": (1.1, 2.1, 3.1),
        "error": (0.1, 0.1, 0.1),
        "mode": "waypoints",
    }
    args.update(over)
    return args


def test_state_round_trip():
    raw = encode_state(**state_args(motors=(400.0, 401.0, 402.0, 403.0)))
    state = decode_state(raw)
    assert set(state) == {
        "t",
        "position",
        "velocity",
        "attitude",
        "setpoint",
        "error",
        "mode",
        "motors",
    }
    assert state["t"] == 12.5
    assert state["position"] == [1.0, 2.0, 3.0]
    assert state["attitude"] == [0.01, -0.02, 1.5]
    assert state["mode"] == "waypoints"
    assert state["motors"] == [400.0, 401.0, 402.0, 403.0]
    assert "motors" not in decode_state(encode_state(**state_args()))


def test_state_rounding_and_non_finite():
    raw = encode_state(
        **state_args(t=12345.678901234, position=(1.23456789, -0.000123456789, math.nan))
    )
    state = json.loads(raw)
    assert state["t"] == 12345.678901
    assert state["position"] == [1.23457, -0.000123457, None]
    assert b"NaN" not in raw
    assert decode_state(raw)["position"][2] is None
    assert len(encode_state(**state_args(position=(1 / 3, 2 / 3, 1 / 7)))) < 200


def test_state_accepts_numpy_like_sequences():
    raw = encode_state(**state_args(position=[1, 2, 3], error=range(3)))
    assert decode_state(raw)["error"] == [0.0, 1.0, 2.0]


@pytest.mark.parametrize(
    "over", [{"position": (1, 2)}, {"motors": (1, 2, 3)}, {"attitude": (0, 0, 0, 0)}]
)
def test_encode_state_refuses_wrong_length(over):
    with pytest.raises(ValueError):
        encode_state(**state_args(**over))


BAD_STATES = [
    (lambda s: s.pop("mode"), "mode"),
    (lambda s: s.pop("t"), "t"),
    (lambda s: s.pop("error"), "error"),
    (lambda s: s.update(mode=3), "mode"),
    (lambda s: s.update(position=[1, 2]), "position"),
    (lambda s: s.update(velocity=[1, "2", 3]), "velocity[1]"),
    (lambda s: s.update(t=True), "t"),
    (lambda s: s.update(motors=[1, 2, 3]), "motors"),
]


@pytest.mark.parametrize(("mutate", "field"), BAD_STATES)
def test_decode_state_refuses_bad_state(mutate, field):
    state = json.loads(encode_state(**state_args()))
    mutate(state)
    with pytest.raises(SchemaError) as info:
        decode_state(json.dumps(state))
    assert info.value.field == field


def test_decode_state_keeps_extra_keys_and_refuses_non_object():
    state = json.loads(encode_state(**state_args()))
    state["battery"] = 0.9
    assert decode_state(json.dumps(state))["battery"] == 0.9
    with pytest.raises(SchemaError) as info:
        decode_state(b"[1,2,3]")
    assert info.value.field == PAYLOAD_FIELD
    raw = encode_state(**state_args()).replace(b'"t":12.5', b'"t":1e400')
    with pytest.raises(SchemaError) as info:
        decode_state(raw)
    assert info.value.field == "t"
    raw = encode_state(**state_args()).replace(b'"t":12.5', b'"t":NaN')
    with pytest.raises(SchemaError) as info:
        decode_state(raw)
    assert info.value.field == PAYLOAD_FIELD


def test_status_events():
    assert json.loads(encode_status("accepted", kind="waypoints", count=3)) == {
        "event": "accepted",
        "kind": "waypoints",
        "count": 3,
    }
    raw = encode_status("rejected", kind="setpoint", error="position[2]: z below z_min")
    assert json.loads(raw)["error"] == "position[2]: z below z_min"
    assert encode_status("trajectory_finished") == b'{"event":"trajectory_finished"}'
    assert json.loads(encode_status("failsafe", reason="command timeout"))["reason"] == (
        "command timeout"
    )
    assert next(iter(json.loads(encode_status("failsafe", reason="x")))) == "event"


def test_status_values_made_json_safe():
    raw = encode_status("failsafe", reason="diverged", error=(math.nan, 1.0, math.inf))
    assert json.loads(raw)["error"] == [None, 1.0, None]
    with pytest.raises(ValueError):
        encode_status("")


# ------------------------------------------------------------------ key expressions


def test_keys():
    k = keys("uav1")
    assert isinstance(k, Keys)
    assert k.setpoint == "quadctl/uav1/setpoint"
    assert k.waypoints == "quadctl/uav1/waypoints"
    assert k.trajectory == "quadctl/uav1/trajectory"
    assert k.state == "quadctl/uav1/state"
    assert k.status == "quadctl/uav1/status"
    assert k.alive == "quadctl/uav1/alive"
    assert keys() == k
    assert keys("Drone_2-b").alive == "quadctl/Drone_2-b/alive"
    assert k.command("waypoints") == k.waypoints
    with pytest.raises(ValueError):
        k.command("state")


@pytest.mark.parametrize(
    "name", ["", "*", "uav*", "**", "uav$1", "a/b", "uav?", "uav 1", "uav1\n", "uäv", None, 7]
)
def test_bad_vehicle_name_refused(name):
    with pytest.raises(ValueError):
        keys(name)
    with pytest.raises(ValueError):
        Keys(name)


# ------------------------------------------------------------------ hostile input (found by a
# differential fuzz of the stdlib decoder against the msgspec one)


@pytest.mark.parametrize(
    ("kind", "raw", "field"),
    [
        ("setpoint", '{"\\ud800":1}', "\\ud800"),  # an escaped lone surrogate, as a key
        ("setpoint", '{"position":[0,"\\ud800",1]}', "position[1]"),  # and as a value
        ("waypoints", '{"waypoints":[{"position":[0,0,1],"yaw":"\\udc00"}]}', "waypoints[0].yaw"),
        ("trajectory", '{"type":"\\ud800"}', "type"),
        ("setpoint", '{"position":[1,2,3],"x` - at `$.speed":1}', "x` - at `$.speed"),
        ("setpoint", '{"posi`tion":[1,2,3]}', "posi`tion"),
        ("trajectory", '{"type":"x - at `$.foo"}', "type"),
        ("trajectory", '{"position":' + "[" * 3000 + "]" * 3000 + "}", PAYLOAD_FIELD),
    ],
)
def test_hostile_payloads_are_refused_by_field_never_crash(kind, raw, field):
    with pytest.raises(SchemaError) as info:
        decode(kind, raw)
    assert info.value.field == field


def test_a_state_keeps_what_it_does_not_check():
    state = json.loads(encode_state(**state_args()))
    deep = json.dumps({**state, "link": {"a": [[[[[[[[[[[[[[[[[[[[[[]]]]]]]]]]]]]]]]]]]]]]}})
    assert decode_state(
        deep.replace("[[[[", "[" * 100 + "[[[[").replace("]]]]", "]" * 100 + "]]]]")
    )
    for extra in ({"link": None}, {"nearest": None}, {"sliding": [1]}, {"\ud800": 1}):
        assert decode_state(json.dumps({**state, **extra})) is not None
    overflow = json.dumps({**state, "link": {"loss": 1}}).replace('"loss": 1', '"loss": 1e400')
    assert decode_state(overflow)["link"]["loss"] == math.inf


@settings(max_examples=300, derandomize=True)
@given(st.lists(st.floats(width=64), min_size=3, max_size=3))
def test_state_vectors_keep_six_significant_digits_non_finite_null(values):
    expected = [float(f"{v:.6g}") if math.isfinite(v) else None for v in values]
    state = json.loads(encode_state(**state_args(position=values, velocity=tuple(values))))
    assert state["position"] == expected == state["velocity"]
