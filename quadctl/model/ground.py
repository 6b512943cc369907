"""The ground plane (SPEC §7): contact of the vehicle's legs with z = height.

Applied to the state after each integration substep (`quadctl.model.dynamics.step`), as a
projection: below the plane the vehicle is put back on it, and a downward velocity is
removed (an inelastic touchdown: no bounce). While the thrust does not carry the weight
the ground does: the normal force N = m (g − thrust along z), Coulomb friction μN slows or
stops the horizontal motion, and the vehicle settles level on its legs (roll, pitch and
all rates decay with `level_time`). At rest with the motors off or idle this is a quiet
equilibrium: every step returns the same state. `support` is the acceleration the ground
gave over the substep (world frame), which the accelerometer feels.

The contact is one compiled kernel (numba nopython, float64, cached), callable from Python
and from other ``@njit`` code:

    pack_ground(vehicle, params=None) -> G               plain Python, once: float64[G_SIZE]
    ground_contact(x, thrust, h, G, support) -> None     x: float64[12] in place, support:
                                                         float64[3] out

`Ground` is its thin Python shell, for the list states of the Python callers.

Packed ground parameters G (float64[G_SIZE]), by index constant:

    G_ENABLED     1.0 with a ground, 0.0 without (GroundParams.enabled)
    G_HEIGHT      world z of the plane, m
    G_FRICTION    Coulomb friction coefficient μ
    G_LEVEL_TIME  time constant of settling level on the legs, s
    G_MASS        vehicle mass m, kg
    G_GRAVITY     gravity g, m/s²
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from quadctl.params import GroundParams, VehicleParams
from quadctl.state import Vec3

G_ENABLED = 0
G_HEIGHT = 1
G_FRICTION = 2
G_LEVEL_TIME = 3
G_MASS = 4
G_GRAVITY = 5
G_SIZE = 6


def pack_ground(vehicle: VehicleParams, params: GroundParams | None = None) -> np.ndarray:
    """The ground parameters of `ground_contact` (layout: G_* of the module docstring);
    `params` defaults to the vehicle's own `vehicle.ground`."""
    p = vehicle.ground if params is None else params
    G = np.zeros(G_SIZE)
    G[G_ENABLED] = 1.0 if p.enabled else 0.0
    G[G_HEIGHT] = p.height
    G[G_FRICTION] = p.friction
    G[G_LEVEL_TIME] = p.level_time
    G[G_MASS] = vehicle.mass
    G[G_GRAVITY] = vehicle.gravity
    return G


@njit(cache=True)
def ground_contact(x, thrust, h, G, support):
    """Contact with the plane after a free substep of `h` seconds: x = [φ, θ, ψ, p, q, r,
    x, y, z, vx, vy, vz] (float64[12], changed in place) under collective `thrust` (N);
    `support` (float64[3]) gets the world-frame acceleration the ground gave, zero when
    the vehicle is above the plane or there is no ground.

        z ← height, vz ← max(vz, 0)                                  (no penetration, no bounce)
        N/m = max(0, g − (u_th/m) cos φ cos θ)                       (what the ground carries)
        |v_xy| ← max(0, |v_xy| − μ (N/m) h)                          (Coulomb friction)
        φ, θ, p, q, r ← · exp(−h / level_time)     while N > 0       (settling level)
    """
    if G[G_ENABLED] == 0.0 or x[8] > G[G_HEIGHT]:
        support[0] = 0.0
        support[1] = 0.0
        support[2] = 0.0
        return
    vz_free = x[11]
    x[8] = G[G_HEIGHT]
    if x[11] < 0.0:
        x[11] = 0.0
    lift = thrust / G[G_MASS] * math.cos(x[0]) * math.cos(x[1])
    carried = G[G_GRAVITY] - lift
    normal = carried if carried > 0.0 else 0.0  # what the ground carries, per unit mass
    ax = 0.0
    ay = 0.0
    if normal > 0.0:
        vx = x[9]
        vy = x[10]
        speed = math.hypot(vx, vy)
        slowing = G[G_FRICTION] * normal * h
        scale = 0.0 if speed <= slowing else 1.0 - slowing / speed
        x[9] = vx * scale
        x[10] = vy * scale
        ax = (x[9] - vx) / h
        ay = (x[10] - vy) / h
        decay = math.exp(-h / G[G_LEVEL_TIME])
        for i in (0, 1, 3, 4, 5):  # roll, pitch and the body rates
            x[i] *= decay
    support[0] = ax
    support[1] = ay
    support[2] = (x[11] - vz_free) / h


class Ground:
    """`contact(x, thrust, dt)` → the state after contact, in place; `support` after it.

    The Python shell of `ground_contact`: `G` holds the packed parameters, `support` reads
    (a tuple) and writes the float64[3] the kernel fills, which may be a view a caller
    shares (`quadctl.model.dynamics.Quadrotor` passes part of its state buffer)."""

    def __init__(
        self, vehicle: VehicleParams, params: GroundParams, support: np.ndarray | None = None
    ):
        self.params, self.mass, self.gravity = params, vehicle.mass, vehicle.gravity
        self.G = pack_ground(vehicle, params)
        self._support = np.zeros(3) if support is None else support
        self._support[:] = 0.0

    @property
    def support(self) -> Vec3:
        s = self._support.tolist()
        return (s[0], s[1], s[2])

    @support.setter
    def support(self, value: Vec3) -> None:
        self._support[:] = value

    def contact(self, x, thrust: float, dt: float) -> None:
        """x = [φ, θ, ψ, p, q, r, x, y, z, vx, vy, vz] after a free substep of `dt` under
        collective `thrust` (N): a list (or a float64 array), changed in place."""
        if isinstance(x, np.ndarray) and x.dtype == np.float64 and x.flags.c_contiguous:
            ground_contact(x, float(thrust), float(dt), self.G, self._support)
            return
        a = np.array(x, dtype=np.float64)
        ground_contact(a, float(thrust), float(dt), self.G, self._support)
        x[:] = a.tolist()
