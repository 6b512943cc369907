"""Tests for bridge.frames: ENU/FLU <-> NED/FRD, geodesy and MAVLink integer units."""

from __future__ import annotations

import math
import random
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from bridge import frames as f

# --- independent references ---------------------------------------------------------------

T_ENU2NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
T_FLU2FRD = np.diag([1.0, -1.0, -1.0])

WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def euler_matrix(e):
    """ZYX: R = Rz(yaw) Ry(pitch) Rx(roll), body -> world."""
    return rot_z(e[2]) @ rot_y(e[1]) @ rot_x(e[0])


def quat_matrix(q):
    w, x, y, z = np.asarray(q) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def random_euler(rng):
    return (
        rng.uniform(-math.pi, math.pi),
        rng.uniform(-1.5, 1.5),  # stay clear of gimbal lock
        rng.uniform(-math.pi, math.pi),
    )


def angle_diff(a, b):
    return abs(math.remainder(a - b, 2 * math.pi))


def assert_euler_close(a, b, tol=1e-9):
    for x, y in zip(a, b, strict=True):
        assert angle_diff(x, y) < tol, (a, b)


def assert_quat_close_up_to_sign(a, b, tol=1e-12):
    d_plus = max(abs(x - y) for x, y in zip(a, b, strict=True))
    d_minus = max(abs(x + y) for x, y in zip(a, b, strict=True))
    d = min(d_plus, d_minus)
    assert d < tol, (a, b)


# --- wrap_pi ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("angle", "expected"),
    [
        (0.0, 0.0),
        (1.0, 1.0),
        (-1.0, -1.0),
        (math.pi, -math.pi),
        (-math.pi, -math.pi),
        (1.5 * math.pi, -0.5 * math.pi),
        (-1.5 * math.pi, 0.5 * math.pi),
        (2 * math.pi + 0.25, 0.25),
        (-7 * math.pi + 0.5, -math.pi + 0.5),
        (100.0, 100.0 - 32 * math.pi),
    ],
)
def test_wrap_pi_values(angle, expected):
    assert f.wrap_pi(angle) == pytest.approx(expected, abs=1e-12)


def test_wrap_pi_half_open_range():
    rng = random.Random(1)
    samples = [rng.uniform(-50, 50) for _ in range(2000)]
    samples += [-1e-20, 1e-20, math.pi - 1e-16, -math.pi + 1e-16, math.nextafter(math.pi, 0)]
    # just below -pi: fmod gives a tiny negative number and adding 2 pi rounds up to pi
    samples += [math.nextafter(-math.pi, -math.inf), 3 * math.pi, -3 * math.pi]
    for a in samples:
        w = f.wrap_pi(a)
        assert -math.pi <= w < math.pi, a
        assert angle_diff(w, a) < 1e-12


# --- vectors ------------------------------------------------------------------------------


