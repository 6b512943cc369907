"""Zenoh wire schemas (SPEC §5): the one place that decodes, validates and encodes payloads.

The contract is declared once, as msgspec Structs (the ``*Payload`` classes below): msgspec
decodes and validates a payload in one pass, and the same classes give the JSON Schema that
quadctl publishes (:func:`json_schemas`; ``quadctl schema``, ``docs/schemas/``, and the
queryable ``quadctl/<v>/schema``).  No zenoh import here, so the controller, ``quadctl send``
and the tests share exactly this contract.  Payloads are compact UTF-8 JSON in SI units, ENU
world frame (metres, radians, seconds).

Validation is strict.  Every refusal is a :class:`SchemaError` whose ``field`` is the path of
the innermost offending JSON element, e.g. ``"speed"``, ``"waypoints[3].position"`` (wrong
length) or ``"waypoints[3].position[2]"`` (a bad or out-of-volume component).  Problems with
the payload as a whole (too large, not UTF-8, not JSON, duplicate key, top level not an
object) use the field ``"<payload>"``.  Rules:

* unknown fields are refused at every level; unknown fields are reported before missing ones
  (a trajectory's ``type`` is read first);
* a string holding an escaped unpaired surrogate (``"\\ud800"``) is not Unicode: refused;
* numbers are JSON ints or floats, never ``true``/``false``; NaN, ``Infinity`` and numbers that
  overflow a float (``1e400``) are refused;
* optional fields are omitted to take their default; ``null`` is refused;
* positions must lie in the :class:`FlightVolume`; velocity and acceleration feed-forward are
  not positions and are bounded per component by ``MAX_VELOCITY`` / ``MAX_ACCELERATION``;
* yaw must be finite with ``|yaw| <= MAX_YAW`` (4π rad);
* a waypoint list holds 1 to ``MAX_WAYPOINTS`` entries, cruise speed is in (0, ``MAX_SPEED``];
* a raw payload is at most ``MAX_PAYLOAD_BYTES`` bytes, checked before parsing;
* a key appears at most once in an object.

How a payload is judged: msgspec decodes it into its Struct (one C pass); it is taken when
that succeeds, it holds no escape (``\\``) and every key occurs in the bytes exactly as often
as in the decoded value (so no key is duplicated: msgspec, like most parsers, keeps the last).
Anything else — a refusal, a NaN, a duplicate — is judged again on the slow path: the
standard library's parser (which names duplicates and locates NaN/Infinity) and
``msgspec.convert`` of its result, whose error is put in the words and paths above.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from dataclasses import field as _dc_field
from typing import Annotated, Any

import msgspec
import numpy as np
from msgspec import UNSET, Meta, Struct, UnsetType

from quadctl.commands import (
    DEFAULT_SPEED,
    DEFAULT_VOLUME,
    Command,
    FlightVolume,
    SchemaError,
    SetpointCommand,
    TrajectoryCommand,
    Waypoint,
    WaypointsCommand,
)
from quadctl.state import Vec3

__all__ = [
    "COMMAND_KINDS",
    "DEFAULT_SPEED",
    "DEFAULT_VEHICLE",
    "DEFAULT_VOLUME",
    "MAX_ACCELERATION",
    "MAX_PAYLOAD_BYTES",
    "MAX_SPEED",
    "MAX_VELOCITY",
    "MAX_WAYPOINTS",
    "MAX_YAW",
    "PAYLOAD_FIELD",
    "SCHEMA_NAMES",
    "STATE_KEYS",
    "TRAJECTORY_TYPES",
    "Command",
    "FlightVolume",
    "Keys",
    "SchemaError",
    "SetpointCommand",
    "TrajectoryCommand",
    "Vec3",
    "Waypoint",
    "WaypointsCommand",
    "ack_error",
    "ack_ok",
    "decode",
    "decode_ack",
    "decode_plan",
    "decode_setpoint",
    "decode_state",
    "decode_trajectory",
    "decode_waypoints",
    "encode_command",
    "encode_plan",
    "encode_setpoint",
    "encode_state",
    "encode_status",
    "encode_trajectory",
    "encode_waypoints",
    "json_schemas",
    "keys",
]


PAYLOAD_FIELD = "<payload>"
MAX_PAYLOAD_BYTES = 256 * 1024  # raw payload cap, checked before JSON parsing
MAX_WAYPOINTS = 1000
MAX_SPEED = 20.0  # m/s, upper bound of the waypoint cruise speed
MAX_VELOCITY = 20.0  # m/s, per-component bound of the setpoint velocity feed-forward
MAX_ACCELERATION = 20.0  # m/s², per-component bound of the acceleration feed-forward
MAX_YAW = 4.0 * math.pi  # rad, |yaw| bound (any finite angle up to two turns either way)
MAX_ERROR_CHARS = 1000  # ack error messages are truncated to this length
TRAJECTORY_TYPES = ("helix", "hover")
COMMAND_KINDS = ("setpoint", "waypoints", "trajectory")
STATE_KEYS = ("t", "position", "velocity", "attitude", "setpoint", "error", "mode")
STATE_SIG_DIGITS = 6  # significant digits of the state vectors
STATE_TIME_DECIMALS = 6  # state time is rounded to microseconds, not significant digits
DEFAULT_VEHICLE = "uav1"
FLOAT_MAX = 1.7976931348623157e308  # the largest finite float: "finite" in JSON Schema

_SHORT = 64  # longest user-supplied text echoed into an error message


Raw = bytes | bytearray | memoryview | str


# --------------------------------------------------------------------------- the wire contract

Number = Annotated[float, Meta(ge=-FLOAT_MAX, le=FLOAT_MAX, description="a finite number")]
Position = Annotated[
    tuple[Number, Number, Number],
    Meta(description="[x, y, z] m, ENU world frame, inside the controller's flight volume"),
]
Yaw = Annotated[
    float, Meta(ge=-MAX_YAW, le=MAX_YAW, description="heading, rad (ENU, 0 = east); default 0")
]


def _bounded_vec3(limit: float, description: str) -> Any:
    """Three numbers, each within ±limit."""
    component = Annotated[float, Meta(ge=-limit, le=limit)]
    return Annotated[tuple[component, component, component], Meta(description=description)]


Velocity = _bounded_vec3(MAX_VELOCITY, "velocity feed-forward [vx, vy, vz], m/s")
Acceleration = _bounded_vec3(MAX_ACCELERATION, "acceleration feed-forward [ax, ay, az], m/s²")
StateVector = Annotated[
    list[Number | None],
    Meta(min_length=3, max_length=3, description="3 numbers; null if not finite"),
]


class SetpointPayload(Struct, forbid_unknown_fields=True, frozen=True):
    """quadctl/<v>/setpoint: fly to a position (with optional feed-forward terms)."""

    position: Position
    yaw: Yaw | UnsetType = UNSET
    velocity: Velocity | UnsetType = UNSET
    acceleration: Acceleration | UnsetType = UNSET


class WaypointPayload(Struct, forbid_unknown_fields=True, frozen=True):
    """One waypoint."""

    position: Position
    yaw: Yaw | UnsetType = UNSET


class WaypointsPayload(Struct, forbid_unknown_fields=True, frozen=True):
    """quadctl/<v>/waypoints: fly through the waypoints on a smooth (C2) path at `speed`."""

    waypoints: Annotated[list[WaypointPayload], Meta(min_length=1, max_length=MAX_WAYPOINTS)]
    speed: (
        Annotated[float, Meta(gt=0.0, le=MAX_SPEED, description="cruise speed, m/s; default 1")]
        | UnsetType
    ) = UNSET


class HelixPayload(Struct, tag="helix", tag_field="type", forbid_unknown_fields=True):
    """The paper's helix (scenario I), from where the vehicle is; takes no parameters."""


