"""What the baseline laws share: the thrust vector of a demanded acceleration (guarded,
its attitude, its collective), the desired attitude of a thrust direction and a heading,
and a rotation matrix's quaternion and Euler angles. Matrices are row tuples, as
`quadctl.state.rotation` gives R(η)."""

from __future__ import annotations

import math

from quadctl.control.position import tilt_guard
from quadctl.params import VehicleParams
from quadctl.state import Vec3, rotation


class ThrustVector:
    """A demanded acceleration (world, gravity included) → through `tilt_guard` → the
    collective u_th = m a · R e₃ along the current body z, R^d and R, and whether the
    guard limited it."""

    def __init__(self, vehicle: VehicleParams, max_tilt_deg: float, max_thrust_fraction: float):
        self.mass, self._min_vertical = vehicle.mass, 0.1 * vehicle.gravity
        self._tan_tilt = math.tan(math.radians(max_tilt_deg))
        self._max_accel = max_thrust_fraction * vehicle.max_thrust / vehicle.mass

    def command(self, a, yaw: float, attitude: Vec3):
        """(u_th, R^d, R(attitude), limited) for the demand `a` and heading `yaw`."""
        a1, a2, a3, limited = tilt_guard(
            a[0], a[1], a[2], self._min_vertical, self._tan_tilt, self._max_accel
        )
        r = rotation(attitude)
        thrust = self.mass * (a1 * r[0][2] + a2 * r[1][2] + a3 * r[2][2])
        return thrust, desired_rotation((a1, a2, a3), yaw), r, limited


def euler_of(m) -> Vec3:
    """ZYX Euler angles [φ, θ, ψ] of a rotation matrix."""
    return (
        math.atan2(m[2][1], m[2][2]),
        -math.asin(max(-1.0, min(1.0, m[2][0]))),
        math.atan2(m[1][0], m[0][0]),
    )


def desired_rotation(a: Vec3, yaw: float):
    """R^d (rows) with body z along `a` and the heading ψ: b₂ = b₃ × (cos ψ, sin ψ, 0)."""
    n = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    b3 = (a[0] / n, a[1] / n, a[2] / n)
    c1 = (math.cos(yaw), math.sin(yaw), 0.0)
    b2 = (b3[1] * c1[2] - b3[2] * c1[1], b3[2] * c1[0] - b3[0] * c1[2],
          b3[0] * c1[1] - b3[1] * c1[0])  # fmt: skip
    m = math.sqrt(b2[0] * b2[0] + b2[1] * b2[1] + b2[2] * b2[2])
    b2 = (b2[0] / m, b2[1] / m, b2[2] / m)
    b1 = (b2[1] * b3[2] - b2[2] * b3[1], b2[2] * b3[0] - b2[0] * b3[2],
          b2[0] * b3[1] - b2[1] * b3[0])  # fmt: skip
    return ((b1[0], b2[0], b3[0]), (b1[1], b2[1], b3[1]), (b1[2], b2[2], b3[2]))


def quaternion_of(m) -> tuple[float, float, float, float]:
    """(w, x, y, z) of a rotation matrix (Shepperd's method: the largest pivot)."""
    tr = m[0][0] + m[1][1] + m[2][2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        return (0.25 * s, (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s)
    if m[0][0] > m[1][1] and m[0][0] > m[2][2]:
        s = 2.0 * math.sqrt(1.0 + m[0][0] - m[1][1] - m[2][2])
        return ((m[2][1] - m[1][2]) / s, 0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s)
    if m[1][1] > m[2][2]:
        s = 2.0 * math.sqrt(1.0 + m[1][1] - m[0][0] - m[2][2])
        return ((m[0][2] - m[2][0]) / s, (m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s)
    s = 2.0 * math.sqrt(1.0 + m[2][2] - m[0][0] - m[1][1])
    return ((m[1][0] - m[0][1]) / s, (m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s)
