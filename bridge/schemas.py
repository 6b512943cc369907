"""Zenoh wire schemas (SPEC §5): the one place that decodes, validates and encodes payloads.

Pure and stdlib-only (no zenoh import), so the controller, ``quadctl send`` and the tests
share exactly the same contract.  Payloads are compact UTF-8 JSON in SI units, ENU world
frame (metres, radians, seconds).

Validation is strict.  Every refusal is a :class:`SchemaError` whose ``field`` is the path of
the innermost offending JSON element, e.g. ``"speed"``, ``"waypoints[3].position"`` (wrong
length) or ``"waypoints[3].position[2]"`` (a bad or out-of-volume component).  Problems with
the payload as a whole (too large, not UTF-8, not JSON, duplicate key, top level not an
object) use the field ``"<payload>"``.  Rules:

* unknown fields are refused at every level; unknown fields are reported before missing ones;
* numbers are JSON ints or floats, never ``true``/``false``; NaN, ``Infinity`` and numbers that
  overflow a float (``1e400``) are refused;
* optional fields are omitted to take their default; ``null`` is refused;
* positions must lie in the :class:`FlightVolume`; velocity and acceleration feed-forward are
  not positions and are bounded per component by ``MAX_VELOCITY`` / ``MAX_ACCELERATION``;
* yaw must be finite with ``|yaw| <= MAX_YAW`` (4π rad);
* a waypoint list holds 1 to ``MAX_WAYPOINTS`` entries, cruise speed is in (0, ``MAX_SPEED``];
* a raw payload is at most ``MAX_PAYLOAD_BYTES`` bytes, checked before parsing.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from dataclasses import field as _dc_field
from typing import Any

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
    "decode_setpoint",
    "decode_state",
    "decode_trajectory",
    "decode_waypoints",
    "encode_command",
    "encode_setpoint",
    "encode_state",
    "encode_status",
    "encode_trajectory",
    "encode_waypoints",
    "keys",
]

Vec3 = tuple[float, float, float]

PAYLOAD_FIELD = "<payload>"
MAX_PAYLOAD_BYTES = 256 * 1024  # raw payload cap, checked before JSON parsing
MAX_WAYPOINTS = 1000
DEFAULT_SPEED = 1.0  # m/s, waypoint cruise speed when "speed" is omitted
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

_SHORT = 64  # longest user-supplied text echoed into an error message


class SchemaError(ValueError):
    """A payload refused by the schema; ``field`` is the dotted path of the offending field."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message

    def __reduce__(self) -> tuple[type[SchemaError], tuple[str, str]]:
        return (type(self), (self.field, self.message))


# --------------------------------------------------------------------------- helpers


class _NonFinite:
    """Stand-in for a NaN/Infinity literal so the refusal can name the field it sits in."""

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


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{_short(key)}" if prefix else _short(key)


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise SchemaError(PAYLOAD_FIELD, f"duplicate key {_short(key)!r}")
        out[key] = value
    return out


def _reject_constant(literal: str) -> Any:
    raise SchemaError(PAYLOAD_FIELD, f"{literal} is not allowed (numbers must be finite)")


def _load(raw: bytes | bytearray | memoryview | str, *, locate_non_finite: bool = True) -> Any:
    """Size-check, UTF-8-decode and JSON-parse a raw payload."""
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
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SchemaError(PAYLOAD_FIELD, f"payload is not valid UTF-8 (byte {exc.start})") from None
    constant: Callable[[str], Any] = _NonFinite if locate_non_finite else _reject_constant
    try:
        return json.loads(text, parse_constant=constant, object_pairs_hook=_no_duplicates)
    except SchemaError:
        raise
    except json.JSONDecodeError as exc:
        msg = f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
        raise SchemaError(PAYLOAD_FIELD, msg) from None
    except (ValueError, RecursionError) as exc:  # e.g. int digit limit, absurd nesting
        raise SchemaError(PAYLOAD_FIELD, f"not valid JSON: {_short(str(exc))}") from None


