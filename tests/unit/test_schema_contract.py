"""The published JSON Schemas (issue 13): current on disk, valid draft 2020-12, and judging
every payload of the schema tests — and generated ones — as the controller does.

The independent side is `jsonschema` loaded with the published schema, on the document an
ordinary JSON parser makes of the payload (NaN/Infinity are not JSON; numbers too large for
a float become ±inf, as in JavaScript). Two of the controller's rules are beyond JSON
Schema, which judges a parsed document: the payload's size in bytes and a key given twice.
There the two must disagree in exactly one way (the controller refuses, the schema cannot
see it), and the schemas' descriptions say so.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from jsonschema import Draft202012Validator
from test_schemas import BAD, BAD_ACKS, BAD_STATES, WP, encode_state, state_args, wps

from bridge import schemas
from bridge.schemas import MAX_PAYLOAD_BYTES, FlightVolume, SchemaError
from quadctl import reports

DOCS = Path(__file__).resolve().parents[2] / "docs" / "schemas"
SMALL = FlightVolume(x_max=5, y_max=5, z_min=0.5, z_max=10)
VALIDATORS = {
    volume: {name: Draft202012Validator(s) for name, s in schemas.json_schemas(volume).items()}
    for volume in (schemas.DEFAULT_VOLUME, SMALL)
}

GOOD = [
    ("setpoint", '{"position":[1,2,3]}'),
    (
        "setpoint",
        '{"position":[1.5,-2,3],"yaw":-1.25,"velocity":[0.5,0,-1],"acceleration":[0,0,0.25]}',
    ),
    ("setpoint", '{"position":[100,0,0]}'),
    ("setpoint", '{"position":[-100,100,100]}'),
    ("setpoint", '{"position":[0,0,1],"yaw":12.566370614359172}'),
    ("setpoint", '{"position":[0,0,1],"velocity":[20,-20,0],"acceleration":[-20,-20,-20]}'),
    ("setpoint", '{ "position" : [ 0 , 0 , 1 ] }'),  # blanks: the slow path
    ("setpoint", '{"p\\u006fsition":[0,0,1]}'),  # an escaped key: the slow path
    ("setpoint", b'{"position":[0,0,1]}' + b" " * (MAX_PAYLOAD_BYTES - 20)),  # at the cap
    ("waypoints", wps(WP)),
    (
        "waypoints",
        '{"waypoints":[{"position":[0,0,1]},{"position":[1,2,3],"yaw":1.5}],"speed":2.5}',
    ),
    ("waypoints", wps(WP, extra=',"speed":20')),
    ("waypoints", wps('{"position":[0,0,0]}')),
    ("waypoints", json.dumps({"waypoints": [{"position": [1, 2, 3], "yaw": 0.0}] * 1000})),
    ("trajectory", '{"type":"helix"}'),
    ("trajectory", '{"type":"hover"}'),
    ("trajectory", '{"type":"hover","position":[1,2,3],"yaw":0.5}'),
    ("trajectory", '{"yaw":0.5,"type":"hover"}'),
]
DUPLICATES = [  # refused by the controller, beyond a JSON Schema
    ("setpoint", '{"position":[0,0,1],"position":[0,0,2]}'),
    ("setpoint", '{"position":[0,0,1],"p\\u006fsition":[0,0,2]}'),
    ("setpoint", '{"position" :[0,0,1],"position" :[0,0,2]}'),
    ("waypoints", wps('{"position":[0,0,1],"yaw":0,"yaw":1}', WP)),
    ("waypoints", wps('{"position":[0,0,1],"yaw":1,"yaw":2}', '{"position":[0,0,2]}')),
    ("waypoints", '{"waypoints":[{"position":[0,0,1]}],"speed":1,"speed":2}'),
    ("trajectory", '{"type":"hover","type":"hover"}'),
]


def as_bytes(raw) -> bytes:
    return raw.encode() if isinstance(raw, str) else bytes(raw)


def parse(raw: bytes):
    """What an ordinary JSON parser makes of the payload, or None when it is not JSON."""

    def not_json(literal):
        raise ValueError(literal)

    try:
        return json.loads(raw.decode("utf-8"), parse_constant=not_json, parse_int=float)
    except (ValueError, RecursionError):
        return None


def schema_takes(name: str, raw, volume=schemas.DEFAULT_VOLUME) -> bool:
    document = parse(as_bytes(raw))
    return document is not None and VALIDATORS[volume][name].is_valid(document)


def controller_takes(kind: str, raw, volume=schemas.DEFAULT_VOLUME) -> bool:
    try:
        if kind == "ack":
            schemas.decode_ack(raw)
        elif kind == "state":
            schemas.decode_state(raw)
        else:
            schemas.decode(kind, raw, volume)
    except SchemaError:
        return False
    return True


def beyond_schema(raw) -> bool:
    """A payload whose verdict JSON Schema cannot give: too large, or a key twice."""
    data = as_bytes(raw)
    if len(data) > MAX_PAYLOAD_BYTES:
        return True

    def pairs(items):
        if len({key for key, _ in items}) < len(items):
            raise KeyError("duplicate")
        return dict(items)

    try:
        json.loads(data.decode("utf-8"), object_pairs_hook=pairs)
    except KeyError:
        return True
    except (ValueError, RecursionError):
        pass
    return False


def test_the_files_in_docs_are_current():
    """The zenoh payloads' schemas and those of the `up --json` reports."""
    published = {**schemas.json_schemas(), **reports.json_schemas()}
    on_disk = {path.stem for path in DOCS.glob("*.json")}
    assert on_disk == set(published)
    for name, schema in published.items():
        written = json.loads((DOCS / f"{name}.json").read_text(encoding="utf-8"))
        assert written == schema, (
            f"docs/schemas/{name}.json is stale: quadctl schema --out docs/schemas"
        )


