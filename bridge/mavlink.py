"""The MAVLink wire mapping of SPEC §4: quadctl values <-> MAVLink 2 frames (common dialect).

This is the one place that knows which field carries what. Frames and units come from
`bridge.frames`; the message layouts, CRC extras and packing from pymavlink's generated
dialect. Everything here is I/O-free; `bridge.link` moves the bytes.

- Plant -> controller: HIL_STATE (#90) or HIL_STATE_QUATERNION (#115), NED/FRD, lat/lon degE7
  and alt mm around the home point, velocities cm/s, body specific force mG, time_usec =
  simulation time.
- Controller -> plant: HIL_ACTUATOR_CONTROLS (#93), controls[0..3] = ωᵢ/ω_max of motors 1..4
  (SPEC §1), the rest 0; MAV_MODE_FLAG_SAFETY_ARMED in mode when armed, flags bit 0 in
  lockstep; time_usec echoes the state it answers. Disarmed means every motor at 0.
- Controller -> GCS: HEARTBEAT (MAV_TYPE_QUADROTOR), ATTITUDE, LOCAL_POSITION_NED,
  GLOBAL_POSITION_INT.

The three messages of the control loop take a fast path: frames are packed and checked
with `struct` and fastcrc from the layout pymavlink generated (`WireLayout`), and decoded
messages are plain tuples of wire values (field order of the MAVLink definition, arrays
flattened), about 5x faster than building pymavlink objects. Everything else, and any
frame the fast path does not accept whole, goes through pymavlink's own parser. Tests hold
both paths to byte-identical frames and equal values. No numpy here: these functions run
twice per control step.
"""

from __future__ import annotations

import math
import struct

from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import common as mavlink2

from bridge.frames import (
    G0,
    LocalTangentPlane,
    accel_to_mG,
    deg_to_degE7,
    euler_enu_to_ned,
    euler_ned_to_enu,
    euler_to_quaternion,
    m_to_mm,
    mps_to_cmps,
    quaternion_enu_to_ned,
    quaternion_ned_to_enu,
    quaternion_to_euler,
    rad_to_cdeg,
    speed_to_cmps,
)
from quadctl.state import Vec3, VehicleState

MOTORS = 4
N_CONTROLS = 16
ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
HIL_ENABLED = mavlink2.MAV_MODE_FLAG_HIL_ENABLED
LOCKSTEP = mavlink2.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
STATE_MESSAGES = {"euler": "HIL_STATE", "quaternion": "HIL_STATE_QUATERNION"}
# Classes of pymavlink messages, for dispatch by type (BAD_DATA's `id` is 0, as HEARTBEAT's).
HEARTBEAT = mavlink2.MAVLink_heartbeat_message
TIMESYNC = mavlink2.MAVLink_timesync_message
_BAD_DATA = mavlink2.MAVLink_bad_data
_UNKNOWN = mavlink2.MAVLink_unknown

_INV_1E7 = 1e-7
_CM = 0.01
_MG = G0 / 1000.0
_US = 1e-6
_ZERO_CONTROLS = (0.0,) * N_CONTROLS
_V2_MAGIC = mavlink2.PROTOCOL_MARKER_V2
_V2_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, id
_V2_OVERHEAD = 12  # header 10 + CRC 2
_SIGNED = mavlink2.MAVLINK_IFLAG_SIGNED
_SIGNATURE_BYTES = 13  # after the CRC of a signed frame


def sim_time_usec(t: float) -> int:
    """Simulation time (s) -> time_usec, rounded to the microsecond."""
    return round(t * 1e6)


def new_mavlink(system: int, component: int) -> mavlink2.MAVLink:
    """A pymavlink MAVLink 2 encoder/decoder (no file: frames are returned, not written)."""
    mav = mavlink2.MAVLink(None, srcSystem=system, srcComponent=component)
    mav.robust_parsing = True  # bad bytes come back as BAD_DATA instead of raising
    return mav


