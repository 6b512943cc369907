"""Offboard setpoints (SPEC §7): SET_POSITION_TARGET_LOCAL_NED and
SET_POSITION_TARGET_GLOBAL_INT → the setpoint command zenoh also sends.

The type_mask says which fields count (bit set: ignore): position (1, 2, 4), velocity (8,
16, 32), acceleration (64, 128, 256), yaw (1024), yaw rate (2048). A position with the
velocity and acceleration as feed-forward is flown as a zenoh setpoint is; a velocity
without a position is a setpoint `VELOCITY_LEAD_S` ahead of where the reference is, moving
at that velocity (streamed at ≥ 2 Hz it is a velocity command). A yaw rate alone keeps
the yaw (not flown). Frames: LOCAL_NED (and LOCAL_OFFSET_NED, relative to where the
reference is) and GLOBAL_INT / GLOBAL_RELATIVE_ALT_INT.
"""

from __future__ import annotations

import math

from bridge import mavlink as wire
from bridge.frames import Home, geodetic_to_enu
from quadctl.commands import FlightVolume, SchemaError, SetpointCommand

m2 = wire.mavlink2
VELOCITY_LEAD_S = 0.2
_POSITION, _VELOCITY, _ACCEL, _YAW = 0b111, 0b111 << 3, 0b111 << 6, 1 << 10


def setpoint(
    msg, reference, yaw_now: float, home: Home, home_enu, volume: FlightVolume
) -> SetpointCommand:
    """The setpoint of one SET_POSITION_TARGET_* message (ENU, SPEC §1); `reference` is
    the reference position now, `yaw_now` its yaw. SchemaError if it cannot be flown."""
    mask = msg.type_mask
    frame = msg.coordinate_frame
    velocity = None
    if not mask & _VELOCITY:
        velocity = (msg.vy, msg.vx, -msg.vz)
    acceleration = None if mask & _ACCEL else (msg.afy, msg.afx, -msg.afz)
    if mask & _POSITION == _POSITION:
        if velocity is None:
            raise SchemaError("type_mask", "neither a position nor a velocity to fly")
        lead = VELOCITY_LEAD_S
        position = tuple(reference[i] + velocity[i] * lead for i in range(3))
    elif msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
        if frame == m2.MAV_FRAME_GLOBAL_INT:
            alt = msg.alt
        elif frame == m2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT:
            alt = msg.alt + home.alt_m + home_enu[2]
        else:
            raise SchemaError("coordinate_frame", f"frame {frame} is not supported")
        position = geodetic_to_enu(msg.lat_int * 1e-7, msg.lon_int * 1e-7, alt, home)
    elif frame == m2.MAV_FRAME_LOCAL_NED:
        position = (msg.y, msg.x, -msg.z)
    elif frame == m2.MAV_FRAME_LOCAL_OFFSET_NED:
        position = (reference[0] + msg.y, reference[1] + msg.x, reference[2] - msg.z)
    else:
        raise SchemaError("coordinate_frame", f"frame {frame} is not supported")
    yaw = yaw_now if mask & _YAW or not math.isfinite(msg.yaw) else math.pi / 2 - msg.yaw
    vectors = (("position", position), ("velocity", velocity), ("acceleration", acceleration))
    for name, vec in vectors:
        if vec is not None and not all(math.isfinite(v) for v in vec):
            raise SchemaError(name, "not a finite number")
    volume.check(position)
    return SetpointCommand(tuple(position), yaw, velocity, acceleration)