def test_enu_ned_vectors():
    assert f.enu_to_ned((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)
    assert f.ned_to_enu((2.0, 1.0, -3.0)) == (1.0, 2.0, 3.0)
    v = (0.3, -4.5, 7.25)
    assert f.ned_to_enu(f.enu_to_ned(v)) == v
    assert np.allclose(T_ENU2NED @ np.array(v), f.enu_to_ned(v))


def test_flu_frd_vectors():
    assert f.flu_to_frd((1.0, 2.0, 3.0)) == (1.0, -2.0, -3.0)
    assert f.frd_to_flu((1.0, -2.0, -3.0)) == (1.0, 2.0, 3.0)
    v = (0.3, -4.5, 7.25)
    assert f.frd_to_flu(f.flu_to_frd(v)) == v
    assert np.allclose(T_FLU2FRD @ np.array(v), f.flu_to_frd(v))


# --- Euler --------------------------------------------------------------------------------


def test_euler_known_value():
    r, p, y = f.euler_enu_to_ned((0.1, 0.2, 0.3))
    assert r == pytest.approx(0.1, abs=1e-15)
    assert p == pytest.approx(-0.2, abs=1e-15)
    assert y == pytest.approx(math.pi / 2 - 0.3, abs=1e-15)


def test_euler_heading_examples():
    # Facing east in ENU (yaw 0) is heading 90 deg in NED; facing north (yaw pi/2) is 0.
    assert f.euler_enu_to_ned((0.0, 0.0, 0.0))[2] == pytest.approx(math.pi / 2)
    assert f.euler_enu_to_ned((0.0, 0.0, math.pi / 2))[2] == pytest.approx(0.0, abs=1e-15)
    # Facing west (yaw pi) is heading 270 deg = -90 deg.
    assert f.euler_enu_to_ned((0.0, 0.0, math.pi))[2] == pytest.approx(-math.pi / 2)


@pytest.mark.parametrize("seed", range(5))
def test_euler_matches_rotation_matrices(seed):
    rng = random.Random(seed)
    for _ in range(50):
        e_enu = random_euler(rng)
        r_ned_frd = T_ENU2NED @ euler_matrix(e_enu) @ T_FLU2FRD
        e_ned = f.euler_enu_to_ned(e_enu)
        assert np.allclose(euler_matrix(e_ned), r_ned_frd, atol=1e-12)
        assert -math.pi <= e_ned[2] < math.pi
        # and the inverse, by matrices: R_enu_flu = T_enu2ned^T R_ned_frd T_flu2frd^T
        back = f.euler_ned_to_enu(e_ned)
        assert np.allclose(euler_matrix(back), T_ENU2NED.T @ r_ned_frd @ T_FLU2FRD.T, atol=1e-12)
        assert_euler_close(back, e_enu)


# --- quaternions --------------------------------------------------------------------------


def test_quaternion_known_values():
    assert f.euler_to_quaternion((0.0, 0.0, 0.0)) == (1.0, 0.0, 0.0, 0.0)
    s = math.sqrt(0.5)
    q = f.euler_to_quaternion((0.0, 0.0, math.pi / 2))
    assert q == pytest.approx((s, 0.0, 0.0, s), abs=1e-15)
    q = f.euler_to_quaternion((math.pi / 2, 0.0, 0.0))
    assert q == pytest.approx((s, s, 0.0, 0.0), abs=1e-15)
    assert f.quaternion_to_euler((s, 0.0, s, 0.0)) == pytest.approx(
        (0.0, math.pi / 2, 0.0), abs=1e-7
    )


def test_quaternion_multiply_matches_matrices():
    rng = random.Random(7)
    for _ in range(50):
        a = f.euler_to_quaternion(random_euler(rng))
        b = f.euler_to_quaternion(random_euler(rng))
        ab = f.quaternion_multiply(a, b)
        assert np.allclose(quat_matrix(ab), quat_matrix(a) @ quat_matrix(b), atol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_euler_quaternion_round_trip(seed):
    rng = random.Random(100 + seed)
    for _ in range(100):
        e = random_euler(rng)
        q = f.euler_to_quaternion(e)
        assert math.fsum(c * c for c in q) == pytest.approx(1.0, abs=1e-14)
        assert np.allclose(quat_matrix(q), euler_matrix(e), atol=1e-12)
        assert_euler_close(f.quaternion_to_euler(q), e)
        # scale invariance: a non-unit quaternion gives the same angles
        assert_euler_close(f.quaternion_to_euler(tuple(3.0 * c for c in q)), e)


@pytest.mark.parametrize("seed", range(3))
def test_quaternion_frames_agree_with_euler_path(seed):
    rng = random.Random(200 + seed)
    for _ in range(100):
        e_enu = random_euler(rng)
        q_enu = f.euler_to_quaternion(e_enu)
        q_ned = f.quaternion_enu_to_ned(q_enu)
        r_ned_frd = T_ENU2NED @ euler_matrix(e_enu) @ T_FLU2FRD
        assert np.allclose(quat_matrix(q_ned), r_ned_frd, atol=1e-12)
        assert_euler_close(f.quaternion_to_euler(q_ned), f.euler_enu_to_ned(e_enu))
        assert_quat_close_up_to_sign(q_ned, f.euler_to_quaternion(f.euler_enu_to_ned(e_enu)))
        assert_quat_close_up_to_sign(f.quaternion_ned_to_enu(q_ned), q_enu)


def test_quaternion_identity_attitude():
    # Level, facing east in ENU -> level, heading 90 deg in NED.
    q_ned = f.quaternion_enu_to_ned((1.0, 0.0, 0.0, 0.0))
    s = math.sqrt(0.5)
    assert_quat_close_up_to_sign(q_ned, (s, 0.0, 0.0, s))


# --- geodesy ------------------------------------------------------------------------------


def meridian_radius(lat_deg):
    s = math.sin(math.radians(lat_deg))
    return WGS84_A * (1 - WGS84_E2) / (1 - WGS84_E2 * s * s) ** 1.5


def prime_vertical_radius(lat_deg):
    s = math.sin(math.radians(lat_deg))
    return WGS84_A / math.sqrt(1 - WGS84_E2 * s * s)


def test_home_defaults():
    h = f.Home()
    assert (h.lat_deg, h.lon_deg, h.alt_m) == (47.397742, 8.545594, 488.0)
    with pytest.raises(AttributeError):
        h.lat_deg = 0.0  # frozen


def test_geodetic_origin():
    h = f.Home()
    assert f.enu_to_geodetic((0.0, 0.0, 0.0), h) == pytest.approx(
        (h.lat_deg, h.lon_deg, h.alt_m), abs=1e-9
    )
    assert f.geodetic_to_enu(h.lat_deg, h.lon_deg, h.alt_m, h) == pytest.approx(
        (0.0, 0.0, 0.0), abs=1e-6
    )
    lat, lon, alt = f.enu_to_geodetic((0.0, 0.0, 10.0))
    assert (lat, lon) == pytest.approx((h.lat_deg, h.lon_deg), abs=1e-12)
    assert alt == pytest.approx(498.0, abs=1e-6)


def test_geodetic_known_north_and_east():
    # Radii of curvature at the home altitude: (M + h) north, (N + h) cos(lat) east.
    h = f.Home()
    lat, lon, alt = f.enu_to_geodetic((0.0, 100.0, 0.0), h)
    r_north = meridian_radius(h.lat_deg) + h.alt_m
    assert lat - h.lat_deg == pytest.approx(math.degrees(100.0 / r_north), abs=1e-9)  # ~0.1 mm
    assert lat - h.lat_deg == pytest.approx(100.0 / 111_187.1, rel=1e-5)
    assert lon == pytest.approx(h.lon_deg, abs=1e-12)
    # the tangent plane leaves the ellipsoid by d^2 / 2R
    assert alt - h.alt_m == pytest.approx(100.0**2 / (2 * r_north), abs=1e-4)

    lat, lon, alt = f.enu_to_geodetic((100.0, 0.0, 0.0), h)
    r_east = (prime_vertical_radius(h.lat_deg) + h.alt_m) * math.cos(math.radians(h.lat_deg))
    assert lon - h.lon_deg == pytest.approx(math.degrees(100.0 / r_east), abs=1e-9)
    assert lat == pytest.approx(h.lat_deg, abs=1e-7)


def test_geodetic_other_home():
    h = f.Home(lat_deg=-33.0, lon_deg=151.0, alt_m=1000.0)
    lat, lon, _ = f.enu_to_geodetic((0.0, -50.0, 0.0), h)
    r_north = meridian_radius(h.lat_deg) + h.alt_m
    assert lat - h.lat_deg == pytest.approx(-math.degrees(50.0 / r_north), abs=1e-9)
    assert lon == pytest.approx(151.0, abs=1e-12)


@pytest.mark.parametrize("home", [f.Home(), f.Home(0.0, 0.0, 0.0), f.Home(-60.5, -120.25, 1500.0)])
def test_geodetic_round_trip(home):
    rng = random.Random(3)
    for _ in range(200):
        enu = (rng.uniform(-100, 100), rng.uniform(-100, 100), rng.uniform(-100, 100))
        lat, lon, alt = f.enu_to_geodetic(enu, home)
        back = f.geodetic_to_enu(lat, lon, alt, home)
        assert math.dist(back, enu) < 1e-3
        assert all(type(c) is float for c in (lat, lon, alt, *back))


def test_geodetic_round_trip_through_integer_fields():
    # What HIL_STATE carries: degE7 (~1.1 cm) and mm. Error stays within that quantization.
    rng = random.Random(4)
    for _ in range(100):
        enu = (rng.uniform(-100, 100), rng.uniform(-100, 100), rng.uniform(0, 100))
        lat, lon, alt = f.enu_to_geodetic(enu)
        back = f.geodetic_to_enu(
            f.degE7_to_deg(f.deg_to_degE7(lat)),
            f.degE7_to_deg(f.deg_to_degE7(lon)),
            f.mm_to_m(f.m_to_mm(alt)),
        )
        assert abs(back[0] - enu[0]) < 0.0076  # half a degE7 of longitude at 47.4 deg
        assert abs(back[1] - enu[1]) < 0.0056  # half a degE7 of latitude
        assert abs(back[2] - enu[2]) < 0.0006


# --- integer fields -----------------------------------------------------------------------


def test_int_range():
    assert f.int_range(16) == (-32768, 32767)
    assert f.int_range(32) == (-2147483648, 2147483647)
    assert f.int_range(16, signed=False) == (0, 65535)
    assert f.int_range(8, signed=False) == (0, 255)


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (2.5, 3),
        (-2.5, -3),
        (0.5, 1),
        (-0.5, -1),
        (1.4999999, 1),
        (-1.4999999, -1),
        (0.49999999999999994, 0),
        (-0.49999999999999994, 0),
        (0.0, 0),
        (-0.0, 0),
        (123.5, 124),
    ],
)
def test_rounding_half_away_from_zero(value, expected):
    got = f.to_int_field(value, 1.0, 32)
    assert got == expected
    assert type(got) is int