def _object(
    value: Any, field: str, allowed: Iterable[str], required: Iterable[str] = ()
) -> dict[str, Any]:
    """Check that ``value`` is an object with only ``allowed`` and all ``required`` keys."""
    if not isinstance(value, dict):
        if not field:
            raise SchemaError(PAYLOAD_FIELD, f"top level must be a JSON object, got {_type(value)}")
        raise SchemaError(field, f"expected an object, got {_type(value)}")
    allowed = frozenset(allowed)
    for key in value:
        if key not in allowed:
            raise SchemaError(_join(field, key), "unknown field")
    for key in required:
        if key not in value:
            raise SchemaError(_join(field, key), "missing required field")
    return value


def _number(value: Any, field: str) -> float:
    """A finite JSON number (int or float, not bool) as a float."""
    if isinstance(value, _NonFinite):
        raise SchemaError(field, f"{value.literal} is not allowed (numbers must be finite)")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SchemaError(field, f"expected a number, got {_type(value)}")
    try:
        out = float(value)
    except OverflowError:
        raise SchemaError(field, "number is too large") from None
    if not math.isfinite(out):
        raise SchemaError(field, "number is too large")
    return out


def _vec3(value: Any, field: str, limit: float | None = None, unit: str = "") -> Vec3:
    """Exactly three finite numbers, optionally each bounded by ``|v_i| <= limit``."""
    if not isinstance(value, list):
        raise SchemaError(field, f"expected an array of 3 numbers, got {_type(value)}")
    if len(value) != 3:
        raise SchemaError(field, f"expected 3 numbers, got {len(value)}")
    out = []
    for i, item in enumerate(value):
        num = _number(item, f"{field}[{i}]")
        if limit is not None and abs(num) > limit:
            raise SchemaError(f"{field}[{i}]", f"{num!r} exceeds the limit of ±{limit:g} {unit}")
        out.append(num)
    return (out[0], out[1], out[2])


def _yaw(value: Any, field: str) -> float:
    yaw = _number(value, field)
    if abs(yaw) > MAX_YAW:
        raise SchemaError(field, f"{yaw!r} rad exceeds the limit |yaw| <= 4π ({MAX_YAW:.6g})")
    return yaw


# --------------------------------------------------------------------------- flight volume


@dataclass(frozen=True)
class FlightVolume:
    """Allowed positions: ``|x| <= x_max``, ``|y| <= y_max``, ``z_min <= z <= z_max`` (m)."""

    x_max: float = 100.0
    y_max: float = 100.0
    z_min: float = 0.0
    z_max: float = 100.0

    def __post_init__(self) -> None:
        for name in ("x_max", "y_max", "z_min", "z_max"):
            value = getattr(self, name)
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            if not ok or not math.isfinite(value):
                raise ValueError(f"FlightVolume.{name} must be a finite number, got {value!r}")
        if self.x_max <= 0 or self.y_max <= 0:
            raise ValueError("FlightVolume.x_max and y_max must be > 0")
        if self.z_min >= self.z_max:
            raise ValueError("FlightVolume.z_min must be < z_max")

    def contains(self, point: Sequence[float]) -> bool:
        """True when ``point`` lies inside the volume (bounds included)."""
        try:
            self.check(point)
        except SchemaError:
            return False
        return True

    def check(self, point: Sequence[float], field: str = "position") -> Vec3:
        """Return ``point`` as a float tuple, or raise SchemaError naming the component."""
        x, y, z = (float(c) for c in point)
        if not abs(x) <= self.x_max:
            raise SchemaError(
                f"{field}[0]", f"x={x!r} outside the flight volume |x| <= {self.x_max!r} m"
            )
        if not abs(y) <= self.y_max:
            raise SchemaError(
                f"{field}[1]", f"y={y!r} outside the flight volume |y| <= {self.y_max!r} m"
            )
        if not z >= self.z_min:
            raise SchemaError(
                f"{field}[2]", f"z={z!r} is below the flight volume z_min={self.z_min!r} m"
            )
        if not z <= self.z_max:
            raise SchemaError(
                f"{field}[2]", f"z={z!r} is above the flight volume z_max={self.z_max!r} m"
            )
        return (x, y, z)


DEFAULT_VOLUME = FlightVolume()


def _position(value: Any, field: str, volume: FlightVolume) -> Vec3:
    return volume.check(_vec3(value, field), field)


# --------------------------------------------------------------------------- commands