def pack_frame(mav: mavlink2.MAVLink, msg) -> bytes:
    """`msg` as a frame from `mav` (its sequence number advanced)."""
    frame = msg.pack(mav)
    mav.seq = (mav.seq + 1) & 0xFF
    return frame


# --- the fast path -------------------------------------------------------------------------


class WireLayout:
    """One message's MAVLink 2 frame layout, read from pymavlink's generated class: id, CRC
    extra and the struct of its payload in wire order."""

    def __init__(self, cls):
        self.cls = cls
        self.id = cls.id
        self.struct = cls.unpacker
        self.size = cls.unpacker.size
        self._crc_extra = bytes((cls.crc_extra,))
        self._id_lo, self._id_hi = cls.id & 0xFFFF, cls.id >> 16

    def pack(self, mav: mavlink2.MAVLink, values) -> bytes:
        """A frame of wire-order `values` with `mav`'s ids and sequence number, as pymavlink's
        `pack` would build it (trailing zero bytes of the payload truncated)."""
        payload = self.struct.pack(*values).rstrip(b"\0") or b"\0"
        header = _V2_HEADER.pack(
            _V2_MAGIC,
            len(payload),
            0,
            0,
            mav.seq,
            mav.srcSystem,
            mav.srcComponent,
            self._id_lo,
            self._id_hi,
        )
        mav.seq = (mav.seq + 1) & 0xFF
        body = header + payload
        crc = mcrf4xx(body[1:] + self._crc_extra)
        return body + crc.to_bytes(2, "little")

    def unpack(self, frame: bytes) -> tuple | None:
        """Wire values of `frame` if it is exactly one CRC-valid MAVLink 2 frame of this
        message (signed or not: the link has verified a signature already); None otherwise
        (the caller falls back to pymavlink)."""
        plen, flags = frame[1], frame[2]
        n = plen + _V2_OVERHEAD
        if flags:
            if flags != _SIGNED or len(frame) != n + _SIGNATURE_BYTES:
                return None
        elif len(frame) != n:
            return None
        if plen > self.size:
            return None
        if mcrf4xx(frame[1 : n - 2] + self._crc_extra) != frame[n - 2] | frame[n - 1] << 8:
            return None
        payload = frame[10 : n - 2]
        if plen < self.size:
            payload += bytes(self.size - plen)
        return self.struct.unpack(payload)

    def values_of(self, msg) -> tuple:
        """Wire values of a pymavlink message object (arrays flattened)."""
        out: list = []
        for name, n in zip(self.cls.ordered_fieldnames, self.cls.array_lengths, strict=True):
            value = getattr(msg, name)
            if n:
                out.extend(value)
            else:
                out.append(value)
        return tuple(out)


HIL_STATE = WireLayout(mavlink2.MAVLink_hil_state_message)
HIL_STATE_QUATERNION = WireLayout(mavlink2.MAVLink_hil_state_quaternion_message)
HIL_ACTUATOR_CONTROLS = WireLayout(mavlink2.MAVLink_hil_actuator_controls_message)
FAST_LAYOUTS = {m.id: m for m in (HIL_STATE, HIL_STATE_QUATERNION, HIL_ACTUATOR_CONTROLS)}
_BY_CLASS = {m.cls: m for m in FAST_LAYOUTS.values()}


# --- plant -> controller ------------------------------------------------------------------


def _specific_force_mG(f_flu: Vec3) -> tuple[int, int, int]:
    return accel_to_mG(f_flu[0]), accel_to_mG(-f_flu[1]), accel_to_mG(-f_flu[2])


def _position_fields(ltp: LocalTangentPlane, p: Vec3) -> tuple[int, int, int]:
    lat, lon, alt = ltp.to_geodetic(p[0], p[1], p[2])
    return deg_to_degE7(lat), deg_to_degE7(lon), m_to_mm(alt)