def test_to_int_field_scale_and_saturation():
    assert f.to_int_field(1.234, 100.0, 16) == 123
    assert f.to_int_field(300.0, 1.0, 8, signed=False) == 255
    assert f.to_int_field(-3.0, 1.0, 8, signed=False) == 0
    assert f.to_int_field(-3.0, 1.0, 8) == -3
    assert f.to_int_field(-200.0, 1.0, 8) == -128
    assert f.to_int_field(32767.4, 1.0, 16) == 32767
    assert f.to_int_field(32767.6, 1.0, 16) == 32767
    assert f.to_int_field(-32768.6, 1.0, 16) == -32768


def test_named_saturation_limits():
    assert f.mps_to_cmps(400.0) == 32767
    assert f.mps_to_cmps(-400.0) == -32768
    assert f.mps_to_cmps(327.67) == 32767
    assert f.m_to_mm(3e6) == 2147483647
    assert f.m_to_mm(-3e6) == -2147483648
    assert f.accel_to_mG(1000.0) == 32767
    assert f.accel_to_mG(-1000.0) == -32768
    assert f.deg_to_degE7(300.0) == 2147483647
    assert f.deg_to_degE7(180.0) == 1800000000


@pytest.mark.parametrize(
    ("fn", "lo", "hi"),
    [
        (f.mps_to_cmps, -32768, 32767),
        (f.accel_to_mG, -32768, 32767),
        (f.m_to_mm, -(2**31), 2**31 - 1),
        (f.deg_to_degE7, -(2**31), 2**31 - 1),
    ],
)
def test_nan_and_inf(fn, lo, hi):
    assert fn(math.nan) == 0
    assert fn(math.inf) == hi
    assert fn(-math.inf) == lo


