"""What the baseline laws share: the thrust vector of a demanded acceleration (guarded,
its attitude, its collective), the desired attitude of a thrust direction and a heading,
and a rotation matrix's quaternion and Euler angles. Matrices are row tuples, as
`quadctl.state.rotation` gives R(η).

Kernels (numba nopython, float64, cached; callable from Python and from @njit code;
a matrix is a 3-tuple of row 3-tuples):

    thrust_command(a0, a1, a2, yaw, phi, theta, psi, P) -> (u_th, R^d, R, limited)
    desired_rotation(a, yaw) -> R^d                 a: 3 floats
    euler_of(m) -> (φ, θ, ψ)
    quaternion_of(m) -> (w, x, y, z)

Thrust parameters P (float64[THRUST_PARAMS_SIZE], `thrust_params`): TP_MASS m, kg;
TP_GUARD + 0..3 the guard of `quadctl.control.position` (GUARD_*).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from quadctl.control.numeric import clamp, rotation
from quadctl.control.position import (
    GUARD_MAX_ACCEL,
    GUARD_MAX_ACCEL_SQ,
    GUARD_MIN_VERTICAL,
    GUARD_SIZE,
    GUARD_TAN_TILT,
    pack_guard,
    tilt_guard,
)
from quadctl.params import VehicleParams
from quadctl.state import Vec3

TP_MASS = 0
TP_GUARD = 1
THRUST_PARAMS_SIZE = TP_GUARD + GUARD_SIZE


def thrust_params(vehicle: VehicleParams, max_tilt_deg: float, max_thrust_fraction: float):
    """P of `thrust_command` (layout TP_*)."""
    P = np.zeros(THRUST_PARAMS_SIZE)
    P[TP_MASS] = vehicle.mass
    P[TP_GUARD : TP_GUARD + GUARD_SIZE] = pack_guard(vehicle, max_tilt_deg, max_thrust_fraction)
    return P


@njit(cache=True)
def thrust_command(a0, a1, a2, yaw, phi, theta, psi, P):
    """A demanded acceleration (world, gravity included) → through `tilt_guard` → the
    collective u_th = m a · R e₃ along the current body z, R^d (`desired_rotation`) and
    R = R(φ, θ, ψ), and whether the guard limited it."""
    g = TP_GUARD
    b1, b2, b3, limited = tilt_guard(
        a0, a1, a2, P[g + GUARD_MIN_VERTICAL], P[g + GUARD_TAN_TILT], P[g + GUARD_MAX_ACCEL],
        P[g + GUARD_MAX_ACCEL_SQ],
    )  # fmt: skip
    r = rotation((phi, theta, psi))
    thrust = P[TP_MASS] * (b1 * r[0][2] + b2 * r[1][2] + b3 * r[2][2])
    return thrust, desired_rotation((b1, b2, b3), yaw), r, limited


class ThrustVector:
    """A demanded acceleration (world, gravity included) → through `tilt_guard` → the
    collective u_th = m a · R e₃ along the current body z, R^d and R, and whether the
    guard limited it. The shell of `thrust_command`."""

    def __init__(self, vehicle: VehicleParams, max_tilt_deg: float, max_thrust_fraction: float):
        self.mass = vehicle.mass
        self.P = thrust_params(vehicle, max_tilt_deg, max_thrust_fraction)

    def command(self, a, yaw: float, attitude: Vec3):
        """(u_th, R^d, R(attitude), limited) for the demand `a` and heading `yaw`."""
        return thrust_command(float(a[0]), float(a[1]), float(a[2]), float(yaw),
                              float(attitude[0]), float(attitude[1]), float(attitude[2]),
                              self.P)  # fmt: skip


@njit(cache=True)
def euler_of(m) -> Vec3:
    """ZYX Euler angles [φ, θ, ψ] of a rotation matrix."""
    return (
        math.atan2(m[2][1], m[2][2]),
        -math.asin(clamp(m[2][0], -1.0, 1.0)),
        math.atan2(m[1][0], m[0][0]),
    )


@njit(cache=True)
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


@njit(cache=True)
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
