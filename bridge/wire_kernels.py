"""The plant's state frames compiled (SPEC §4): HIL_STATE (#90) and HIL_STATE_QUATERNION
(#115) written whole by numba kernels (nopython, cached) into a preallocated buffer,
byte-identical to `bridge.mavlink`'s encoders, which stay the reference and the fallback.

Every conversion is `bridge.frames`' own function, compiled: the frame changes of the
attitude, the local tangent plane's polynomial and the integer fields (rounded half away
from zero, saturated to the field's range). The plain functions they call are made
callable from nopython code first (`register_jitable`). The frame is MAVLink 2 as
pymavlink packs it: the payload in wire order, its trailing zero bytes cut (one kept), the
X.25 (MCRF4XX) CRC over header and payload and the message's CRC extra.

A kernel takes a state only whole: the position inside the plane's radius and every float
field finite in float32. For any other it returns 0 and the caller encodes in Python
(`StateEncoder` does both):

    write_hil_state(frame, x, time_usec, fx, fy, fz, seq, system, component, L) -> n
    write_hil_state_quaternion(frame, x, time_usec, fx, fy, fz, seq, system, component, L) -> n
        frame: uint8[FRAME_BYTES], written; x: X = [φ, θ, ψ, p, q, r, x, y, z, vx, vy, vz]
        (ENU/FLU, SI, float64[12]); (fx, fy, fz): the specific force, body FLU, m/s²;
        L: `LocalTangentPlane.packed`; n: the frame's length in bytes, 0 if not taken
    ltp_to_geodetic(L, e, n, u) -> (inside, lat_deg, lon_deg, alt_m)
    ltp_to_enu(L, lat_deg, lon_deg, alt_m) -> (inside, e, n, u)
        `LocalTangentPlane.to_geodetic` / `to_enu`; outside the radius `inside` is False

The controller's side reads HIL_STATE the same way: one kernel call for a datagram that
is a single valid frame, the values `bridge.mavlink`'s decoder and `state_from_hil_state`
give (tested equal); anything else it leaves to them:

    read_hil_state(frame, L, out) -> taken
        frame: the datagram (bytes); out: float64[READ_SIZE], written (R_* layout);
        `read_values(out.tolist())` gives (time_usec, VehicleState, specific force)

The commands, both ways: the controller writes HIL_ACTUATOR_CONTROLS (#93) as
`bridge.mavlink.encode_actuator_controls` does (byte-identical), the plant reads a datagram
that is one valid such frame as `Decoder.feed` and `actuator_command` read it:

    write_actuator_controls(frame, time_usec, flags, w0, w1, w2, w3, omega_max, armed,
                            seq, system, component) -> n
    read_actuator_controls(frame, omega_max, out) -> taken
        out: float64[COMMAND_SIZE], written (C_* layout); `command_values(out.tolist())`
        gives (time_usec, lockstep flag, motor speeds rad/s, armed)

numba's cache does not see edits in other modules: after changing bridge.frames,
quadctl.state or `bridge.mavlink._unit`, touch this file (the byte-identity tests catch a
stale cache).
"""

from __future__ import annotations

import math

import numpy as np
from numba import boolean, float64, int64, njit, types, uint8
from numba.extending import register_jitable

import quadctl.state_kernels  # noqa: F401 — gives nopython code math.fmod, for wrap_pi
from bridge import frames
from bridge import mavlink as wire
from bridge.frames import LTP_GEO_SPAN, LTP_HOME, LTP_RADIUS, LTP_TO_ENU, LTP_TO_GEO
from quadctl import state
from quadctl.state import VehicleState

for _plain in (frames._round_half_away, frames.quaternion_multiply, state.wrap_pi):
    register_jitable(_plain)
unit = njit(cache=True)(wire._unit)

quadratic = njit(cache=True)(frames.quadratic)
deg_to_degE7 = njit(cache=True)(frames.deg_to_degE7)
m_to_mm = njit(cache=True)(frames.m_to_mm)
mps_to_cmps = njit(cache=True)(frames.mps_to_cmps)
speed_to_cmps = njit(cache=True)(frames.speed_to_cmps)
accel_to_mG = njit(cache=True)(frames.accel_to_mG)
euler_enu_to_ned = njit(cache=True)(frames.euler_enu_to_ned)
euler_ned_to_enu = njit(cache=True)(frames.euler_ned_to_enu)
euler_to_quaternion = njit(cache=True)(frames.euler_to_quaternion)
quaternion_enu_to_ned = njit(cache=True)(frames.quaternion_enu_to_ned)

