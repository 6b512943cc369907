"""Rotor geometry → the allocation of eq. (5) and its inverse, the mixer.

The forward map takes the squared rotor speeds ωᵢ² to the wrench [u_th, τ_φ, τ_θ, τ_ψ];
a rotor at (xᵢ, yᵢ) with spin sᵢ (+1 counter-clockwise from above) contributes
b ωᵢ² · [1, yᵢ, −xᵢ] and −sᵢ k ωᵢ² of yaw. For the plus layout of Table 1 this is (5)
exactly. The matrix is built and inverted once with numpy (`mixer_params` packs the
inverse); the per-step products are compiled kernels (numba nopython, float64, no
fastmath, cached; callable from Python and from @njit code):

    squared_speeds(thrust, tx, ty, tz, P) -> (ω₁², ω₂², ω₃², ω₄²)
    mix(thrust, tx, ty, tz, P) -> (ω₁, ω₂, ω₃, ω₄, saturated)

Mixer parameters P (float64[MIXER_PARAMS_SIZE], `mixer_params`):

    MP_ROWS + 4 i + j   the inverse allocation matrix A⁻¹, row-major: ωᵢ² = row i · wrench
    MP_W2_MIN           ω_min**2        MP_W2_MAX    ω_max**2 (Python's power)
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from quadctl.params import VehicleParams

MP_ROWS = 0
MP_W2_MIN = 16
MP_W2_MAX = 17
MIXER_PARAMS_SIZE = 18


def allocation_matrix(vehicle: VehicleParams) -> np.ndarray:
    """4×4 matrix A with [u_th, τ_φ, τ_θ, τ_ψ] = A · [ω₁², …, ω₄²]."""
    b, k, arm = vehicle.thrust_coefficient, vehicle.drag_coefficient, vehicle.arm_length
    columns = []
    for angle_deg, spin in zip(vehicle.rotor_angles_deg, vehicle.rotor_spin, strict=True):
        angle = math.radians(angle_deg)
        x, y = round(arm * math.cos(angle), 12), round(arm * math.sin(angle), 12)
        columns.append((b, b * y, -b * x, -spin * k))
    a = np.array(columns, dtype=float).T
    if abs(np.linalg.det(a)) < 1e-30:
        raise ValueError("rotor geometry gives a singular allocation matrix")
    return a


def mixer_params(vehicle: VehicleParams) -> np.ndarray:
    """P of the mixer kernels for `vehicle` (layout MP_*)."""
    inverse = np.linalg.inv(allocation_matrix(vehicle))
    if any(row[0] <= 0 for row in inverse):
        raise ValueError("rotor geometry: every rotor must share the collective thrust")
    P = np.zeros(MIXER_PARAMS_SIZE)
    P[MP_ROWS : MP_ROWS + 16] = inverse.ravel()
    P[MP_W2_MIN] = vehicle.motors.omega_min**2
    P[MP_W2_MAX] = vehicle.motors.omega_max**2
    return P


@njit(cache=True)
def _row(P, i, thrust, tx, ty, tz):
    r = MP_ROWS + 4 * i
    return P[r] * thrust + P[r + 1] * tx + P[r + 2] * ty + P[r + 3] * tz


@njit(cache=True)
def squared_speeds(thrust, tx, ty, tz, P):
    """ω² that produce the wrench exactly, before any limit: the inverse of (5)."""
    return (_row(P, 0, thrust, tx, ty, tz), _row(P, 1, thrust, tx, ty, tz),
            _row(P, 2, thrust, tx, ty, tz), _row(P, 3, thrust, tx, ty, tz))  # fmt: skip


@njit(cache=True)
def _min4(v):  # Python's min of four: the first unless a later one is smaller
    m = v[0]
    for i in range(1, 4):
        if v[i] < m:
            m = v[i]
    return m


@njit(cache=True)
def _max4(v):  # Python's max of four
    m = v[0]
    for i in range(1, 4):
        if v[i] > m:
            m = v[i]
    return m


@njit(cache=True)
def mix(thrust, tx, ty, tz, P):
    """Motor speeds ωᵢ (rad/s) for the wrench within the motor limits, and whether a
    limit was met.

    When the exact solution leaves [ω_min², ω_max²], attitude keeps priority over
    thrust and roll/pitch over yaw, as PX4's allocator does: the yaw torque is scaled
    down until the roll/pitch spread fits, the roll/pitch torques are scaled down if
    they alone do not fit, and the collective is then shifted into the band.
    """
    lo, hi = P[MP_W2_MIN], P[MP_W2_MAX]
    exact = squared_speeds(thrust, tx, ty, tz, P)
    if lo <= _min4(exact) and _max4(exact) <= hi:
        return (math.sqrt(exact[0]), math.sqrt(exact[1]), math.sqrt(exact[2]),
                math.sqrt(exact[3]), False)  # fmt: skip
    span = hi - lo
    rp = (_roll_pitch(P, 0, tx, ty), _roll_pitch(P, 1, tx, ty), _roll_pitch(P, 2, tx, ty),
          _roll_pitch(P, 3, tx, ty))  # fmt: skip
    yaw = (P[MP_ROWS + 3] * tz, P[MP_ROWS + 7] * tz, P[MP_ROWS + 11] * tz, P[MP_ROWS + 15] * tz)
    spread_rp = _max4(rp) - _min4(rp)
    if spread_rp > span:
        torque = (rp[0] * span / spread_rp, rp[1] * span / spread_rp, rp[2] * span / spread_rp,
                  rp[3] * span / spread_rp)  # fmt: skip
    else:
        full = (rp[0] + yaw[0], rp[1] + yaw[1], rp[2] + yaw[2], rp[3] + yaw[3])
        spread = _max4(full) - _min4(full)
        # the spread is convex in the yaw scale, so this scale always fits
        k = 1.0 if spread <= span else (span - spread_rp) / (spread - spread_rp)
        torque = (rp[0] + k * yaw[0], rp[1] + k * yaw[1], rp[2] + k * yaw[2], rp[3] + k * yaw[3])
    # The collective may drop to make room at the top, but it is never raised above the
    # demand (nor above the motors' own floor): at low thrust the torques are scaled down
    # instead (no climb to keep attitude).
    t_high = (hi - torque[0]) / P[MP_ROWS]
    t_floor = lo / P[MP_ROWS]  # every motor at ω_min
    for i in range(1, 4):  # Python's min and max: the first unless a later one is beyond
        r0 = P[MP_ROWS + 4 * i]
        v = (hi - torque[i]) / r0
        if v < t_high:
            t_high = v
        v = lo / r0
        if v > t_floor:
            t_floor = v
    t = t_high if t_high < thrust else thrust
    if t_floor > t:
        t = t_floor
    k = 1.0
    for i in range(4):
        f = P[MP_ROWS + 4 * i] * t - lo  # ≥ 0: room below each motor
        d = torque[i]
        if d < 0.0 and f < -d:
            v = f / -d
            if v < k:
                k = v
    w = (
        _limited(P, 0, t, k, torque[0], lo, hi),
        _limited(P, 1, t, k, torque[1], lo, hi),
        _limited(P, 2, t, k, torque[2], lo, hi),
        _limited(P, 3, t, k, torque[3], lo, hi),
    )
    return w[0], w[1], w[2], w[3], True


@njit(cache=True)
def _roll_pitch(P, i, tx, ty):
    r = MP_ROWS + 4 * i
    return P[r + 1] * tx + P[r + 2] * ty


@njit(cache=True)
def _limited(P, i, t, k, d, lo, hi):
    """ωᵢ of the shifted collective t and the scaled torque k d, within the motor band:
    sqrt(min(hi, max(lo, ·))) with Python's min and max."""
    w2 = P[MP_ROWS + 4 * i] * t + k * d
    w2 = w2 if w2 > lo else lo
    return math.sqrt(w2 if w2 < hi else hi)


class Mixer:
    """Inverts (5): wrench → motor speeds within [ω_min, ω_max], flagging saturation. The
    shell of `mix`; `P` may be a view into a law's parameters. `saturated` is that of the
    last `mix` through this shell (a law's kernel step reports its own in its output)."""

    def __init__(self, vehicle: VehicleParams, P: np.ndarray | None = None):
        self.P = np.zeros(MIXER_PARAMS_SIZE) if P is None else P
        self.P[:] = mixer_params(vehicle)
        self.omega_min = vehicle.motors.omega_min
        self.omega_max = vehicle.motors.omega_max
        self.saturated = False

    def squared_speeds(self, thrust: float, tx: float, ty: float, tz: float) -> list[float]:
        """ω² that produce the wrench exactly, before any limit."""
        return list(squared_speeds(float(thrust), float(tx), float(ty), float(tz), self.P))

    def mix(self, thrust: float, tx: float, ty: float, tz: float) -> tuple[float, ...]:
        """Motor speeds ωᵢ (rad/s) for the wrench within the motor limits (`mix`)."""
        w0, w1, w2, w3, self.saturated = mix(float(thrust), float(tx), float(ty), float(tz), self.P)
        return (w0, w1, w2, w3)
