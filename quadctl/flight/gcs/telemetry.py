"""What a ground station is told: the vehicle's identity, modes and state as MAVLink
messages (SPEC §7). Pure encoders: values in, frames out (`bridge.mavlink` packs them).

- HEARTBEAT: MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_GENERIC, base_mode with
  MAV_MODE_FLAG_CUSTOM_MODE_ENABLED (and SAFETY_ARMED when armed), custom_mode in PX4's
  encoding (main << 16 | sub << 24), as MAVSDK and QGroundControl decode it.
- EXTENDED_SYS_STATE: the landed state (MAVSDK takes `in_air` only from it).
- HOME_POSITION, GPS_RAW_INT (a perfect 3-D fix: the plant's truth), MISSION_CURRENT,
  MISSION_ITEM_REACHED, STATUSTEXT, AUTOPILOT_VERSION (its capabilities: the INT mission
  and command protocols, offboard setpoints, MAVLink 2), COMMAND_ACK, PARAM_VALUE.
"""

from __future__ import annotations

import math

from bridge import mavlink as wire
from bridge.frames import LocalTangentPlane, deg_to_degE7, m_to_mm, mps_to_cmps, rad_to_cdeg
from quadctl.state import VehicleState

m2 = wire.mavlink2
LANDED_STATES = {
    "on_ground": m2.MAV_LANDED_STATE_ON_GROUND,
    "in_air": m2.MAV_LANDED_STATE_IN_AIR,
    "takeoff": m2.MAV_LANDED_STATE_TAKEOFF,
    "landing": m2.MAV_LANDED_STATE_LANDING,
}
CAPABILITIES = (
    m2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | m2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | m2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | m2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    | m2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | m2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | m2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
SEVERITY = {"info": m2.MAV_SEVERITY_INFO, "warning": m2.MAV_SEVERITY_WARNING}
STATUSTEXT_LEN = 50


def heartbeat(mav, custom_mode: int, armed: bool, status: int) -> bytes:
    base = m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        base |= wire.ARMED
    msg = m2.MAVLink_heartbeat_message(
        m2.MAV_TYPE_QUADROTOR, m2.MAV_AUTOPILOT_GENERIC, base, custom_mode, status, 3
    )
    return wire.pack_frame(mav, msg)


def extended_sys_state(mav, landed: str) -> bytes:
    return wire.pack_frame(
        mav,
        m2.MAVLink_extended_sys_state_message(m2.MAV_VTOL_STATE_UNDEFINED, LANDED_STATES[landed]),
    )


def home_position(mav, ltp: LocalTangentPlane, home) -> bytes:
    """HOME_POSITION of the ENU point `home` (world frame of SPEC §1)."""
    lat, lon, alt = ltp.to_geodetic(*home)
    return wire.pack_frame(
        mav,
        m2.MAVLink_home_position_message(
            deg_to_degE7(lat),
            deg_to_degE7(lon),
            m_to_mm(alt),
            home[1],
            home[0],
            -home[2],
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
        ),
    )


def gps_raw_int(mav, ltp: LocalTangentPlane, s: VehicleState) -> bytes:
    lat, lon, alt = ltp.to_geodetic(*s.position)
    vx, vy = s.velocity[0], s.velocity[1]
    speed = math.hypot(vx, vy)
    cog = rad_to_cdeg(math.atan2(vx, vy)) if speed > 0.1 else 0xFFFF
    return wire.pack_frame(
        mav,
        m2.MAVLink_gps_raw_int_message(
            int(s.t * 1e6),
            m2.GPS_FIX_TYPE_3D_FIX,
            deg_to_degE7(lat),
            deg_to_degE7(lon),
            m_to_mm(alt),
            50,
            80,
            mps_to_cmps(speed),
            cog,
            16,
        ),
    )


def mission_current(mav, seq: int, total: int) -> bytes:
    return wire.pack_frame(mav, m2.MAVLink_mission_current_message(seq, total, 0, 0))


def mission_item_reached(mav, seq: int) -> bytes:
    return wire.pack_frame(mav, m2.MAVLink_mission_item_reached_message(seq))


def statustext(mav, text: str, severity: str = "info") -> list[bytes]:
    """STATUSTEXT, in chunks of 50 characters when longer (id ties them together)."""
    data = text.encode("ascii", "replace")
    chunks = [data[i : i + STATUSTEXT_LEN] for i in range(0, len(data), STATUSTEXT_LEN)] or [b""]
    ident = (hash(text) & 0x7FFF) + 1 if len(chunks) > 1 else 0
    return [
        wire.pack_frame(mav, m2.MAVLink_statustext_message(SEVERITY[severity], chunk, ident, k))
        for k, chunk in enumerate(chunks)
    ]


def autopilot_version(mav, system: int) -> bytes:
    return wire.pack_frame(
        mav,
        m2.MAVLink_autopilot_version_message(
            CAPABILITIES, 0x01000000, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, system
        ),
    )


def command_ack(mav, command: int, result: int, target: tuple[int, int]) -> bytes:
    return wire.pack_frame(mav, m2.MAVLink_command_ack_message(command, result, 0, 0, *target))