FRAME_BYTES = 280  # the longest MAVLink 2 frame, signature aside
_MAGIC = wire.mavlink2.PROTOCOL_MARKER_V2
_PAYLOAD = 10  # the header's length: where the payload starts
_STATE = (wire.HIL_STATE.id, wire.HIL_STATE.cls.crc_extra, wire.HIL_STATE.size)
_QUATERNION = (
    wire.HIL_STATE_QUATERNION.id,
    wire.HIL_STATE_QUATERNION.cls.crc_extra,
    wire.HIL_STATE_QUATERNION.size,
)
_CONTROLS = (
    wire.HIL_ACTUATOR_CONTROLS.id,
    wire.HIL_ACTUATOR_CONTROLS.cls.crc_extra,
    wire.HIL_ACTUATOR_CONTROLS.size,
)
_SIGNED = wire.mavlink2.MAVLINK_IFLAG_SIGNED
_ARMED, _HIL_ENABLED, _LOCKSTEP = wire.ARMED, wire.HIL_ENABLED, wire.LOCKSTEP
_EXACT_US = 2**53  # stamps up to here are exact in float64
_DEG_E7, _MM, _CM, _MG, _US = wire._INV_1E7, 1e-3, wire._CM, wire._MG, wire._US
_OVERHEAD = 12  # header and CRC
_SIGNATURE = 13  # after the CRC of a signed frame
_VEC = float64[::1]
_BYTES = types.Bytes(uint8, 1, "C", readonly=True)
_LTP_RESULT = types.Tuple((boolean, float64, float64, float64))


# --- the local tangent plane --------------------------------------------------------------


@njit(_LTP_RESULT(_VEC, float64, float64, float64), cache=True)
def ltp_to_geodetic(L, e, n, u):
    """Local ENU (m) -> (inside, lat_deg, lon_deg, alt_m) by the plane packed in L, as
    `LocalTangentPlane.to_geodetic`; outside its radius (False, 0, 0, 0)."""
    r = L[LTP_RADIUS]
    if abs(e) > r or abs(n) > r or abs(u) > r:
        return False, 0.0, 0.0, 0.0
    x, y, z = e / r, n / r, u / r
    c = LTP_TO_GEO
    return (
        True,
        L[LTP_HOME] + quadratic(L[c : c + 10], x, y, z),
        L[LTP_HOME + 1] + quadratic(L[c + 10 : c + 20], x, y, z),
        L[LTP_HOME + 2] + quadratic(L[c + 20 : c + 30], x, y, z),
    )


@njit(_LTP_RESULT(_VEC, float64, float64, float64), cache=True)
def ltp_to_enu(L, lat_deg, lon_deg, alt_m):
    """(lat_deg, lon_deg, alt_m) -> (inside, e, n, u) by the plane packed in L, as
    `LocalTangentPlane.to_enu`; outside its radius (False, 0, 0, 0)."""
    x = (lat_deg - L[LTP_HOME]) / L[LTP_GEO_SPAN]
    y = (lon_deg - L[LTP_HOME + 1]) / L[LTP_GEO_SPAN + 1]
    z = (alt_m - L[LTP_HOME + 2]) / L[LTP_GEO_SPAN + 2]
    if abs(x) > 1.0 or abs(y) > 1.0 or abs(z) > 1.0:
        return False, 0.0, 0.0, 0.0
    c = LTP_TO_ENU
    return (
        True,
        quadratic(L[c : c + 10], x, y, z),
        quadratic(L[c + 10 : c + 20], x, y, z),
        quadratic(L[c + 20 : c + 30], x, y, z),
    )


# --- bytes ------------------------------------------------------------------------------------


@njit(cache=True)
def put_int(buf, at, value, size):
    """`value` as `size` little-endian bytes at buf[at:] (two's complement if negative)."""
    for i in range(size):
        buf[at + i] = (value >> (8 * i)) & 0xFF


@njit(cache=True)
def put_float32(buf, at, value):
    """`value` rounded to float32 at buf[at:], as struct's "<f"; False if that is not finite."""
    f = np.float32(value)
    put_int(buf, at, f.view(np.uint32), 4)
    return math.isfinite(f)