def encode_hil_state(
    mav: mavlink2.MAVLink, ltp: LocalTangentPlane, s: VehicleState, f_flu: Vec3
) -> bytes:
    """HIL_STATE (#90) frame of state `s` with body specific force `f_flu` (m/s², FLU)."""
    roll, pitch, yaw = euler_enu_to_ned(s.attitude)
    p, q, r = s.rates
    v = s.velocity
    return HIL_STATE.pack(
        mav,
        (
            sim_time_usec(s.t),
            roll,
            pitch,
            yaw,
            p,
            -q,
            -r,
            *_position_fields(ltp, s.position),
            mps_to_cmps(v[1]),
            mps_to_cmps(v[0]),
            mps_to_cmps(-v[2]),
            *_specific_force_mG(f_flu),
        ),
    )


def encode_hil_state_quaternion(
    mav: mavlink2.MAVLink, ltp: LocalTangentPlane, s: VehicleState, f_flu: Vec3
) -> bytes:
    """HIL_STATE_QUATERNION (#115) frame of `s`; airspeeds are |v| (no wind model)."""
    q_ned = quaternion_enu_to_ned(euler_to_quaternion(s.attitude))
    if q_ned[0] < 0.0:  # the w >= 0 hemisphere, as PX4 sends it
        q_ned = (-q_ned[0], -q_ned[1], -q_ned[2], -q_ned[3])
    p, q, r = s.rates
    v = s.velocity
    speed = speed_to_cmps(math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]))
    return HIL_STATE_QUATERNION.pack(
        mav,
        (
            sim_time_usec(s.t),
            *q_ned,
            p,
            -q,
            -r,
            *_position_fields(ltp, s.position),
            mps_to_cmps(v[1]),
            mps_to_cmps(v[0]),
            mps_to_cmps(-v[2]),
            speed,
            speed,
            *_specific_force_mG(f_flu),
        ),
    )


def state_from_hil_state(v: tuple, ltp: LocalTangentPlane) -> VehicleState:
    """HIL_STATE wire values -> VehicleState (ENU/FLU, SI)."""
    return VehicleState(
        v[0] * _US,
        ltp.to_enu(v[7] * _INV_1E7, v[8] * _INV_1E7, v[9] * 1e-3),
        (v[11] * _CM, v[10] * _CM, -v[12] * _CM),
        euler_ned_to_enu((v[1], v[2], v[3])),
        (v[4], -v[5], -v[6]),
    )


def state_from_hil_state_quaternion(v: tuple, ltp: LocalTangentPlane) -> VehicleState:
    """HIL_STATE_QUATERNION wire values -> VehicleState (ENU/FLU, SI)."""
    return VehicleState(
        v[0] * _US,
        ltp.to_enu(v[8] * _INV_1E7, v[9] * _INV_1E7, v[10] * 1e-3),
        (v[12] * _CM, v[11] * _CM, -v[13] * _CM),
        quaternion_to_euler(quaternion_ned_to_enu((v[1], v[2], v[3], v[4]))),
        (v[5], -v[6], -v[7]),
    )


def specific_force_from(v: tuple) -> Vec3:
    """Body specific force (m/s², FLU) of HIL_STATE or HIL_STATE_QUATERNION wire values."""
    return (v[-3] * _MG, -v[-2] * _MG, -v[-1] * _MG)


def state_values_finite(v: tuple) -> bool:
    """False if a float field (attitude, rates) of a state message is NaN or infinite."""
    x = v[1] + v[2] + v[3] + v[4] + v[5] + v[6] + v[7]  # v[7]: lat (an int) in HIL_STATE
    return x - x == 0.0  # inf - inf and NaN - NaN are NaN


# --- controller -> plant ------------------------------------------------------------------


_UNUSED_CONTROLS = (0.0,) * (N_CONTROLS - MOTORS)


def controls_from_omega(omega, omega_max: float) -> tuple[float, ...]:
    """Motor speeds (rad/s, motors 1..4) -> the 16 controls, ωᵢ/ω_max clamped to [0, 1]."""
    inv = 1.0 / omega_max
    w0, w1, w2, w3 = omega
    return (
        _unit(w0 * inv),
        _unit(w1 * inv),
        _unit(w2 * inv),
        _unit(w3 * inv),
        *_UNUSED_CONTROLS,
    )


