"""The ground plane (SPEC §7): contact of the vehicle's legs with z = height.

Applied to the state after each integration substep (`quadctl.model.dynamics.Quadrotor`), as a
projection: below the plane the vehicle is put back on it, and a downward velocity is
removed (an inelastic touchdown: no bounce). While the thrust does not carry the weight
the ground does: the normal force N = m (g − thrust along z), Coulomb friction μN slows or
stops the horizontal motion, and the vehicle settles level on its legs (roll, pitch and
all rates decay with `level_time`). At rest with the motors off or idle this is a quiet
equilibrium: every step returns the same state. `support` is the acceleration the ground
gave over the substep (world frame), which the accelerometer feels.
"""

from __future__ import annotations

import math

from quadctl.params import GroundParams, VehicleParams
from quadctl.state import ZERO3, Vec3


class Ground:
    """`contact(x, thrust, dt)` → the state after contact, in place; `support` after it."""

    def __init__(self, vehicle: VehicleParams, params: GroundParams):
        self.params, self.mass, self.gravity = params, vehicle.mass, vehicle.gravity
        self.support: Vec3 = ZERO3

    def contact(self, x: list[float], thrust: float, dt: float) -> None:
        """x = [φ, θ, ψ, p, q, r, x, y, z, vx, vy, vz] after a free substep of `dt` under
        collective `thrust` (N)."""
        p = self.params
        if not p.enabled or x[8] > p.height:
            self.support = ZERO3
            return
        vz_free = x[11]
        x[8] = p.height
        if x[11] < 0.0:
            x[11] = 0.0
        lift = thrust / self.mass * math.cos(x[0]) * math.cos(x[1])
        normal = max(0.0, self.gravity - lift)  # what the ground carries, per unit mass
        ax = ay = 0.0
        if normal > 0.0:
            vx, vy = x[9], x[10]
            speed = math.hypot(vx, vy)
            slowing = p.friction * normal * dt
            scale = 0.0 if speed <= slowing else 1.0 - slowing / speed
            x[9], x[10] = vx * scale, vy * scale
            ax, ay = (x[9] - vx) / dt, (x[10] - vy) / dt
            decay = math.exp(-dt / p.level_time)
            for i in (0, 1, 3, 4, 5):  # roll, pitch and the body rates
                x[i] *= decay
        self.support = (ax, ay, (x[11] - vz_free) / dt)