@njit(cache=True)
def crc_x25(buf, stop, crc_extra):
    """MAVLink's X.25 (MCRF4XX) checksum of buf[1:stop] followed by the CRC extra."""
    crc = 0xFFFF
    for i in range(1, stop + 1):
        byte = buf[i] if i < stop else crc_extra
        tmp = (byte ^ crc) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@njit(cache=True)
def finish_frame(buf, message, seq, system, component):
    """Header and CRC around the payload at buf[10:] of `message` (id, CRC extra, payload
    size), its trailing zero bytes cut as pymavlink does (one kept): the frame's length."""
    msg_id, crc_extra, size = message
    n = size
    while n > 1 and buf[_PAYLOAD + n - 1] == 0:
        n -= 1
    buf[0] = _MAGIC
    buf[1] = n
    buf[2] = 0  # incompat_flags: unsigned (a link's signer signs it)
    buf[3] = 0  # compat_flags
    buf[4] = seq
    buf[5] = system
    buf[6] = component
    put_int(buf, 7, msg_id, 3)
    end = _PAYLOAD + n
    put_int(buf, end, crc_x25(buf, end, crc_extra), 2)
    return end + 2


# --- the fields the state messages share ------------------------------------------------------


@njit(cache=True)
def put_rates(buf, at, x):
    """rollspeed, pitchspeed, yawspeed (float, FRD) of the body rates x[3:6] (FLU)."""
    ok = put_float32(buf, at, x[3])
    ok &= put_float32(buf, at + 4, -x[4])
    return ok & put_float32(buf, at + 8, -x[5])


@njit(cache=True)
def put_position(buf, at, x, L):
    """lat, lon (degE7) and alt (mm), int32, of the ENU position x[6:9]; False outside the
    plane's radius."""
    inside, lat, lon, alt = ltp_to_geodetic(L, x[6], x[7], x[8])
    put_int(buf, at, deg_to_degE7(lat), 4)
    put_int(buf, at + 4, deg_to_degE7(lon), 4)
    put_int(buf, at + 8, m_to_mm(alt), 4)
    return inside


@njit(cache=True)
def put_velocity(buf, at, x):
    """vx, vy, vz (cm/s, int16, NED) of the ENU velocity x[9:12]."""
    put_int(buf, at, mps_to_cmps(x[10]), 2)
    put_int(buf, at + 2, mps_to_cmps(x[9]), 2)
    put_int(buf, at + 4, mps_to_cmps(-x[11]), 2)


@njit(cache=True)
def put_specific_force(buf, at, fx, fy, fz):
    """xacc, yacc, zacc (mG, int16, FRD) of the specific force (m/s², FLU)."""
    put_int(buf, at, accel_to_mG(fx), 2)
    put_int(buf, at + 2, accel_to_mG(-fy), 2)
    put_int(buf, at + 4, accel_to_mG(-fz), 2)


# --- the messages ---------------------------------------------------------------------------


@njit(cache=True)
def put_hil_state(buf, x, time_usec, fx, fy, fz, L):
    """HIL_STATE's payload at buf[10:66], wire order: time_usec u64; roll, pitch, yaw,
    rollspeed, pitchspeed, yawspeed f32; lat, lon, alt i32; vx, vy, vz, xacc, yacc, zacc
    i16. False if the state is not taken whole."""
    p = _PAYLOAD
    put_int(buf, p, time_usec, 8)
    roll, pitch, yaw = euler_enu_to_ned((x[0], x[1], x[2]))
    ok = put_float32(buf, p + 8, roll)
    ok &= put_float32(buf, p + 12, pitch)
    ok &= put_float32(buf, p + 16, yaw)
    ok &= put_rates(buf, p + 20, x)
    ok &= put_position(buf, p + 32, x, L)
    put_velocity(buf, p + 44, x)
    put_specific_force(buf, p + 50, fx, fy, fz)
    return ok


