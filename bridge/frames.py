"""Frame and unit conversions between quadctl (SPEC §1) and MAVLink (SPEC §4).

quadctl works in ENU world / FLU body, SI units; MAVLink in NED world / FRD body with
scaled integers. This module is the one place that converts between them. It is pure and
I/O-free. The per-message functions use plain ``math`` on tuples (they run at 500 Hz);
geodesy uses pymap3d on the WGS84 ellipsoid.

Frame conventions follow mavros ``ftf``:

- world vectors (position, velocity, acceleration): ENU (x, y, z) <-> NED (y, x, -z);
- body vectors (rates, specific force): FLU (x, y, z) <-> FRD (x, -y, -z);
- attitude: R_ned_frd = T_enu2ned · R_enu_flu · T_flu2frd, which for ZYX Euler angles is
  (roll, pitch, yaw) <-> (roll, -pitch, wrap_pi(pi/2 - yaw)).

Integer fields: values are rounded half away from zero (2.5 -> 3, -2.5 -> -3, not
Python's banker's rounding), then saturated to the field's integer range instead of
letting ``struct.pack`` fail. NaN maps to 0 (the heading field maps it to UINT16_MAX,
MAVLink's "unknown"); +/-inf saturates to the range limit.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pymap3d

from bridge import default_plane
from quadctl.state import Vec3, wrap_pi

Quat = tuple[float, float, float, float]  # (w, x, y, z), Hamilton product

G0 = 9.80665  # standard gravity, m/s^2, for milli-g fields
UINT16_MAX = 65535

_HALF_PI = 0.5 * math.pi
_S = math.sqrt(0.5)
# Rotation from ENU to NED axes (pi about (1, 1, 0)/sqrt 2): mavros NED_ENU_Q.
_Q_ENU2NED: Quat = (0.0, _S, _S, 0.0)
# Rotation from FLU to FRD axes (pi about x): mavros AIRCRAFT_BASELINK_Q.
_Q_FLU2FRD: Quat = (0.0, 1.0, 0.0, 0.0)


# --- angles -----------------------------------------------------------------------------


# --- vectors ----------------------------------------------------------------------------


def enu_to_ned(v: Vec3) -> Vec3:
    """World vector ENU (east, north, up) -> NED (north, east, down)."""
    return (v[1], v[0], -v[2])


def ned_to_enu(v: Vec3) -> Vec3:
    """World vector NED (north, east, down) -> ENU (east, north, up)."""
    return (v[1], v[0], -v[2])


def flu_to_frd(v: Vec3) -> Vec3:
    """Body vector FLU (forward, left, up) -> FRD (forward, right, down)."""
    return (v[0], -v[1], -v[2])


def frd_to_flu(v: Vec3) -> Vec3:
    """Body vector FRD (forward, right, down) -> FLU (forward, left, up)."""
    return (v[0], -v[1], -v[2])


# --- Euler angles -----------------------------------------------------------------------


def euler_enu_to_ned(euler: Vec3) -> Vec3:
    """ZYX Euler [roll, pitch, yaw] of FLU in ENU -> of FRD in NED."""
    return (euler[0], -euler[1], wrap_pi(_HALF_PI - euler[2]))


def euler_ned_to_enu(euler: Vec3) -> Vec3:
    """ZYX Euler [roll, pitch, yaw] of FRD in NED -> of FLU in ENU."""
    return (euler[0], -euler[1], wrap_pi(_HALF_PI - euler[2]))


# --- quaternions ------------------------------------------------------------------------


def quaternion_multiply(a: Quat, b: Quat) -> Quat:
    """Hamilton product a ⊗ b of (w, x, y, z) quaternions: R(a ⊗ b) = R(a) R(b)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _conj(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def euler_to_quaternion(euler: Vec3) -> Quat:
    """ZYX Euler [roll, pitch, yaw] -> unit quaternion (w, x, y, z), R = Rz Ry Rx."""
    hr, hp, hy = 0.5 * euler[0], 0.5 * euler[1], 0.5 * euler[2]
    cr, sr = math.cos(hr), math.sin(hr)
    cp, sp = math.cos(hp), math.sin(hp)
    cy, sy = math.cos(hy), math.sin(hy)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quaternion_to_euler(q: Quat) -> Vec3:
    """Quaternion (w, x, y, z), any non-zero norm -> ZYX Euler [roll, pitch, yaw]."""
    w, x, y, z = q
    n = w * w + x * x + y * y + z * z
    roll = math.atan2(2.0 * (w * x + y * z), w * w - x * x - y * y + z * z)
    sp = 2.0 * (w * y - z * x) / n
    pitch = math.asin(max(-1.0, min(1.0, sp)))
    yaw = math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)
    return (roll, pitch, yaw)


def quaternion_enu_to_ned(q: Quat) -> Quat:
    """Attitude q_enu_flu -> q_ned_frd = q_enu2ned ⊗ q ⊗ q_flu2frd (sign not normalized)."""
    return quaternion_multiply(quaternion_multiply(_Q_ENU2NED, q), _Q_FLU2FRD)