class HoverPayload(Struct, tag="hover", tag_field="type", forbid_unknown_fields=True):
    """Hold `position` (default: where the reference is now) with heading `yaw`."""

    position: Position | UnsetType = UNSET
    yaw: Yaw | UnsetType = UNSET


TrajectoryPayload = HelixPayload | HoverPayload


class AckPayload(Struct, forbid_unknown_fields=True):
    """The reply to a command sent as a query: `ok`, and `error` exactly when it is false."""

    ok: bool
    error: str | UnsetType = UNSET


class StatePayload(Struct):
    """quadctl/<v>/state, 50 times a wall-clock second: the vehicle as the controller
    sees it. Vectors keep 6 significant digits; keys not listed may be added (ignore them)."""

    t: Annotated[Number | None, Meta(description="plant time, s (µs resolution)")]
    position: StateVector
    velocity: StateVector
    attitude: Annotated[StateVector, Meta(description="[roll, pitch, yaw], rad")]
    setpoint: Annotated[StateVector, Meta(description="reference position, m")]
    error: Annotated[StateVector, Meta(description="reference minus position, m")]
    mode: Annotated[str, Meta(description="the flight mode")]
    motors: (
        Annotated[list[Number | None], Meta(min_length=4, max_length=4, description="rad/s")]
        | UnsetType
    ) = UNSET
    # informative, not checked (a reader ignores what it does not know):
    link: Annotated[
        Any, Meta(description="plant link health: states_per_s, loss, age_p50_ms, age_p99_ms…")
    ] = UNSET
    nearest: Annotated[
        Any, Meta(description="a fleet's closest other vehicle: {vehicle, distance_m}")
    ] = UNSET
    sliding: Annotated[Any, Meta(description="sliding-mode internals (s_o, ξ^e, …)")] = UNSET


