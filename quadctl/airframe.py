"""Rotor geometry → the allocation of eq. (5) and its inverse, the mixer.

The forward map takes the squared rotor speeds ωᵢ² to the wrench [u_th, τ_φ, τ_θ, τ_ψ];
a rotor at (xᵢ, yᵢ) with spin sᵢ (+1 counter-clockwise from above) contributes
b ωᵢ² · [1, yᵢ, −xᵢ] and −sᵢ k ωᵢ² of yaw. For the plus layout of Table 1 this is (5)
exactly. The matrix is built and inverted once with numpy; the per-step products are
plain float arithmetic.
"""

from __future__ import annotations

import math

import numpy as np

from quadctl.params import VehicleParams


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


class Mixer:
    """Inverts (5): wrench → motor speeds within [ω_min, ω_max], flagging saturation."""

    def __init__(self, vehicle: VehicleParams):
        inverse = np.linalg.inv(allocation_matrix(vehicle))
        self._rows = tuple(tuple(float(v) for v in row) for row in inverse)
        if any(row[0] <= 0 for row in self._rows):
            raise ValueError("rotor geometry: every rotor must share the collective thrust")
        self.omega_min = vehicle.motors.omega_min
        self.omega_max = vehicle.motors.omega_max
        self._w2_min = self.omega_min**2
        self._w2_max = self.omega_max**2
        self.saturated = False

    def squared_speeds(self, thrust: float, tx: float, ty: float, tz: float) -> list[float]:
        """ω² that produce the wrench exactly, before any limit."""
        return [r0 * thrust + r1 * tx + r2 * ty + r3 * tz for r0, r1, r2, r3 in self._rows]

    def mix(self, thrust: float, tx: float, ty: float, tz: float) -> tuple[float, ...]:
        """Motor speeds ωᵢ (rad/s) for the wrench within the motor limits.

        When the exact solution leaves [ω_min², ω_max²], attitude keeps priority over
        thrust and roll/pitch over yaw, as PX4's allocator does: the yaw torque is scaled
        down until the roll/pitch spread fits, the roll/pitch torques are scaled down if
        they alone do not fit, and the collective is then shifted into the band.
        """
        lo, hi = self._w2_min, self._w2_max
        exact = self.squared_speeds(thrust, tx, ty, tz)
        if lo <= min(exact) and max(exact) <= hi:
            self.saturated = False
            return tuple(math.sqrt(w2) for w2 in exact)
        self.saturated = True
        span = hi - lo
        roll_pitch = [r[1] * tx + r[2] * ty for r in self._rows]
        yaw = [r[3] * tz for r in self._rows]
        spread_rp = max(roll_pitch) - min(roll_pitch)
        if spread_rp > span:
            roll_pitch = [d * span / spread_rp for d in roll_pitch]
            torque = roll_pitch
        else:
            full = [a + b for a, b in zip(roll_pitch, yaw, strict=True)]
            spread = max(full) - min(full)
            # the spread is convex in the yaw scale, so this scale always fits
            k = 1.0 if spread <= span else (span - spread_rp) / (spread - spread_rp)
            torque = [a + k * b for a, b in zip(roll_pitch, yaw, strict=True)]
        # The collective may drop to make room at the top, but it is never raised above the
        # demand (nor above the motors' own floor): at low thrust the torques are scaled down
        # instead (no climb to keep attitude).
        t_high = min((hi - d) / r[0] for d, r in zip(torque, self._rows, strict=True))
        t_floor = max(lo / r[0] for r in self._rows)  # every motor at ω_min
        t = max(min(thrust, t_high), t_floor)
        floor = [r[0] * t - lo for r in self._rows]  # ≥ 0: room below each motor
        k = min([1.0] + [f / -d for f, d in zip(floor, torque, strict=True) if d < 0 and f < -d])
        return tuple(
            math.sqrt(min(hi, max(lo, r[0] * t + k * d)))
            for d, r in zip(torque, self._rows, strict=True)
        )