def quaternion_ned_to_enu(q: Quat) -> Quat:
    """Attitude q_ned_frd -> q_enu_flu, the inverse of quaternion_enu_to_ned."""
    return quaternion_multiply(quaternion_multiply(_conj(_Q_ENU2NED), q), _conj(_Q_FLU2FRD))


# --- geodesy ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Home:
    """Geodetic origin of the local ENU frame (WGS84, degrees and metres), SPEC §4."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0


DEFAULT_HOME = Home()


def enu_to_geodetic(enu: Vec3, home: Home = DEFAULT_HOME) -> Vec3:
    """Local ENU position (m) around `home` -> (lat_deg, lon_deg, alt_m), WGS84."""
    lat, lon, alt = pymap3d.enu2geodetic(
        enu[0], enu[1], enu[2], home.lat_deg, home.lon_deg, home.alt_m
    )
    return (float(lat), float(lon), float(alt))


def geodetic_to_enu(
    lat_deg: float, lon_deg: float, alt_m: float, home: Home = DEFAULT_HOME
) -> Vec3:
    """Geodetic (lat_deg, lon_deg, alt_m), WGS84 -> local ENU position (m) around `home`."""
    e, n, u = pymap3d.geodetic2enu(lat_deg, lon_deg, alt_m, home.lat_deg, home.lon_deg, home.alt_m)
    return (float(e), float(n), float(u))


def quadratic(c: tuple[float, ...], x: float, y: float, z: float) -> float:
    """c · [1, x, y, z, x², y², z², xy, xz, yz], in Horner-like form."""
    return (
        c[0]
        + x * (c[1] + c[4] * x + c[7] * y + c[8] * z)
        + y * (c[2] + c[5] * y + c[9] * z)
        + z * (c[3] + c[6] * z)
    )


def _quadratic_terms(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    return np.stack([np.ones_like(x), x, y, z, x * x, y * y, z * z, x * y, x * z, y * z], 1)


# The layout of `LocalTangentPlane.packed` (float64[LTP_SIZE]), for compiled conversions
# (`bridge.wire_kernels`): the radius, the home point (lat, lon, alt), the span of the
# geodetic offsets (lat, lon, alt), then the ten coefficients of `quadratic` for each
# output: ENU -> lat, lon, alt, and geodetic -> e, n, u.
LTP_RADIUS = 0
LTP_HOME = 1
LTP_GEO_SPAN = 4
LTP_TO_GEO = 7
LTP_TO_ENU = 37
LTP_SIZE = 67


def fit_plane(home: Home, radius: float) -> tuple:
    """`LocalTangentPlane`'s polynomials fitted by least squares to pymap3d on a 9×9×9 grid
    spanning ±radius: (the span of the geodetic offsets, ENU -> geodetic coefficients,
    geodetic -> ENU coefficients), one tuple of ten a coordinate."""
    grid = np.linspace(-radius, radius, 9)
    e, n, u = (a.ravel() for a in np.meshgrid(grid, grid, grid, indexing="ij"))
    lat, lon, alt = pymap3d.enu2geodetic(e, n, u, home.lat_deg, home.lon_deg, home.alt_m)
    d_geo = (lat - home.lat_deg, lon - home.lon_deg, alt - home.alt_m)
    # Inputs scaled to [-1, 1] keep both least-squares problems well conditioned.
    geo_span = tuple(float(np.abs(d).max()) for d in d_geo)
    forward = _quadratic_terms(e / radius, n / radius, u / radius)
    inverse = _quadratic_terms(*(d / s for d, s in zip(d_geo, geo_span, strict=True)))
    to_geo = np.linalg.lstsq(forward, np.stack(d_geo, 1), rcond=None)[0]
    to_enu = np.linalg.lstsq(inverse, np.stack([e, n, u], 1), rcond=None)[0]
    columns = (tuple(tuple(float(c) for c in col) for col in m.T) for m in (to_geo, to_enu))
    return (geo_span, *columns)


class LocalTangentPlane:
    """Fast local ENU <-> geodetic around one home point, for the 500 Hz message path.

    pymap3d costs ~85 µs a call; this is one quadratic polynomial per output (~1 µs),
    fitted once by least squares to pymap3d on a 9×9×9 grid spanning ±`radius` in e, n
    and u. Inside that cube the neglected third-order terms are ~d³/R_earth² (< 1 µm at
    200 m; the tests require < 1 mm against pymap3d); outside it, both directions fall
    back to pymap3d. `packed` holds the same numbers for compiled code (LTP_* layout).
    The default home's plane is not fitted but kept (`bridge.default_plane`): the same
    last bits on every machine.
    """

    def __init__(self, home: Home = DEFAULT_HOME, radius: float = 250.0):
        if not radius > 0.0:
            raise ValueError("radius must be > 0")
        self.home, self.radius = home, float(radius)
        if home == DEFAULT_HOME and self.radius == default_plane.RADIUS_M:  # kept, see there
            fit = (default_plane.GEO_SPAN, default_plane.TO_GEO, default_plane.TO_ENU)
        else:
            fit = fit_plane(home, self.radius)
        self._geo_span, self._to_geo, self._to_enu = fit
        self.packed = np.array(
            [self.radius, home.lat_deg, home.lon_deg, home.alt_m, *self._geo_span,
             *(c for col in self._to_geo for c in col), *(c for col in self._to_enu for c in col)]
        )  # fmt: skip

    def to_geodetic(self, e: float, n: float, u: float) -> Vec3:
        """Local ENU (m) -> (lat_deg, lon_deg, alt_m)."""
        r = self.radius
        if abs(e) > r or abs(n) > r or abs(u) > r:
            return enu_to_geodetic((e, n, u), self.home)
        x, y, z = e / r, n / r, u / r
        c_lat, c_lon, c_alt = self._to_geo
        h = self.home
        return (
            h.lat_deg + quadratic(c_lat, x, y, z),
            h.lon_deg + quadratic(c_lon, x, y, z),
            h.alt_m + quadratic(c_alt, x, y, z),
        )

    def to_enu(self, lat_deg: float, lon_deg: float, alt_m: float) -> Vec3:
        """(lat_deg, lon_deg, alt_m) -> local ENU (m)."""
        h = self.home
        s_lat, s_lon, s_alt = self._geo_span
        x = (lat_deg - h.lat_deg) / s_lat
        y = (lon_deg - h.lon_deg) / s_lon
        z = (alt_m - h.alt_m) / s_alt
        if abs(x) > 1.0 or abs(y) > 1.0 or abs(z) > 1.0:
            return geodetic_to_enu(lat_deg, lon_deg, alt_m, h)
        c_e, c_n, c_u = self._to_enu
        return (quadratic(c_e, x, y, z), quadratic(c_n, x, y, z), quadratic(c_u, x, y, z))


# --- MAVLink integer fields -------------------------------------------------------------


def int_range(bits: int, signed: bool = True) -> tuple[int, int]:
    """Inclusive (min, max) of a `bits`-wide integer field."""
    if signed:
        return (-(1 << (bits - 1)), (1 << (bits - 1)) - 1)
    return (0, (1 << bits) - 1)


def _round_half_away(x: float) -> int:
    a = abs(x)
    r = math.floor(a)
    if a - r >= 0.5:  # exact subtraction, no 0.49999999999999994 + 0.5 == 1.0 trap
        r += 1
    return r if x >= 0.0 else -r


def int_field(
    scale: float, bits: int, signed: bool = True, doc: str = ""
) -> Callable[[float], int]:
    """A converter: round(value * scale) saturated to the field's range; NaN -> 0,
    +/-inf -> the limit (the range bound once: 9 of these run for every HIL_STATE)."""
    lo, hi = int_range(bits, signed)

    def convert(value: float) -> int:
        x = value * scale
        if x != x:  # NaN
            return 0
        if x >= hi:
            return hi
        if x <= lo:
            return lo
        return _round_half_away(x)

    convert.__doc__ = doc
    return convert


@functools.lru_cache(maxsize=64)
def _int_field(scale: float, bits: int, signed: bool) -> Callable[[float], int]:
    return int_field(scale, bits, signed)


def to_int_field(value: float, scale: float, bits: int, signed: bool = True) -> int:
    """round(value * scale) saturated to the field range; NaN -> 0, +/-inf -> limit."""
    return _int_field(scale, bits, signed)(value)


deg_to_degE7 = int_field(1e7, 32, doc="Degrees -> degE7 (int32), e.g. lat/lon.")


def degE7_to_deg(value: int) -> float:
    """degE7 -> degrees."""
    return value / 1e7


m_to_mm = int_field(1000.0, 32, doc="Metres -> millimetres (int32), e.g. alt.")


def mm_to_m(value: int) -> float:
    """Millimetres -> metres."""
    return value / 1000.0


mps_to_cmps = int_field(100.0, 16, doc="m/s -> cm/s (int16), e.g. HIL_STATE vx/vy/vz.")
speed_to_cmps = int_field(
    100.0, 16, False, doc="m/s -> cm/s (uint16), e.g. HIL_STATE_QUATERNION's airspeeds."
)


def cmps_to_mps(value: int) -> float:
    """cm/s -> m/s."""
    return value / 100.0


accel_to_mG = int_field(
    1000.0 / G0, 16, doc="m/s^2 -> milli-g (int16) with g0 = 9.80665, e.g. HIL_STATE xacc."
)


def mG_to_accel(value: int) -> float:
    """milli-g -> m/s^2 with g0 = 9.80665."""
    return value * G0 / 1000.0


def rad_to_cdeg(heading: float) -> int:
    """Heading (rad, from north, clockwise: NED yaw) -> uint16 cdeg in 0..35999.

    NaN or inf gives UINT16_MAX, MAVLink's "unknown" (GLOBAL_POSITION_INT.hdg).
    """
    if not math.isfinite(heading):
        return UINT16_MAX
    c = _round_half_away(math.degrees(heading) % 360.0 * 100.0)
    return 0 if c >= 36000 else c


def cdeg_to_rad(value: int) -> float:
    """cdeg -> radians in [-pi, pi); UINT16_MAX ("unknown") gives NaN."""
    if value == UINT16_MAX:
        return math.nan
    return wrap_pi(math.radians(value / 100.0))