@njit(cache=True)
def put_hil_state_quaternion(buf, x, time_usec, fx, fy, fz, L):
    """HIL_STATE_QUATERNION's payload at buf[10:74], wire order: time_usec u64;
    attitude_quaternion[4] (w >= 0, as PX4 sends it), rollspeed, pitchspeed, yawspeed f32;
    lat, lon, alt i32; vx, vy, vz i16; ind_airspeed, true_airspeed u16 (|v|: no wind);
    xacc, yacc, zacc i16. False if the state is not taken whole."""
    p = _PAYLOAD
    put_int(buf, p, time_usec, 8)
    q = quaternion_enu_to_ned(euler_to_quaternion((x[0], x[1], x[2])))
    if q[0] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    ok = put_float32(buf, p + 8, q[0])
    ok &= put_float32(buf, p + 12, q[1])
    ok &= put_float32(buf, p + 16, q[2])
    ok &= put_float32(buf, p + 20, q[3])
    ok &= put_rates(buf, p + 24, x)
    ok &= put_position(buf, p + 36, x, L)
    put_velocity(buf, p + 48, x)
    speed = speed_to_cmps(math.sqrt(x[9] * x[9] + x[10] * x[10] + x[11] * x[11]))
    put_int(buf, p + 54, speed, 2)
    put_int(buf, p + 56, speed, 2)
    put_specific_force(buf, p + 58, fx, fy, fz)
    return ok


_WRITE = int64(uint8[::1], _VEC, int64, float64, float64, float64, int64, int64, int64, _VEC)


@njit(_WRITE, cache=True)
def write_hil_state(frame, x, time_usec, fx, fy, fz, seq, system, component, L):
    """The HIL_STATE (#90) frame of state x into `frame`: its length, 0 if not taken."""
    if not put_hil_state(frame, x, time_usec, fx, fy, fz, L):
        return 0
    return finish_frame(frame, _STATE, seq, system, component)


@njit(_WRITE, cache=True)
def write_hil_state_quaternion(frame, x, time_usec, fx, fy, fz, seq, system, component, L):
    """The HIL_STATE_QUATERNION (#115) frame of state x into `frame`: its length, 0 if
    not taken."""
    if not put_hil_state_quaternion(frame, x, time_usec, fx, fy, fz, L):
        return 0
    return finish_frame(frame, _QUATERNION, seq, system, component)


_WRITE_CONTROLS = int64(uint8[::1], int64, int64, float64, float64, float64, float64, float64,
                        boolean, int64, int64, int64)  # fmt: skip


@njit(_WRITE_CONTROLS, cache=True)
def write_actuator_controls(frame, time_usec, flags, w0, w1, w2, w3, omega_max, armed, seq,
                            system, component):  # fmt: skip
    """The HIL_ACTUATOR_CONTROLS (#93) frame into `frame` (its length): time_usec, flags
    u64; controls[16] f32, ωᵢ/ω_max of motors 1..4 clamped to [0, 1] (all 0 disarmed);
    mode u8, HIL_ENABLED and SAFETY_ARMED when armed (`encode_actuator_controls`)."""
    p = _PAYLOAD
    put_int(frame, p, time_usec, 8)
    put_int(frame, p + 8, flags, 8)
    inv = 1.0 / omega_max
    omega = (w0, w1, w2, w3)
    for i in range(4):
        put_float32(frame, p + 16 + 4 * i, unit(omega[i] * inv) if armed else 0.0)
    for i in range(p + 32, p + 80):  # controls[4:16], unused
        frame[i] = 0
    frame[p + 80] = _HIL_ENABLED | _ARMED if armed else _HIL_ENABLED
    return finish_frame(frame, _CONTROLS, seq, system, component)


# --- reading: the controller's side ------------------------------------------------------------

# `read_hil_state`'s output, float64[READ_SIZE]: the stamp (time_usec, exact below 2**53
# µs), then the state as `bridge.mavlink.state_from_hil_state` gives it (t, position ENU,
# velocity ENU, attitude ENU, rates FLU) and the specific force as `specific_force_from`.
R_T_US = 0
R_T = 1
R_POSITION = 2
R_VELOCITY = 5
R_ATTITUDE = 8
R_RATES = 11
R_FORCE = 14
READ_SIZE = 17


@njit(cache=True)
def get_uint(frame, at, size, plen):
    """The unsigned little-endian `size` bytes at payload offset `at` of `frame` (bytes
    past the payload's length `plen` read as zero: MAVLink 2 cuts trailing zeros)."""
    value = 0
    for i in range(size):
        k = at + i
        byte = frame[_PAYLOAD + k] if k < plen else 0
        value |= byte << (8 * i)
    return value