def test_every_schema_is_valid_draft_2020_12_and_says_what_it_cannot_express():
    for name, schema in schemas.json_schemas().items():
        Draft202012Validator.check_schema(schema)
        assert "at most once" in schema["description"], name
        assert str(MAX_PAYLOAD_BYTES) in schema["description"], name
    position = schemas.json_schemas(SMALL)["setpoint"]["$defs"]["SetpointPayload"]["properties"]
    x, _, z = position["position"]["prefixItems"]
    assert (x["minimum"], x["maximum"], z["minimum"], z["maximum"]) == (-5, 5, 0.5, 10)
    assert "--flight-volume" in position["position"]["description"]


CORPUS = [(kind, raw) for kind, raw, _ in BAD] + GOOD + DUPLICATES


@pytest.mark.parametrize(("kind", "raw"), CORPUS)
def test_the_controller_and_the_published_schema_agree(kind, raw):
    controller = controller_takes(kind, raw)
    if beyond_schema(raw):
        assert not controller
        assert schema_takes(kind, raw) == (parse(as_bytes(raw)) is not None and not controller)
        return
    assert controller == schema_takes(kind, raw), raw


@pytest.mark.parametrize(("kind", "raw"), CORPUS)
def test_they_agree_on_a_smaller_flight_volume(kind, raw):
    if beyond_schema(raw):
        return
    assert controller_takes(kind, raw, SMALL) == schema_takes(kind, raw, SMALL), raw


def test_duplicates_and_size_are_the_only_disagreements():
    for kind, raw in DUPLICATES:
        assert not controller_takes(kind, raw), raw
        assert schema_takes(kind, raw), raw  # the parsed document keeps the last: valid
    body = b'{"position":[0,0,1]}'
    too_big = body + b" " * (MAX_PAYLOAD_BYTES + 1 - len(body))
    assert not controller_takes("setpoint", too_big) and schema_takes("setpoint", too_big)


STATE_CASES = [json.loads(encode_state(**state_args()))]
for _mutate, _ in BAD_STATES:
    STATE_CASES.append(json.loads(encode_state(**state_args())))
    _mutate(STATE_CASES[-1])