@dataclass(frozen=True)
class SetpointCommand:
    """``quadctl/<v>/setpoint``: a position reference with optional feed-forward terms."""

    position: Vec3
    yaw: float = 0.0
    velocity: Vec3 | None = None
    acceleration: Vec3 | None = None


@dataclass(frozen=True)
class Waypoint:
    """One waypoint of a ``quadctl/<v>/waypoints`` command."""

    position: Vec3
    yaw: float = 0.0


@dataclass(frozen=True)
class WaypointsCommand:
    """``quadctl/<v>/waypoints``: 1..MAX_WAYPOINTS waypoints flown at ``speed`` m/s."""

    waypoints: tuple[Waypoint, ...]
    speed: float = DEFAULT_SPEED


@dataclass(frozen=True)
class TrajectoryCommand:
    """``quadctl/<v>/trajectory``: a named trajectory.

    ``helix`` is the paper's path and takes no parameters.  ``hover`` holds ``position``
    with heading ``yaw``; ``position=None`` means hover where the vehicle's reference
    currently is (``yaw`` still defaults to 0.0).
    """

    type: str
    position: Vec3 | None = None
    yaw: float = 0.0


Command = SetpointCommand | WaypointsCommand | TrajectoryCommand

_SETPOINT_FIELDS = ("position", "yaw", "velocity", "acceleration")
_WAYPOINTS_FIELDS = ("waypoints", "speed")
_WAYPOINT_FIELDS = ("position", "yaw")
_TRAJECTORY_FIELDS = {"helix": ("type",), "hover": ("type", "position", "yaw")}

Raw = bytes | bytearray | memoryview | str


def decode_setpoint(raw: Raw, volume: FlightVolume = DEFAULT_VOLUME) -> SetpointCommand:
    """Decode and validate a setpoint payload."""
    obj = _object(_load(raw), "", _SETPOINT_FIELDS, ("position",))
    position = _position(obj["position"], "position", volume)
    yaw = _yaw(obj.get("yaw", 0.0), "yaw")
    velocity = acceleration = None
    if "velocity" in obj:
        velocity = _vec3(obj["velocity"], "velocity", MAX_VELOCITY, "m/s")
    if "acceleration" in obj:
        acceleration = _vec3(obj["acceleration"], "acceleration", MAX_ACCELERATION, "m/s²")
    return SetpointCommand(position, yaw, velocity, acceleration)


def decode_waypoints(raw: Raw, volume: FlightVolume = DEFAULT_VOLUME) -> WaypointsCommand:
    """Decode and validate a waypoints payload."""
    obj = _object(_load(raw), "", _WAYPOINTS_FIELDS, ("waypoints",))
    items = obj["waypoints"]
    if not isinstance(items, list):
        raise SchemaError("waypoints", f"expected an array of waypoints, got {_type(items)}")
    if not items:
        raise SchemaError("waypoints", "expected at least 1 waypoint, got 0")
    if len(items) > MAX_WAYPOINTS:
        raise SchemaError(
            "waypoints", f"{len(items)} waypoints exceed the limit of {MAX_WAYPOINTS}"
        )
    waypoints = []
    for i, item in enumerate(items):
        where = f"waypoints[{i}]"
        wp = _object(item, where, _WAYPOINT_FIELDS, ("position",))
        position = _position(wp["position"], f"{where}.position", volume)
        waypoints.append(Waypoint(position, _yaw(wp.get("yaw", 0.0), f"{where}.yaw")))
    speed = _number(obj.get("speed", DEFAULT_SPEED), "speed")
    if speed <= 0.0:
        raise SchemaError("speed", f"must be > 0 m/s, got {speed!r}")
    if speed > MAX_SPEED:
        raise SchemaError("speed", f"{speed!r} m/s exceeds the limit of {MAX_SPEED:g} m/s")
    return WaypointsCommand(tuple(waypoints), speed)


