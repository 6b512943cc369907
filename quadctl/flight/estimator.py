"""Position and velocity from quantised measurements: a complementary filter.

Over MAVLink the controller sees position in degE7 (1.1 cm north, 0.75 cm east here) and
millimetres, velocity in cm/s. Fed straight into the outer loop (α₁ = 36, α₂ = 12), each
quantisation step is a step in Ê, hence in η^d, and the command filter turns it into a
spike of η̈^d and torque: over MAVLink the motors sat at a limit 6.8 s of scenario I's
30 s, against 0.9 s offline. The filter predicts with the measured specific force,

    a = R(η) f − g z₃,   p̂ ← p̂ + v̂ dt + ½ a dt²,   v̂ ← v̂ + a dt,

and pulls the prediction towards the measurements with time constant T:
p̂ ← p̂ + (dt/T)(p − p̂), v̂ ← v̂ + (dt/T)(v − v̂). The accelerometer carries the fast part
(no lag), the quantised measurements the slow part (no drift). Attitude and body rates
arrive as floats and pass through unchanged.
"""

from __future__ import annotations

from quadctl.state import Vec3, VehicleState, rotation


class StateEstimator:
    """reset(state) at the first measurement, then step(state, specific_force) per state."""

    def __init__(self, dt: float, time_constant: float, gravity: float):
        if time_constant <= 0:
            raise ValueError("time_constant must be > 0")
        self.dt, self.gravity = dt, gravity
        self._k = min(1.0, dt / time_constant)
        self._p = [0.0, 0.0, 0.0]
        self._v = [0.0, 0.0, 0.0]
        self._a: Vec3 = (0.0, 0.0, 0.0)

    def reset(self, state: VehicleState) -> None:
        self._p = list(state.position)
        self._v = list(state.velocity)
        self._a = (0.0, 0.0, 0.0)

    def step(self, measured: VehicleState, specific_force: Vec3) -> VehicleState:
        """The estimate at `measured.t`; `specific_force` (body FLU, m/s²) of the same
        message predicts the next step."""
        dt, k = self.dt, self._k
        p, v, a = self._p, self._v, self._a
        pm, vm = measured.position, measured.velocity
        for i in range(3):
            pi = p[i] + v[i] * dt + 0.5 * a[i] * dt * dt
            vi = v[i] + a[i] * dt
            p[i] = pi + k * (pm[i] - pi)
            v[i] = vi + k * (vm[i] - vi)
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation(measured.attitude)
        fx, fy, fz = specific_force
        # a = R(η) f − g z₃
        self._a = (
            r00 * fx + r01 * fy + r02 * fz,
            r10 * fx + r11 * fy + r12 * fz,
            r20 * fx + r21 * fy + r22 * fz - self.gravity,
        )
        return measured._replace(position=(p[0], p[1], p[2]), velocity=(v[0], v[1], v[2]))