STATE_CASES += [
    {**STATE_CASES[0], "battery": 0.9},  # an extra key is allowed
    {**STATE_CASES[0], "position": [None, 1.0, 2.0]},
    {**STATE_CASES[0], "t": None},
    json.loads(encode_state(**state_args(motors=(1, 2, 3, 4), nearest=("uav2", 3.5)))),
    {**STATE_CASES[0], "nearest": {"vehicle": 2}},
]


@pytest.mark.parametrize("state", STATE_CASES)
def test_state_payloads_agree(state):
    raw = json.dumps(state).encode()
    assert controller_takes("state", raw) == schema_takes("state", raw)


@pytest.mark.parametrize(
    "raw", [raw for raw, _ in BAD_ACKS] + [b'{"ok":true}', b'{"ok":false,"error":"x"}']
)
def test_ack_payloads_agree(raw):
    assert controller_takes("ack", raw) == schema_takes("ack", raw)


# ------------------------------------------------------------------ generated payloads

numbers = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False, width=64),
    st.integers(min_value=-(10**400), max_value=10**400),
    st.sampled_from([1e400, -1e400, -0.0, 4 * math.pi, 12.57, 20, 20.000001, 100, 100.5]),
)
edges = st.sampled_from([0, 0.5, -5, 5, 10, 100, -100, 100.5, 120])
horizontal = st.one_of(st.floats(-4.9, 4.9), st.floats(-4.9, 4.9), st.floats(-120, 120), edges)
vertical = st.one_of(st.floats(0.5, 9.9), st.floats(0.5, 9.9), st.floats(-1, 120), edges)
scalars = st.one_of(numbers, st.booleans(), st.none(), st.sampled_from(["helix", "hover", "1"]))
anything = st.one_of(scalars, st.lists(scalars, max_size=4), st.dictionaries(st.just("x"), scalars))


def mostly(valid, invalid=anything):
    """`valid` seven times in eight."""
    return st.sampled_from([valid] * 7 + [invalid]).flatmap(lambda chosen: chosen)


vectors = st.tuples(horizontal, horizontal, vertical).map(list)
feed_forward = st.lists(st.floats(-21, 21), min_size=3, max_size=3)
yaws = st.one_of(st.floats(-13, 13), st.integers(-13, 13))
waypoint = st.fixed_dictionaries({"position": mostly(vectors)}, optional={"yaw": mostly(yaws)})


def with_extra(objects):
    """Objects, now and then with a field no schema has."""
    odd = st.tuples(objects, anything).map(lambda pair: {**pair[0], "colour": pair[1]})
    return mostly(objects, odd)


COMMAND_OBJECTS = {
    "setpoint": with_extra(
        st.fixed_dictionaries(
            {"position": mostly(vectors)},
            optional={
                "yaw": mostly(yaws),
                "velocity": mostly(feed_forward),
                "acceleration": mostly(feed_forward),
            },
        )
    ),
    "waypoints": with_extra(
        st.fixed_dictionaries(
            {"waypoints": mostly(st.lists(with_extra(waypoint), max_size=4))},
            optional={"speed": mostly(st.floats(-1, 21))},
        )
    ),
    "trajectory": with_extra(
        st.fixed_dictionaries(
            {"type": st.sampled_from(["helix", "hover", "hover", "loop"])},
            optional={"position": mostly(vectors), "yaw": mostly(yaws)},
        )
    ),
}


def dumps(obj) -> bytes:
    """JSON text of a generated object; a non-finite float is written as 1e400 (too large)."""
    return (
        json.dumps(obj, allow_nan=True)
        .replace("-Infinity", "-1e400")
        .replace("Infinity", "1e400")
        .encode()
    )


@settings(max_examples=300, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.data(), st.sampled_from(schemas.COMMAND_KINDS), st.booleans())
def test_generated_payloads_are_judged_alike(data, kind, small):
    raw = dumps(data.draw(COMMAND_OBJECTS[kind]))
    volume = SMALL if small else schemas.DEFAULT_VOLUME
    assert controller_takes(kind, raw, volume) == schema_takes(kind, raw, volume), raw