@njit(cache=True)
def get_int(frame, at, size, plen):
    """The two's-complement little-endian `size` bytes at payload offset `at`."""
    value = get_uint(frame, at, size, plen)
    return value - (1 << (8 * size)) if value >> (8 * size - 1) else value


@njit(cache=True)
def get_float32(frame, at, plen):
    """The float32 at payload offset `at`, as struct's "<f" gives it."""
    return np.float64(np.uint32(get_uint(frame, at, 4, plen)).view(np.float32))


@njit(cache=True)
def get_float32s(frame, at, plen):
    """The three float32 fields from payload offset `at` on."""
    return (
        get_float32(frame, at, plen),
        get_float32(frame, at + 4, plen),
        get_float32(frame, at + 8, plen),
    )


@njit(cache=True)
def get_ints(frame, at, size, plen):
    """The three `size`-byte integer fields from payload offset `at` on."""
    return (
        get_int(frame, at, size, plen),
        get_int(frame, at + size, size, plen),
        get_int(frame, at + 2 * size, size, plen),
    )


@njit(cache=True)
def single_frame(frame, message):
    """The payload length of `frame` if it is exactly one CRC-valid MAVLink 2 frame of
    `message` (id, CRC extra, payload size), signed or not (the link has checked a
    signature already), as `WireLayout.unpack` takes it; else -1."""
    msg_id, crc_extra, size = message
    if len(frame) <= _OVERHEAD or frame[0] != _MAGIC:
        return -1
    plen, flags = frame[1], frame[2]
    n = plen + _OVERHEAD
    if flags:
        if flags != _SIGNED or len(frame) != n + _SIGNATURE:
            return -1
    elif len(frame) != n:
        return -1
    if plen > size or frame[7] | frame[8] << 8 | frame[9] << 16 != msg_id:
        return -1
    if crc_x25(frame, n - 2, crc_extra) != frame[n - 2] | frame[n - 1] << 8:
        return -1
    return plen


@njit(boolean(_BYTES, _VEC, _VEC), cache=True)
def read_hil_state(frame, L, out):
    """A datagram that is exactly one CRC-valid HIL_STATE frame, its float fields finite
    and its position inside the plane, read into `out` (R_* layout): True. False for any
    other (the caller takes it the slow way: pymavlink, and the checks that count it)."""
    plen = single_frame(frame, _STATE)
    if plen < 0:
        return False
    t_us = get_uint(frame, 0, 8, plen)
    roll, pitch, yaw = get_float32s(frame, 8, plen)
    p, q, r = get_float32s(frame, 20, plen)
    if not math.isfinite(roll + pitch + yaw + p + q + r):
        return False
    lat, lon, alt = get_ints(frame, 32, 4, plen)
    inside, e, n, u = ltp_to_enu(L, lat * _DEG_E7, lon * _DEG_E7, alt * _MM)
    if not inside:
        return False
    vx, vy, vz = get_ints(frame, 44, 2, plen)
    ax, ay, az = get_ints(frame, 50, 2, plen)
    attitude = euler_ned_to_enu((roll, pitch, yaw))
    values = (float(t_us), t_us * _US, e, n, u, vy * _CM, vx * _CM, -vz * _CM,
              attitude[0], attitude[1], attitude[2], p, -q, -r,
              ax * _MG, -ay * _MG, -az * _MG)  # fmt: skip
    for i in range(READ_SIZE):
        out[i] = values[i]
    return True


def read_values(o: list) -> tuple[int, VehicleState, state.Vec3]:
    """`read_hil_state`'s output (as a list) as (time_usec, the state, the specific force)."""
    p, v, a, w, f = R_POSITION, R_VELOCITY, R_ATTITUDE, R_RATES, R_FORCE
    s = VehicleState(o[R_T], (o[p], o[p + 1], o[p + 2]), (o[v], o[v + 1], o[v + 2]),
                     (o[a], o[a + 1], o[a + 2]), (o[w], o[w + 1], o[w + 2]))  # fmt: skip
    return int(o[R_T_US]), s, (o[f], o[f + 1], o[f + 2])


# --- reading: the plant's side -------------------------------------------------------------

# `read_actuator_controls`' output, float64[COMMAND_SIZE]: the stamp, the lockstep flag
# (1.0 set), the motor speeds (rad/s) and armed (1.0), as `actuator_command` gives them
C_T_US = 0
C_LOCKSTEP = 1
C_OMEGA = 2
C_ARMED = 6
COMMAND_SIZE = 7