def _unit(c: float) -> float:
    return 1.0 if c > 1.0 else c if c > 0.0 else 0.0  # NaN -> 0


def encode_actuator_controls(
    mav: mavlink2.MAVLink,
    time_usec: int,
    omega,
    omega_max: float,
    armed: bool,
    lockstep: bool,
) -> bytes:
    """HIL_ACTUATOR_CONTROLS (#93) answering the state stamped `time_usec`."""
    if armed:
        controls, mode = controls_from_omega(omega, omega_max), HIL_ENABLED | ARMED
    else:
        controls, mode = _ZERO_CONTROLS, HIL_ENABLED
    return HIL_ACTUATOR_CONTROLS.pack(
        mav, (time_usec, LOCKSTEP if lockstep else 0, *controls, mode)
    )


def actuator_command(v: tuple, omega_max: float) -> tuple[tuple[float, float, float, float], bool]:
    """HIL_ACTUATOR_CONTROLS wire values -> (motor speeds rad/s, armed). Disarmed is all
    motors 0; controls outside [0, 1] or NaN are clamped into it."""
    if not v[18] & ARMED:
        return (0.0, 0.0, 0.0, 0.0), False
    return (
        omega_max * _unit(v[2]),
        omega_max * _unit(v[3]),
        omega_max * _unit(v[4]),
        omega_max * _unit(v[5]),
    ), True


# --- both sides, and the GCS ---------------------------------------------------------------


def encode_heartbeat(
    mav: mavlink2.MAVLink, mav_type: int, base_mode: int, system_status: int
) -> bytes:
    """HEARTBEAT, autopilot type generic (the 1 Hz liveness message of SPEC §4)."""
    msg = mavlink2.MAVLink_heartbeat_message(
        mav_type, mavlink2.MAV_AUTOPILOT_GENERIC, base_mode, 0, system_status, 3
    )
    return pack_frame(mav, msg)


def encode_telemetry(
    mav: mavlink2.MAVLink, ltp: LocalTangentPlane, s: VehicleState
) -> tuple[bytes, bytes, bytes]:
    """ATTITUDE, LOCAL_POSITION_NED and GLOBAL_POSITION_INT frames of `s` for a GCS.
    time_boot_ms is simulation time; relative_alt is the height above home."""
    ms = int(s.t * 1000.0) & 0xFFFFFFFF
    roll, pitch, yaw = euler_enu_to_ned(s.attitude)
    p, q, r = s.rates
    x, y, z = s.position
    vx, vy, vz = s.velocity
    lat, lon, alt = ltp.to_geodetic(x, y, z)
    return (
        pack_frame(mav, mavlink2.MAVLink_attitude_message(ms, roll, pitch, yaw, p, -q, -r)),
        pack_frame(mav, mavlink2.MAVLink_local_position_ned_message(ms, y, x, -z, vy, vx, -vz)),
        pack_frame(
            mav,
            mavlink2.MAVLink_global_position_int_message(
                ms,
                deg_to_degE7(lat),
                deg_to_degE7(lon),
                m_to_mm(alt),
                m_to_mm(alt - ltp.home.alt_m),
                mps_to_cmps(vy),
                mps_to_cmps(vx),
                mps_to_cmps(-vz),
                rad_to_cdeg(yaw),
            ),
        ),
    )


def encode_timesync(mav: mavlink2.MAVLink, tc1: int, ts1: int) -> bytes:
    """TIMESYNC (#111): a request (tc1 = 0, ts1 = the sender's clock, ns) or its answer
    (tc1 = the answering side's clock, ns, never 0; ts1 echoed)."""
    return pack_frame(mav, mavlink2.MAVLink_timesync_message(tc1, ts1))


#: What SYS_STATUS says the vehicle has (present, enabled and healthy): the plant's truth
#: stands in for gyro, accelerometer, magnetometer and GPS.
SENSORS = (
    mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink2.MAV_SYS_STATUS_SENSOR_GPS
)