class StatusPayload(Struct):
    """quadctl/<v>/status: an event. Events: accepted (kind, …), rejected (kind, error),
    trajectory_finished, waypoint_reached, mission_item_reached, failsafe (reason),
    link_degraded / link_recovered (the link's health), separation (vehicle, distance_m),
    and the flight's notices (reason). Each event carries its own extra fields."""

    event: Annotated[str, Meta(min_length=1)]


class PlanPayload(Struct):
    """quadctl/<v>/plan: where this vehicle's reference will be, [t, x, y, z] in the
    plant's time (s, m), for the fleet's separation monitors."""

    samples: list[tuple[Number, Number, Number, Number]]


# --------------------------------------------------------------------------- judging


class _NonFinite:
    """Stand-in for a NaN/Infinity literal (or an overflowing number) on the slow path, so
    the refusal can name the field it sits in."""

    __slots__ = ("literal",)

    def __init__(self, literal: str) -> None:
        self.literal = literal


def _short(text: str) -> str:
    return text if len(text) <= _SHORT else text[: _SHORT - 1] + "…"


def _type(value: Any) -> str:
    """JSON type name of a decoded value, for error messages."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int | float | _NonFinite):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list):
        return "array"
    if isinstance(value, dict):
        return "object"
    return type(value).__name__


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise SchemaError(PAYLOAD_FIELD, f"duplicate key {_short(key)!r}")
        out[key] = value
    return out


def _float_or_marker(text: str) -> float | _NonFinite:
    value = float(text)
    return value if math.isfinite(value) else _NonFinite(text)


def _bytes(raw: Raw) -> bytes:
    """The payload's bytes, size-checked before anything is parsed."""
    if isinstance(raw, str):
        if len(raw) > MAX_PAYLOAD_BYTES:
            raise SchemaError(PAYLOAD_FIELD, f"payload exceeds {MAX_PAYLOAD_BYTES} bytes")
        try:
            data = raw.encode("utf-8")
        except UnicodeEncodeError:
            raise SchemaError(PAYLOAD_FIELD, "payload is not valid UTF-8") from None
    elif isinstance(raw, bytes | bytearray | memoryview):
        data = bytes(raw)
    else:
        raise SchemaError(PAYLOAD_FIELD, f"expected bytes or str, got {type(raw).__name__}")
    if len(data) > MAX_PAYLOAD_BYTES:
        raise SchemaError(PAYLOAD_FIELD, f"payload exceeds {MAX_PAYLOAD_BYTES} bytes")
    return data