@njit(boolean(_BYTES, float64, _VEC), cache=True)
def read_actuator_controls(frame, omega_max, out):
    """A datagram that is exactly one CRC-valid HIL_ACTUATOR_CONTROLS frame, stamped below
    2**53 µs, read into `out` (C_* layout): True. False for any other (the decoder's way)."""
    plen = single_frame(frame, _CONTROLS)
    if plen < 0:
        return False
    t_us = get_uint(frame, 0, 8, plen)
    if t_us >= _EXACT_US:
        return False
    out[C_T_US] = float(t_us)
    out[C_LOCKSTEP] = 1.0 if get_uint(frame, 8, 8, plen) & _LOCKSTEP else 0.0
    armed = get_uint(frame, 80, 1, plen) & _ARMED
    for i in range(4):
        out[C_OMEGA + i] = omega_max * unit(get_float32(frame, 16 + 4 * i, plen)) if armed else 0.0
    out[C_ARMED] = 1.0 if armed else 0.0
    return True


def command_values(o: list) -> tuple[int, bool, tuple[float, float, float, float], bool]:
    """`read_actuator_controls`' output (as a list) as (time_usec, the lockstep flag, the
    motor speeds, armed)."""
    w = C_OMEGA
    return (
        int(o[C_T_US]),
        o[C_LOCKSTEP] != 0.0,
        (o[w], o[w + 1], o[w + 2], o[w + 3]),
        o[C_ARMED] != 0.0,
    )


# --- the Python side ----------------------------------------------------------------------------


class StateEncoder:
    """A plant's state frames, HIL_STATE (or HIL_STATE_QUATERNION with `quaternion`), from
    its state array: by the kernel into one buffer, or, for a state the kernel does not
    take, by `bridge.mavlink`'s encoder; the same bytes either way, and `mav`'s sequence
    number advanced as pymavlink's own packing does."""

    def __init__(self, ltp: frames.LocalTangentPlane, quaternion: bool = False):
        self.ltp = ltp
        self.fallbacks = 0  # states encoded in Python
        self._frame = np.zeros(FRAME_BYTES, np.uint8)
        self._write = write_hil_state_quaternion if quaternion else write_hil_state
        self._python = wire.encode_hil_state_quaternion if quaternion else wire.encode_hil_state

    def encode(self, mav, t: float, x: np.ndarray, force: state.Vec3) -> bytes:
        """The frame of state X = `x` (float64[12]) at simulation time `t` (s) with body
        specific force `force` (m/s², FLU)."""
        fx, fy, fz = force
        n = self._write(self._frame, x, wire.sim_time_usec(t), fx, fy, fz, mav.seq,
                        mav.srcSystem, mav.srcComponent, self.ltp.packed)  # fmt: skip
        if n:
            mav.seq = (mav.seq + 1) & 0xFF
            return self._frame[:n].tobytes()
        self.fallbacks += 1
        v = x.tolist()
        s = VehicleState(t, (v[6], v[7], v[8]), (v[9], v[10], v[11]), (v[0], v[1], v[2]),
                         (v[3], v[4], v[5]))  # fmt: skip
        return self._python(mav, self.ltp, s, force)


class CommandEncoder:
    """The controller's HIL_ACTUATOR_CONTROLS frames, written by the kernel into one buffer:
    the bytes of `bridge.mavlink.encode_actuator_controls`, `mav`'s sequence advanced."""

    def __init__(self) -> None:
        self._frame = np.zeros(FRAME_BYTES, np.uint8)

    def encode(self, mav, time_usec: int, omega, omega_max: float, armed: bool,
               lockstep: bool) -> bytes:  # fmt: skip
        """The command of motor speeds `omega` (rad/s) answering the state stamped
        `time_usec`."""
        w0, w1, w2, w3 = omega
        seq = mav.seq
        n = write_actuator_controls(self._frame, time_usec, _LOCKSTEP if lockstep else 0, w0, w1,
                                    w2, w3, omega_max, armed, seq, mav.srcSystem,
                                    mav.srcComponent)  # fmt: skip
        mav.seq = (seq + 1) & 0xFF
        return self._frame[:n].tobytes()
