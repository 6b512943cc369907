"""What a decoded command is, in the flight's own terms: setpoints, waypoints and named
trajectories, the flight volume they must keep to, and the refusal (`SchemaError`, naming
the field). The wire (`bridge.schemas`: zenoh JSON, `bridge`'s GCS decoding) builds these;
the flight core (`quadctl.flight`) takes them. No JSON here."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

from msgspec import Struct

from quadctl.state import Vec3

DEFAULT_SPEED = 1.0  # m/s, waypoint cruise speed when "speed" is omitted


class SchemaError(ValueError):
    """A payload refused by the schema; ``field`` is the dotted path of the offending field."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message

    def __reduce__(self) -> tuple[type[SchemaError], tuple[str, str]]:
        return (type(self), (self.field, self.message))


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


# --------------------------------------------------------------------------- commands
# What a decoded command is (frozen; msgspec Structs only because they are cheap to build).


class SetpointCommand(Struct, frozen=True):
    """``quadctl/<v>/setpoint``: a position reference with optional feed-forward terms."""

    position: Vec3
    yaw: float = 0.0
    velocity: Vec3 | None = None
    acceleration: Vec3 | None = None


class Waypoint(Struct, frozen=True):
    """One waypoint of a ``quadctl/<v>/waypoints`` command."""

    position: Vec3
    yaw: float = 0.0


class WaypointsCommand(Struct, frozen=True):
    """``quadctl/<v>/waypoints``: 1..MAX_WAYPOINTS waypoints flown at ``speed`` m/s."""

    waypoints: tuple[Waypoint, ...]
    speed: float = DEFAULT_SPEED


class TrajectoryCommand(Struct, frozen=True):
    """``quadctl/<v>/trajectory``: a named trajectory.

    ``helix`` is the paper's path and takes no parameters.  ``hover`` holds ``position``
    with heading ``yaw``; ``position=None`` means hover where the vehicle's reference
    currently is (``yaw`` still defaults to 0.0).
    """

    type: str
    position: Vec3 | None = None
    yaw: float = 0.0


Command = SetpointCommand | WaypointsCommand | TrajectoryCommand


class Event(StrEnum):
    """The kinds of status event a vehicle publishes (`quadctl/<v>/status`, its "event")."""

    ACCEPTED = "accepted"  # a command switched in
    REJECTED = "rejected"  # a command refused
    WAYPOINT_REACHED = "waypoint_reached"
    MISSION_ITEM_REACHED = "mission_item_reached"
    TRAJECTORY_FINISHED = "trajectory_finished"
    FAILSAFE = "failsafe"  # no state from the plant: not commanding
    SEPARATION = "separation"  # another vehicle closer than the threshold
    LINK_DEGRADED = "link_degraded"
    LINK_RECOVERED = "link_recovered"


class Notice(StrEnum):
    """What a notice of the flight is about (said on stderr, to the GCS and as status)."""

    PARAMS = "params"  # a parameter set but not applied
    PLAN = "plan"  # a plan refused
    FLIGHT = "flight"  # the commander's: landed, disarmed, ...