def _load(data: bytes, locate_non_finite: bool) -> Any:
    """The slow path's parse (standard library): duplicate keys refused, NaN/Infinity and
    overflowing numbers kept as markers to be named where they sit (or refused outright)."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SchemaError(PAYLOAD_FIELD, f"payload is not valid UTF-8 (byte {exc.start})") from None

    def refuse(literal: str) -> Any:
        raise SchemaError(PAYLOAD_FIELD, f"{literal} is not allowed (numbers must be finite)")

    try:
        if locate_non_finite:
            return json.loads(
                text,
                parse_constant=_NonFinite,
                parse_float=_float_or_marker,
                object_pairs_hook=_no_duplicates,
            )
        # inf from an overflow stays inf: the bounds of a checked number refuse it
        return json.loads(text, parse_constant=refuse, object_pairs_hook=_no_duplicates)
    except SchemaError:
        raise
    except json.JSONDecodeError as exc:
        msg = f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
        raise SchemaError(PAYLOAD_FIELD, msg) from None
    except (ValueError, RecursionError) as exc:  # e.g. int digit limit, absurd nesting
        raise SchemaError(PAYLOAD_FIELD, f"not valid JSON: {_short(str(exc))}") from None


_KEY_END = re.compile(rb'"\s+:')


def _keys_unique(data: bytes, keys: int) -> bool:
    """True when no key can have been given twice in a payload that decoded to a value
    holding ``keys`` keys.  With no escape and no blank between a quote and a colon, every
    key ends in the two bytes ``":`` and nothing else does (a string value followed by a
    colon is not JSON), so the payload holds exactly ``data.count(b'":')`` keys; a payload
    that is not so plain only goes to the slow path."""
    if b"\\" in data or _KEY_END.search(data):
        return False
    return data.count(b'":') == keys


_AT = re.compile(r" - at `\$((?:\.[A-Za-z_]\w*|\[\d+\])*)`$")  # msgspec's path, at the end
_UNKNOWN = "Object contains unknown field `"
_STEP = re.compile(r"\.([^.\[]+)|\[(\d+)\]")
_NOWHERE = object()
_UNITS = {"velocity": " m/s", "acceleration": " m/s²", "speed": " m/s", "yaw": " rad"}


def _at(obj: Any, path: str) -> Any:
    """The element of a parsed payload at a msgspec path such as `.waypoints[3].position`
    (_NOWHERE if there is none)."""
    try:
        for key, index in _STEP.findall(path):
            obj = obj[key] if key else obj[int(index)]
    except (KeyError, IndexError, TypeError):
        return _NOWHERE
    return obj


def _split(message: str, obj: Any) -> tuple[str, str]:
    """(what, path) of a msgspec error message. A key's own text may look like a path: an
    unknown field is placed where the parsed payload holds a key of that name."""
    at = _AT.search(message)
    if at is None:
        return message, ""
    if (
        message.startswith(_UNKNOWN)
        and isinstance(obj, dict)
        and message[len(_UNKNOWN) : -1] in obj
    ):
        return message, ""  # a key at the top whose name ends like a path
    return message[: at.start()], at[1]


def _leaf(path: str) -> str:
    names = [key for key, _ in _STEP.findall(path) if key]
    return names[-1] if names else ""


def _refusal(error: msgspec.ValidationError, obj: Any) -> SchemaError:
    """msgspec's refusal in this module's words, at this module's path."""
    what, path = _split(str(error), obj)
    field = path.lstrip(".")
    value = _at(obj, path)
    if what.startswith((_UNKNOWN, "Object missing required field `")):
        name = _short(what[what.index("`") + 1 : -1])
        field = f"{field}.{name}" if field else name
        unknown = what.startswith("Object contains")
        return SchemaError(field, "unknown field" if unknown else "missing required field")
    if isinstance(value, _NotUnicode):
        return SchemaError(field, "not Unicode text (an escaped unpaired surrogate)")
    if isinstance(value, _NonFinite):
        literal = value.literal
        if literal in ("NaN", "Infinity", "-Infinity"):
            return SchemaError(field, f"{literal} is not allowed (numbers must be finite)")
        return SchemaError(field, "number is too large")
    if what == "Number out of range":
        return SchemaError(field, "number is too large")
    if what.startswith("Expected `object`"):
        if not field:
            return SchemaError(
                PAYLOAD_FIELD, f"top level must be a JSON object, got {_type(value)}"
            )
        return SchemaError(field, f"expected an object, got {_type(value)}")
    if what.startswith("Expected `array` of length"):
        if _leaf(path) == "waypoints" and not field.endswith("]"):
            if not value:
                return SchemaError(field, "expected at least 1 waypoint, got 0")
            return SchemaError(field, f"{len(value)} waypoints exceed the limit of {MAX_WAYPOINTS}")
        size = re.search(r"length \D*(\d+)", what)[1]
        return SchemaError(field, f"expected {size} numbers, got {len(value)}")
    if what.startswith("Expected `array`"):
        if field == "waypoints":
            return SchemaError(field, f"expected an array of waypoints, got {_type(value)}")
        if field == "samples":
            return SchemaError(field, f"expected an array of [t, x, y, z], got {_type(value)}")
        size = 4 if _leaf(path) == "motors" or field.startswith("samples") else 3
        return SchemaError(field, f"expected an array of {size} numbers, got {_type(value)}")
    bound = re.fullmatch(r"Expected `float(?: \| null)?` (<=|>=|<|>) (\S+)", what)
    if bound:
        op, limit, unit = bound[1], float(bound[2]), _UNITS.get(_leaf(path), "")
        if abs(limit) == FLOAT_MAX:
            return SchemaError(field, "number is too large")
        if _leaf(path) == "yaw":
            return SchemaError(
                field, f"{value!r} rad exceeds the limit |yaw| <= 4π ({MAX_YAW:.6g})"
            )
        return SchemaError(field, f"must be {op} {limit:g}{unit}, got {value!r}")
    if what.startswith("Invalid value") and _leaf(path) == "type":
        names = ", ".join(TRAJECTORY_TYPES)
        return SchemaError(field, f"unknown trajectory type {_short(value)!r}; allowed: {names}")
    expected = re.match(r"Expected `(\w+)`", what)
    if expected:
        name = {"float": "a number", "str": "a string", "bool": "a bool"}.get(expected[1])
        return SchemaError(field, f"expected {name or expected[1]}, got {_type(value)}")
    return SchemaError(field or PAYLOAD_FIELD, _short(what))


class _Judge:
    """Decode a payload into a wire Struct: msgspec's fast path, the slow path when that
    refuses or a key may be duplicated (see the module's docstring)."""

    def __init__(self, payload: Any, locate_non_finite: bool = True) -> None:
        self.type = payload
        self.decoder = msgspec.json.Decoder(payload)
        self.locate_non_finite = locate_non_finite

    def __call__(self, raw: Raw, keys: Callable[[Any], int]) -> Any:
        """The payload's wire value; ``keys`` counts the keys a decoded value holds."""
        data = _bytes(raw)
        try:
            value = self.decoder.decode(data)
        except (msgspec.MsgspecError, ValueError, RecursionError):  # e.g. not UTF-8, deep
            pass
        else:
            if _keys_unique(data, keys(value)):
                return value
        return self.convert(_load(data, self.locate_non_finite))

    def convert(self, obj: Any) -> Any:
        """The slow path's judgement of a parsed payload (only SchemaError comes out)."""
        try:
            return msgspec.convert(obj, self.type)
        except msgspec.ValidationError as exc:
            try:
                refusal = _refusal(exc, obj)
            except Exception:  # a refusal all the same, in msgspec's words
                refusal = SchemaError(PAYLOAD_FIELD, _short(str(exc)))
            raise refusal from None
        except UnicodeError:  # an escaped lone surrogate: judged again with it marked
            return self.convert(_mark_surrogates(obj))
        except (ValueError, RecursionError) as exc:
            raise SchemaError(PAYLOAD_FIELD, f"cannot be read: {_short(str(exc))}") from None