def test_known_unit_values():
    assert f.deg_to_degE7(47.397742) == 473977420
    assert f.deg_to_degE7(-8.545594) == -85455940
    assert f.m_to_mm(488.0) == 488000
    assert f.m_to_mm(-0.0015) == -2
    assert f.mps_to_cmps(1.005) == 100  # 1.005 * 100 == 100.49999999999999 in binary
    assert f.mps_to_cmps(-2.346) == -235
    assert f.mps_to_cmps(-2.5) == -250
    assert f.accel_to_mG(f.G0) == 1000
    assert f.accel_to_mG(-9.81) == -1000  # 1000.34 mG
    assert f.accel_to_mG(0.5 * f.G0) == 500
    assert f.mG_to_accel(1000) == pytest.approx(9.80665, abs=1e-12)
    assert f.degE7_to_deg(473977420) == pytest.approx(47.397742, abs=1e-12)
    assert f.mm_to_m(-1500) == -1.5
    assert f.cmps_to_mps(-250) == -2.5


@pytest.mark.parametrize(
    ("to_int", "from_int", "scale", "span"),
    [
        (f.deg_to_degE7, f.degE7_to_deg, 1e7, 180.0),
        (f.m_to_mm, f.mm_to_m, 1e3, 2e6),
        (f.mps_to_cmps, f.cmps_to_mps, 1e2, 327.0),
        (f.accel_to_mG, f.mG_to_accel, 1e3 / 9.80665, 320.0),
    ],
)
def test_unit_round_trips_within_half_unit(to_int, from_int, scale, span):
    rng = random.Random(5)
    half_unit = 0.5 / scale
    for _ in range(2000):
        x = rng.uniform(-span, span)
        back = from_int(to_int(x))
        assert abs(back - x) <= half_unit * (1 + 1e-9), (x, back)