def decode_trajectory(raw: Raw, volume: FlightVolume = DEFAULT_VOLUME) -> TrajectoryCommand:
    """Decode and validate a named-trajectory payload."""
    allowed = {key for fields in _TRAJECTORY_FIELDS.values() for key in fields}
    obj = _object(_load(raw), "", allowed, ("type",))
    kind = obj["type"]
    if not isinstance(kind, str):
        raise SchemaError("type", f"expected a string, got {_type(kind)}")
    if kind not in _TRAJECTORY_FIELDS:
        names = ", ".join(TRAJECTORY_TYPES)
        raise SchemaError("type", f"unknown trajectory type {_short(kind)!r}; allowed: {names}")
    for key in obj:
        if key not in _TRAJECTORY_FIELDS[kind]:
            raise SchemaError(key, f"unknown field for trajectory type {kind!r}")
    position = None
    if "position" in obj:
        position = _position(obj["position"], "position", volume)
    return TrajectoryCommand(kind, position, _yaw(obj.get("yaw", 0.0), "yaw"))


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


def _dumps(obj: Any) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False, ensure_ascii=False).encode()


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
    obj = _object(_load(raw, locate_non_finite=False), "", ("ok", "error"), ("ok",))
    ok = obj["ok"]
    if not isinstance(ok, bool):
        raise SchemaError("ok", f"expected a bool, got {_type(ok)}")
    if ok:
        if "error" in obj:
            raise SchemaError("error", "not allowed when ok is true")
        return True, None
    if "error" not in obj:
        raise SchemaError("error", "missing required field")
    error = obj["error"]
    if not isinstance(error, str):
        raise SchemaError("error", f"expected a string, got {_type(error)}")
    return False, error


# --------------------------------------------------------------------------- state/status


def _sig(value: float) -> float | None:
    """Round to STATE_SIG_DIGITS significant digits; non-finite becomes None (JSON null)."""
    x = float(value)
    if not math.isfinite(x):
        return None
    return float(f"{x:.{STATE_SIG_DIGITS}g}")


def _vec_state(value: Sequence[float], name: str, n: int = 3) -> list[float | None]:
    items = list(value)
    if len(items) != n:
        raise ValueError(f"{name} must have {n} components, got {len(items)}")
    return [_sig(v) for v in items]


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
    return _dumps(obj)


def _state_vec(value: Any, field: str, n: int) -> None:
    if not isinstance(value, list) or len(value) != n:
        raise SchemaError(field, f"expected an array of {n} numbers")
    for i, item in enumerate(value):
        if item is not None:
            _number(item, f"{field}[{i}]")


def decode_state(raw: Raw) -> dict[str, Any]:
    """Parse a state payload, checking the required keys; extra keys are kept."""
    obj = _load(raw, locate_non_finite=False)
    if not isinstance(obj, dict):
        raise SchemaError(PAYLOAD_FIELD, f"top level must be a JSON object, got {_type(obj)}")
    for key in STATE_KEYS:
        if key not in obj:
            raise SchemaError(key, "missing required field")
    if obj["t"] is not None:
        _number(obj["t"], "t")
    for key in ("position", "velocity", "attitude", "setpoint", "error"):
        _state_vec(obj[key], key, 3)
    if not isinstance(obj["mode"], str):
        raise SchemaError("mode", f"expected a string, got {_type(obj['mode'])}")
    if "motors" in obj:
        _state_vec(obj["motors"], "motors", 4)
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

    def __post_init__(self) -> None:
        name = self.vehicle
        if not isinstance(name, str) or _VEHICLE_RE.fullmatch(name) is None:
            raise ValueError(f"invalid vehicle name {name!r}: use letters, digits, '_' or '-'")
        for attr in ("setpoint", "waypoints", "trajectory", "state", "status", "alive", "plan"):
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
    plant's simulated time (SPEC §7, the separation monitor)."""
    return _dumps({"samples": [[round(float(c), 4) for c in s] for s in samples]})


def decode_plan(raw: Raw) -> list[tuple[float, float, float, float]]:
    obj = _load(raw)
    if not isinstance(obj, dict) or not isinstance(obj.get("samples"), list):
        raise SchemaError("samples", "expected an object with an array of [t, x, y, z]")
    out = []
    for i, item in enumerate(obj["samples"]):
        if not isinstance(item, list) or len(item) != 4:
            raise SchemaError(f"samples[{i}]", "expected [t, x, y, z]")
        out.append(tuple(_number(v, f"samples[{i}][{k}]") for k, v in enumerate(item)))
    return out


def keys(vehicle: str = DEFAULT_VEHICLE) -> Keys:
    """Key expressions for ``vehicle``; ValueError if the name could inject wildcards."""
    return Keys(vehicle)