class _NotUnicode:
    """Stand-in for a string holding an escaped unpaired surrogate (msgspec cannot take
    it), so the refusal can name the field it sits in."""

    __slots__ = ()


def _mark_surrogates(value: Any) -> Any:
    """`value` with each string holding a lone surrogate marked, each such key escaped."""
    if isinstance(value, str):
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            return _NotUnicode()
        return value
    if isinstance(value, dict):
        return {
            key.encode("utf-8", "backslashreplace").decode(): _mark_surrogates(item)
            for key, item in value.items()
        }
    if isinstance(value, list):
        return [_mark_surrogates(item) for item in value]
    return value


def _keys(value: Struct) -> int:
    """How many keys a flat wire Struct was given: its set fields (and its tag)."""
    fields = sum(getattr(value, name) is not UNSET for name in value.__struct_fields__)
    return fields + (value.__struct_config__.tag is not None)


def _yaw(value: float | UnsetType) -> float:
    return 0.0 if value is UNSET else value


# --------------------------------------------------------------------------- decoders

_SETPOINT = _Judge(SetpointPayload)
_WAYPOINTS = _Judge(WaypointsPayload)
_TRAJECTORY = _Judge(TrajectoryPayload)
_ACK = _Judge(AckPayload, locate_non_finite=False)
_OBJECT = _Judge(dict[str, Any], locate_non_finite=False)
_STATE = _Judge(StatePayload, locate_non_finite=False)
_PLAN = _Judge(PlanPayload)


def decode_setpoint(raw: Raw, volume: FlightVolume = DEFAULT_VOLUME) -> SetpointCommand:
    """Decode and validate a setpoint payload."""
    wire = _SETPOINT(raw, _keys)
    velocity = None if wire.velocity is UNSET else wire.velocity
    acceleration = None if wire.acceleration is UNSET else wire.acceleration
    position = volume.check(wire.position, "position")
    return SetpointCommand(position, _yaw(wire.yaw), velocity, acceleration)


def _waypoints_keys(payload: WaypointsPayload) -> int:
    points = payload.waypoints
    yaws = sum(point.yaw is not UNSET for point in points)
    return _keys(payload) + len(points) + yaws


def decode_waypoints(raw: Raw, volume: FlightVolume = DEFAULT_VOLUME) -> WaypointsCommand:
    """Decode and validate a waypoints payload."""
    wire = _WAYPOINTS(raw, _waypoints_keys)
    x_max, y_max, z_min, z_max = volume.x_max, volume.y_max, volume.z_min, volume.z_max
    waypoints = []
    for i, point in enumerate(wire.waypoints):
        position = point.position
        x, y, z = position
        if not (-x_max <= x <= x_max and -y_max <= y <= y_max and z_min <= z <= z_max):
            volume.check(position, f"waypoints[{i}].position")
        waypoints.append(Waypoint(position, 0.0 if point.yaw is UNSET else point.yaw))
    speed = DEFAULT_SPEED if wire.speed is UNSET else wire.speed
    return WaypointsCommand(tuple(waypoints), speed)


def decode_trajectory(raw: Raw, volume: FlightVolume = DEFAULT_VOLUME) -> TrajectoryCommand:
    """Decode and validate a named-trajectory payload."""
    wire = _TRAJECTORY(raw, _keys)
    if isinstance(wire, HelixPayload):
        return TrajectoryCommand("helix")
    position = None
    if wire.position is not UNSET:
        position = volume.check(wire.position, "position")
    return TrajectoryCommand("hover", position, _yaw(wire.yaw))


_DECODERS: dict[str, Callable[[Raw, FlightVolume], Command]] = {
    "setpoint": decode_setpoint,
    "waypoints": decode_waypoints,
    "trajectory": decode_trajectory,
}


def decode(kind: str, raw: Raw, volume: FlightVolume = DEFAULT_VOLUME) -> Command:
    """Decode a command of ``kind`` ("setpoint", "waypoints" or "trajectory")."""
    decoder = _DECODERS.get(kind) if isinstance(kind, str) else None
    if decoder is None:
        allowed = ", ".join(COMMAND_KINDS)
        raise SchemaError("kind", f"unknown command kind {kind!r}; allowed: {allowed}")
    return decoder(raw, volume)


