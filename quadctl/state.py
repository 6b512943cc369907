"""The value types that flow around the control loop: the state, the reference, and what a
control law commands.

Everything here is in the world frame of SPEC §1: ENU (x east, y north, z up), body FLU,
ZYX Euler angles [roll, pitch, yaw], SI units. Vectors are plain 3-tuples of floats: the
per-step code does scalar math, where tuples beat small numpy arrays.
"""

from __future__ import annotations

import math
from typing import NamedTuple

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)
_TWO_PI = 2.0 * math.pi


def wrap_pi(angle: float) -> float:
    """An angle in radians wrapped into [−π, π); values already inside come back unchanged."""
    if -math.pi <= angle < math.pi:
        return angle
    a = math.fmod(angle + math.pi, _TWO_PI)
    if a < 0.0:
        a += _TWO_PI
    a -= math.pi
    if a >= math.pi:  # fmod/add rounding can land exactly on π
        a -= _TWO_PI
    return a


#: Time stamps on the wire are whole microseconds: two steps closer to one period than
#: this are one period apart.
_STAMP_RESOLUTION_S = 0.5e-6


def elapsed(t: float, last: float | None, period: float) -> float:
    """Seconds from the previous step (at `last`) to this one (at `t`), what every
    integrator and filter of the flight computer advances by (SPEC §7). The first step
    after a reset (`last` None) and a step one period on, to the stamp resolution, advance
    exactly `period`, so a flight without gaps integrates as with a fixed period."""
    if last is None:
        return period
    dt = t - last
    return period if abs(dt - period) < _STAMP_RESOLUTION_S else dt


Matrix3 = tuple[Vec3, Vec3, Vec3]


def rotation(attitude: Vec3) -> Matrix3:
    """R(η) of section II, body → world, as rows: R = Rz(ψ) Ry(θ) Rx(φ)."""
    phi, theta, psi = attitude
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    return (
        (cp * ct, cp * st * sf - cf * sp, cf * cp * st + sf * sp),
        (ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp),
        (-st, ct * sf, cf * ct),
    )


class VehicleState(NamedTuple):
    """Measured state X = [η, ξ, p, v] of eqs. (1) at simulation time `t`."""

    t: float
    position: Vec3  # p, m
    velocity: Vec3  # v = ṗ, m/s
    attitude: Vec3  # η = [φ, θ, ψ], rad
    rates: Vec3  # ξ = [p, q, r] body rates, rad/s


class Reference(NamedTuple):
    """Desired flat outputs at one instant: p^d, ṗ^d, p̈^d and ψ^d (Assumption 3)."""

    position: Vec3
    velocity: Vec3 = ZERO3
    acceleration: Vec3 = ZERO3
    yaw: float = 0.0


class ControlOutput(NamedTuple):
    """One control step: motor speeds and the intermediate signals worth logging, among
    them the sliding-mode internals (zero when not computed)."""

    omega: tuple[float, float, float, float]  # rad/s, motors 1..4
    thrust: float  # u_th, N (demanded)
    torque: Vec3  # τ, N m (demanded)
    eta_d: Vec3  # filtered η^d, rad
    saturated: bool  # a motor was at a limit
    surface: Vec3 = ZERO3  # s_o of (29), m/s
    rate_error: Vec3 = ZERO3  # ξ^e of (6), rad/s: the inner switching variable of (25)
    disturbance_outer: Vec3 = ZERO3  # Δf̂_o, m/s² (quadctl.control.observer)
    disturbance_inner: Vec3 = ZERO3  # Δf̂_I, rad/s²