# --- heading ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("heading", "expected"),
    [
        (0.0, 0),
        (math.pi / 2, 9000),
        (math.pi, 18000),
        (-math.pi, 18000),
        (-math.pi / 2, 27000),
        (2 * math.pi, 0),
        (math.radians(359.994), 35999),
        (math.radians(359.996), 0),  # rounds to 36000, which is 0
        (math.radians(-0.001), 0),
        (math.radians(-0.01), 35999),
        (math.radians(12.345), 1235),
    ],
)
def test_rad_to_cdeg(heading, expected):
    assert f.rad_to_cdeg(heading) == expected


def test_rad_to_cdeg_unknown_and_inverse():
    assert f.rad_to_cdeg(math.nan) == f.UINT16_MAX
    assert f.rad_to_cdeg(math.inf) == f.UINT16_MAX
    assert math.isnan(f.cdeg_to_rad(f.UINT16_MAX))
    assert f.cdeg_to_rad(9000) == pytest.approx(math.pi / 2)
    assert f.cdeg_to_rad(27000) == pytest.approx(-math.pi / 2)
    rng = random.Random(6)
    for _ in range(1000):
        a = rng.uniform(-math.pi, math.pi)
        c = f.rad_to_cdeg(a)
        assert 0 <= c <= 35999
        assert angle_diff(f.cdeg_to_rad(c), a) <= math.radians(0.005) + 1e-12


# --- packing with pymavlink ---------------------------------------------------------------


def _hil_state(mav, vel, acc, pos_enu, home=f.DEFAULT_HOME):
    lat, lon, alt = f.enu_to_geodetic(pos_enu, home)
    v = f.enu_to_ned(vel)
    a = f.flu_to_frd(acc)
    e = f.euler_enu_to_ned((0.1, 0.2, 0.3))
    w = f.flu_to_frd((1.0, 2.0, 3.0))
    return mav.hil_state_encode(
        123456789,
        *e,
        *w,
        f.deg_to_degE7(lat),
        f.deg_to_degE7(lon),
        f.m_to_mm(alt),
        *(f.mps_to_cmps(c) for c in v),
        *(f.accel_to_mG(c) for c in a),
    )


def test_raw_overflow_would_fail_to_pack():
    # Guards the test below: without saturation pymavlink really raises.
    mav = mavlink2.MAVLink(None)
    msg = mav.hil_state_encode(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 40000, 0, 0, 0, 0, 0)
    with pytest.raises(struct.error):
        msg.pack(mav)


@pytest.mark.parametrize(
    ("vel", "acc", "pos"),
    [
        ((400.0, -400.0, 1e9), (1e4, -1e4, math.inf), (0.0, 0.0, 3e6)),
        ((math.nan, math.inf, -math.inf), (math.nan, -math.inf, math.inf), (0.0, 0.0, -3e6)),
        ((1.0, -2.0, 3.0), (0.0, 0.0, 9.80665), (10.0, -20.0, 5.0)),
    ],
)
def test_saturated_values_pack_with_pymavlink(vel, acc, pos):
    mav = mavlink2.MAVLink(None)
    msg = _hil_state(mav, vel, acc, pos)
    buf = msg.pack(mav)
    decoded = mavlink2.MAVLink(None).decode(bytearray(buf))
    assert decoded.get_type() == "HIL_STATE"
    for name in ("vx", "vy", "vz", "xacc", "yacc", "zacc"):
        assert -32768 <= getattr(decoded, name) <= 32767
    assert decoded.yaw == pytest.approx(math.pi / 2 - 0.3, abs=1e-6)
    assert decoded.pitch == pytest.approx(-0.2, abs=1e-6)
    assert decoded.yawspeed == pytest.approx(-3.0)