# --------------------------------------------------------------------------- encoders


_ENCODER = json.JSONEncoder(separators=(",", ":"), allow_nan=False, ensure_ascii=False)


def _dumps(obj: Any) -> bytes:
    return _ENCODER.encode(obj).encode()


# The state (N vehicles × 50 Hz from one fleet process) is written by msgspec's encoder in
# a seventh of json's time: the same JSON but for how a float's exponent is spelt (1e-6 for
# 1e-06, 3e19 for 3e+19). Its values are sanitised first: no NaN reaches it.
_FAST_ENCODER = msgspec.json.Encoder()


def _finite(value: Any, name: str) -> float:
    out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return out


def _vec_out(value: Sequence[float], name: str) -> list[float]:
    items = list(value)
    if len(items) != 3:
        raise ValueError(f"{name} must have 3 components, got {len(items)}")
    return [_finite(v, f"{name}[{i}]") for i, v in enumerate(items)]


def encode_setpoint(
    position: Sequence[float],
    yaw: float = 0.0,
    velocity: Sequence[float] | None = None,
    acceleration: Sequence[float] | None = None,
) -> bytes:
    """Setpoint payload; ``velocity``/``acceleration`` are omitted when None."""
    obj: dict[str, Any] = {"position": _vec_out(position, "position"), "yaw": _finite(yaw, "yaw")}
    if velocity is not None:
        obj["velocity"] = _vec_out(velocity, "velocity")
    if acceleration is not None:
        obj["acceleration"] = _vec_out(acceleration, "acceleration")
    return _dumps(obj)


def encode_waypoints(
    points: Iterable[tuple[Sequence[float], float] | Waypoint], speed: float = DEFAULT_SPEED
) -> bytes:
    """Waypoints payload from ``(position, yaw)`` pairs or :class:`Waypoint` objects."""
    items = []
    for i, point in enumerate(points):
        position, yaw = (point.position, point.yaw) if isinstance(point, Waypoint) else point
        where = f"waypoints[{i}]"
        items.append(
            {"position": _vec_out(position, f"{where}.position"), "yaw": _finite(yaw, where)}
        )
    return _dumps({"waypoints": items, "speed": _finite(speed, "speed")})


def encode_trajectory(
    type: str, position: Sequence[float] | None = None, yaw: float = 0.0
) -> bytes:
    """Named-trajectory payload; ``hover`` always carries yaw, other types only if non-zero."""
    obj: dict[str, Any] = {"type": str(type)}
    if position is not None:
        obj["position"] = _vec_out(position, "position")
    if type == "hover" or yaw != 0.0:
        obj["yaw"] = _finite(yaw, "yaw")
    return _dumps(obj)


def encode_command(command: Command) -> bytes:
    """Encode any decoded command dataclass back to its wire payload."""
    if isinstance(command, SetpointCommand):
        c = command
        return encode_setpoint(c.position, c.yaw, c.velocity, c.acceleration)
    if isinstance(command, WaypointsCommand):
        return encode_waypoints(command.waypoints, command.speed)
    if isinstance(command, TrajectoryCommand):
        return encode_trajectory(command.type, command.position, command.yaw)
    raise TypeError(f"not a command: {type(command).__name__}")


# --------------------------------------------------------------------------- acks


def ack_ok() -> bytes:
    """Query reply for an accepted command: ``{"ok":true}``."""
    return b'{"ok":true}'


def ack_error(message: str) -> bytes:
    """Query reply for a refused command: ``{"ok":false,"error":message}`` (truncated)."""
    text = str(message)
    if len(text) > MAX_ERROR_CHARS:
        text = text[: MAX_ERROR_CHARS - 1] + "…"
    return _dumps({"ok": False, "error": text})


def decode_ack(raw: Raw) -> tuple[bool, str | None]:
    """Parse a query reply into ``(ok, error)``; raise SchemaError if malformed."""
    ack = _ACK(raw, _keys)
    if ack.ok:
        if ack.error is not UNSET:
            raise SchemaError("error", "not allowed when ok is true")
        return True, None
    if ack.error is UNSET:
        raise SchemaError("error", "missing required field")
    return False, ack.error


# --------------------------------------------------------------------------- state/status


_SIG = {n: " ".join([f"%.{STATE_SIG_DIGITS}g"] * n) for n in (3, 4)}  # one format call a vector


def _vec_state(value: Sequence[float], name: str, n: int = 3) -> list[float | None]:
    """The vector rounded to STATE_SIG_DIGITS significant digits; non-finite -> None."""
    items = tuple(value)
    if len(items) != n:
        raise ValueError(f"{name} must have {n} components, got {len(items)}")
    rounded = map(float, (_SIG[n] % items).split())
    return [x if x - x == 0.0 else None for x in rounded]  # inf - inf, nan - nan: nan