def encode_link_status(
    mav: mavlink2.MAVLink,
    s: VehicleState,
    loss: float,
    lost: int,
    age_p99_ms: float,
    armable: bool = True,
) -> tuple[bytes, bytes, bytes]:
    """The plant link's health for a GCS: SYS_STATUS (the sensors, the pre-arm check
    passed when `armable`, drop_rate_comm in c%, errors_comm the states lost; battery
    unknown) and NAMED_VALUE_FLOAT link_loss (fraction) and link_age (p99 age of a state on
    arrival, ms)."""
    ms = int(s.t * 1000.0) & 0xFFFFFFFF
    drop = max(0, min(10_000, round(loss * 10_000)))
    health = SENSORS | (mavlink2.MAV_SYS_STATUS_PREARM_CHECK if armable else 0)
    status = mavlink2.MAVLink_sys_status_message(
        SENSORS, SENSORS, health, 0, 0xFFFF, -1, -1, drop, min(lost, 0xFFFF), 0, 0, 0, 0
    )
    return (
        pack_frame(mav, status),
        pack_frame(mav, mavlink2.MAVLink_named_value_float_message(ms, b"link_loss", loss)),
        pack_frame(mav, mavlink2.MAVLink_named_value_float_message(ms, b"link_age", age_p99_ms)),
    )


# --- receiving ---------------------------------------------------------------------------


class Decoder:
    """Datagrams (or stream chunks) in, messages out, refused input counted (SPEC §4 faults).

    `feed` returns (kind, value, frame) triples. For the control-loop messages `kind` is
    their `WireLayout` and `value` the tuple of wire values; for any other message `kind`
    is its pymavlink class and `value` the pymavlink object. `frame` is the message's bytes.

    A datagram that is exactly one valid control-loop frame is unpacked directly. Anything
    else goes to pymavlink's parser in robust mode: bytes that are not a frame and frames
    whose CRC fails come back as BAD_DATA and are counted, never raised. On a datagram link
    every datagram is parsed on its own (`datagram=True`): a truncated frame at the end of
    one is garbage and dropped, so it cannot swallow the next datagram.
    """

    def __init__(self, mav: mavlink2.MAVLink, datagram: bool = True):
        self.mav, self.datagram = mav, datagram
        self.garbage = 0  # datagrams (stream reads) holding bytes that are not frames
        self.bad_crc = 0  # complete frames whose checksum is wrong
        self.unknown = 0  # frames of messages outside the common dialect

    def feed(self, data: bytes) -> list[tuple]:
        """The messages in `data` (maybe none); refused input is counted."""
        if len(data) > _V2_OVERHEAD and data[0] == _V2_MAGIC and self.datagram:
            layout = FAST_LAYOUTS.get(data[7] | data[8] << 8 | data[9] << 16)
            if layout is not None:
                values = layout.unpack(data)
                if values is not None:
                    return [(layout, values, data)]
        return self._parse(data)

    def _parse(self, data: bytes) -> list[tuple]:
        mav = self.mav
        out = []
        junk = False
        try:
            m = mav.parse_char(data)
            while m is not None:
                cls = type(m)
                if cls is _BAD_DATA:
                    if m.reason.startswith("invalid MAVLink CRC"):
                        self.bad_crc += 1
                    else:
                        junk = True
                elif cls is _UNKNOWN:
                    self.unknown += 1
                else:
                    layout = _BY_CLASS.get(cls)
                    frame = bytes(m.get_msgbuf())
                    if layout is not None:
                        out.append((layout, layout.values_of(m), frame))
                    else:
                        out.append((cls, m, frame))
                m = mav.parse_char(b"")
        except Exception:  # the parser of a third-party library must not stop a daemon
            junk = True
            self._clear()
        if self.datagram and mav.buf_len():
            junk = True
            self._clear()
        if junk:
            self.garbage += 1
        return out

    def _clear(self) -> None:
        mav = self.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2

    def counters(self) -> dict[str, int]:
        return {"garbage": self.garbage, "bad_crc": self.bad_crc, "unknown": self.unknown}