def test_pack_values_decode_to_expected_numbers():
    mav = mavlink2.MAVLink(None)
    buf = _hil_state(mav, (400.0, -1.0, 2.0), (0.0, 0.0, 9.80665), (100.0, 0.0, 3e6)).pack(mav)
    d = mavlink2.MAVLink(None).decode(bytearray(buf))
    # ENU (400, -1, 2) m/s -> NED (-1, 400, -2) -> cm/s, 400 m/s saturates to int16 max
    assert (d.vx, d.vy, d.vz) == (-100, 32767, -200)
    # FLU specific force +g up -> FRD -g (down axis) -> -1000 mG
    assert (d.xacc, d.yacc, d.zacc) == (0, 0, -1000)
    assert d.alt == 2147483647  # 3000 km + 488 m overflows int32 mm
    assert d.lat == f.deg_to_degE7(f.enu_to_geodetic((100.0, 0.0, 3e6))[0])


def test_global_position_int_heading_packs():
    mav = mavlink2.MAVLink(None)
    yaw_ned = f.euler_enu_to_ned((0.0, 0.0, math.pi))[2]  # facing west
    msg = mav.global_position_int_encode(
        1000,
        f.deg_to_degE7(47.397742),
        f.deg_to_degE7(8.545594),
        f.m_to_mm(488.0),
        f.m_to_mm(0.0),
        f.mps_to_cmps(0.0),
        f.mps_to_cmps(0.0),
        f.mps_to_cmps(0.0),
        f.rad_to_cdeg(yaw_ned),
    )
    d = mavlink2.MAVLink(None).decode(bytearray(msg.pack(mav)))
    assert d.hdg == 27000
    assert d.lat == 473977420


# --- fast local tangent plane ------------------------------------------------------------------


@pytest.mark.parametrize("home", [f.Home(), f.Home(0.0, 0.0, 0.0), f.Home(-60.5, -120.25, 1500.0)])
def test_local_tangent_plane_matches_pymap3d_within_1mm(home):
    ltp = f.LocalTangentPlane(home)
    rng = np.random.default_rng(11)
    for enu in rng.uniform(-200.0, 200.0, (400, 3)):
        lat, lon, alt = ltp.to_geodetic(*enu)
        assert np.abs(np.array(f.geodetic_to_enu(lat, lon, alt, home)) - enu).max() < 1e-3
        back = ltp.to_enu(*f.enu_to_geodetic(tuple(enu), home))
        assert np.abs(np.array(back) - enu).max() < 1e-3


def test_local_tangent_plane_falls_back_to_pymap3d_outside_its_radius():
    ltp = f.LocalTangentPlane(radius=250.0)
    far = (3000.0, -5000.0, 400.0)
    assert ltp.to_geodetic(*far) == f.enu_to_geodetic(far)
    geo = f.enu_to_geodetic(far)
    assert ltp.to_enu(*geo) == f.geodetic_to_enu(*geo)
    with pytest.raises(ValueError):
        f.LocalTangentPlane(radius=0.0)


def test_the_default_plane_is_the_kept_fit_and_a_fit_made_now_agrees_with_it():
    from bridge import default_plane as kept

    ltp = f.LocalTangentPlane()
    assert (ltp._geo_span, ltp._to_geo, ltp._to_enu) == (kept.GEO_SPAN, kept.TO_GEO, kept.TO_ENU)
    assert f.LocalTangentPlane(f.Home(), 250.0).packed.tolist() == ltp.packed.tolist()
    span, to_geo, to_enu = f.fit_plane(f.Home(), kept.RADIUS_M)  # on this machine's numpy
    assert np.allclose(span, kept.GEO_SPAN, rtol=1e-12, atol=0.0)
    for now, then in zip((*to_geo, *to_enu), (*kept.TO_GEO, *kept.TO_ENU), strict=True):
        scale = max(map(abs, then))
        assert np.abs(np.subtract(now, then)).max() <= 1e-12 * scale
    # another home or radius is fitted, as before
    assert f.LocalTangentPlane(f.Home(), 200.0)._to_geo != kept.TO_GEO