def encode_state(
    t: float,
    position: Sequence[float],
    velocity: Sequence[float],
    attitude: Sequence[float],
    setpoint: Sequence[float],
    error: Sequence[float],
    mode: str,
    motors: Sequence[float] | None = None,
    link: Mapping[str, Any] | None = None,
    nearest: tuple[str, float] | None = None,
    sliding: Mapping[str, Any] | None = None,
) -> bytes:
    """State payload for ``quadctl/<v>/state``.

    ``attitude`` is [roll, pitch, yaw], ``setpoint`` the reference position, ``error`` is
    p^d - p, ``motors`` the 4 rotor speeds (rad/s), ``link`` the health of the plant link
    (states_per_s, loss, reordered, duplicates, age_p50_ms, age_p99_ms, ...), ``nearest``
    the closest other vehicle of a fleet ({"vehicle", "distance_m"}), ``sliding`` the
    sliding-mode internals (s_o, ξ^e, boundary-layer shares, disturbance estimates
    against β, reaching conditions; `CascadedController.sliding`).  Vectors keep
    6 significant digits and
    ``t`` is rounded to microseconds; non-finite values are sent as null so the publisher
    never fails and the payload stays valid JSON.
    """
    tt = float(t)
    obj: dict[str, Any] = {
        "t": round(tt, STATE_TIME_DECIMALS) if math.isfinite(tt) else None,
        "position": _vec_state(position, "position"),
        "velocity": _vec_state(velocity, "velocity"),
        "attitude": _vec_state(attitude, "attitude"),
        "setpoint": _vec_state(setpoint, "setpoint"),
        "error": _vec_state(error, "error"),
        "mode": str(mode),
    }
    if motors is not None:
        obj["motors"] = _vec_state(motors, "motors", 4)
    if link is not None:
        obj["link"] = _sanitize(link)
    if nearest is not None:  # a fleet: the closest other vehicle
        obj["nearest"] = {"vehicle": nearest[0], "distance_m": round(float(nearest[1]), 4)}
    if sliding is not None:
        obj["sliding"] = {
            k: _vec_state(v, k) if isinstance(v, tuple) else _sanitize(v)
            for k, v in sliding.items()
        }
    return _FAST_ENCODER.encode(obj)


def _key_count(value: Any) -> int:
    """How many keys a parsed JSON value holds, at every level (no recursion: any depth)."""
    count, pending = 0, [value]
    while pending:
        item = pending.pop()
        if isinstance(item, dict):
            count += len(item)
            pending.extend(item.values())
        elif isinstance(item, list):
            pending.extend(item)
    return count


def decode_state(raw: Raw) -> dict[str, Any]:
    """Parse a state payload, checking it against StatePayload; extra keys are kept."""
    obj = _OBJECT(raw, _key_count)
    _STATE.convert(obj)
    return obj


def _sanitize(value: Any) -> Any:
    """Make ``value`` JSON-safe: non-finite floats -> null, sequences -> lists, else str."""
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _sanitize(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_sanitize(v) for v in value]
    if hasattr(value, "tolist"):  # numpy scalars and arrays
        return _sanitize(value.tolist())
    return str(value)


def encode_status(event: str, **fields: Any) -> bytes:
    """Status event for ``quadctl/<v>/status``, e.g. ``encode_status("failsafe", reason=...)``.

    Events used: ``accepted`` (kind), ``rejected`` (kind, error), ``trajectory_finished``,
    ``failsafe`` (reason).  Values are made JSON-safe rather than raising.
    """
    if not isinstance(event, str) or not event:
        raise ValueError("event must be a non-empty string")
    return _dumps({"event": event, **_sanitize(fields)})


# --------------------------------------------------------------------------- JSON Schema

SCHEMA_NAMES = ("setpoint", "waypoints", "trajectory", "ack", "state", "status", "plan")
_PAYLOADS: dict[str, Any] = {
    "setpoint": SetpointPayload,
    "waypoints": WaypointsPayload,
    "trajectory": TrajectoryPayload,
    "ack": AckPayload,
    "state": StatePayload,
    "status": StatusPayload,
    "plan": PlanPayload,
}
_BEYOND_SCHEMA = (
    "Also enforced, not expressible in JSON Schema (which judges a parsed document): "
    f"a payload is at most {MAX_PAYLOAD_BYTES} bytes of UTF-8, a key appears at most once "
    "in an object, and NaN/Infinity are not JSON."
)
_ACK_RULE = {  # `error` exactly when `ok` is false: beyond what msgspec's schema says
    "if": {"properties": {"ok": {"const": True}}},
    "then": {"not": {"required": ["error"]}},
    "else": {"required": ["error"]},
}


def _bound_positions(node: Any, volume: FlightVolume) -> None:
    """Put the flight volume's bounds on every `position` of a generated schema."""
    if isinstance(node, list):
        for item in node:
            _bound_positions(item, volume)
        return
    if not isinstance(node, dict):
        return
    position = node.get("properties", {}).get("position")
    if position is not None and "prefixItems" in position:
        x, y, z = position["prefixItems"]
        x.update(minimum=-volume.x_max, maximum=volume.x_max)
        y.update(minimum=-volume.y_max, maximum=volume.y_max)
        z.update(minimum=volume.z_min, maximum=volume.z_max)
        position["description"] = (
            "[x, y, z] m, ENU world frame, inside the controller's flight volume "
            f"(here |x| <= {volume.x_max:g}, |y| <= {volume.y_max:g}, "
            f"{volume.z_min:g} <= z <= {volume.z_max:g}; `quadctl controller --flight-volume`)"
        )
    for item in node.values():
        _bound_positions(item, volume)


def json_schemas(volume: FlightVolume = DEFAULT_VOLUME) -> dict[str, dict[str, Any]]:
    """The JSON Schema (draft 2020-12) of every payload, by name (SCHEMA_NAMES): the
    three commands, the reply to a command query (`ack`), state, status and plan; command
    positions bounded by ``volume``."""
    out = {}
    for name in SCHEMA_NAMES:
        schema = msgspec.json.schema(_PAYLOADS[name])
        _bound_positions(schema, volume)
        if name == "ack":
            schema["$defs"]["AckPayload"].update(_ACK_RULE)
        key = (
            "a query on quadctl/<vehicle>/{setpoint,waypoints,trajectory}"
            if name == "ack"
            else f"quadctl/<vehicle>/{name}"
        )
        out[name] = {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": f"quadctl {name}",
            "description": f"The payload of {key}. {_BEYOND_SCHEMA}",
            **schema,
        }
    return out


def encode_schemas(volume: FlightVolume = DEFAULT_VOLUME) -> bytes:
    """The reply of the queryable quadctl/<v>/schema: {name: JSON Schema, ...}."""
    return _dumps(json_schemas(volume))


# --------------------------------------------------------------------------- key expressions

_VEHICLE_RE = re.compile(r"[A-Za-z0-9_-]+")


@dataclass(frozen=True)
class Keys:
    """Zenoh key expressions ``quadctl/<vehicle>/...``; the vehicle name is validated."""

    vehicle: str
    setpoint: str = _dc_field(init=False)
    waypoints: str = _dc_field(init=False)
    trajectory: str = _dc_field(init=False)
    state: str = _dc_field(init=False)
    status: str = _dc_field(init=False)
    alive: str = _dc_field(init=False)
    plan: str = _dc_field(init=False)
    schema: str = _dc_field(init=False)

    def __post_init__(self) -> None:
        name = self.vehicle
        if not isinstance(name, str) or _VEHICLE_RE.fullmatch(name) is None:
            raise ValueError(f"invalid vehicle name {name!r}: use letters, digits, '_' or '-'")
        for attr in (
            "setpoint",
            "waypoints",
            "trajectory",
            "state",
            "status",
            "alive",
            "plan",
            "schema",
        ):
            object.__setattr__(self, attr, f"quadctl/{name}/{attr}")

    def command(self, kind: str) -> str:
        """Key of a command kind ("setpoint", "waypoints", "trajectory")."""
        if kind not in COMMAND_KINDS:
            raise ValueError(f"unknown command kind {kind!r}")
        return getattr(self, kind)


#: every vehicle's state and plan (a fleet's controllers watch each other)
FLEET_STATES = "quadctl/*/state"
FLEET_PLANS = "quadctl/*/plan"


def vehicle_of(key: str) -> str:
    """The vehicle name in a key quadctl/<vehicle>/..."""
    return key.split("/")[1]


def encode_plan(samples: Sequence[Sequence[float]]) -> bytes:
    """Plan payload for ``quadctl/<v>/plan``: {"samples": [[t, x, y, z], ...]} in the
    plant's simulated time (SPEC §7, the separation monitor), each number to 4 decimals;
    ValueError for a non-finite one. Rounded by numpy and written by msgspec (≈ 60 µs for
    a 20 s plan, against ≈ 370 µs by `round` and json: a fleet's loop publishes it)."""
    rows = np.round(np.asarray(samples, dtype=float).reshape(-1, 4), 4)
    if not np.isfinite(rows).all():
        raise ValueError("a plan's samples must be finite")
    return _FAST_ENCODER.encode({"samples": rows.tolist()})


def decode_plan(raw: Raw) -> list[tuple[float, float, float, float]]:
    """Parse a plan payload into its [t, x, y, z] samples."""
    return _PLAN(raw, _keys).samples


def keys(vehicle: str = DEFAULT_VEHICLE) -> Keys:
    """Key expressions for ``vehicle``; ValueError if the name could inject wildcards."""
    return Keys(vehicle)
