"""Position and velocity from quantised measurements: a complementary filter, and a check
that the accelerometer feeding it is there and telling the truth.

Over MAVLink the controller sees position in degE7 (1.1 cm north, 0.75 cm east here) and
millimetres, velocity in cm/s. Fed straight into the outer loop (α₁ = 36, α₂ = 12), each
quantisation step is a step in Ê, hence in η^d, and the command filter turns it into a
spike of η̈^d and torque: over MAVLink the motors sat at a limit 6.8 s of scenario I's
30 s, against 0.9 s offline. The filter predicts over the time elapsed since the last
measurement (dt, from the time stamps) with an acceleration a,

    p̂ ← p̂ + v̂ dt + ½ a dt²,   v̂ ← v̂ + a dt,

and pulls the prediction towards the measurements with time constant T:
p̂ ← p̂ + (dt/T)(p − p̂), v̂ ← v̂ + (dt/T)(v − v̂). The acceleration carries the fast part
(no lag), the quantised measurements the slow part (no drift). It comes from the
accelerometer, a = R(η) f − g z₃ (`accelerometer_acceleration`), or, for a plant without
one, from the model and the thrust commanded (the flight computer chooses; SPEC §7).
Attitude and body rates arrive as floats and pass through unchanged.
"""

from __future__ import annotations

import math

from quadctl.state import Vec3, VehicleState, elapsed, rotation

ESTIMATOR_SOURCES = ("auto", "accelerometer", "model")


def accelerometer_acceleration(attitude: Vec3, specific_force: Vec3, gravity: float) -> Vec3:
    """World acceleration a = R(η) f − g z₃ from the body specific force f (FLU, m/s²)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation(attitude)
    fx, fy, fz = specific_force
    return (
        r00 * fx + r01 * fy + r02 * fz,
        r10 * fx + r11 * fy + r12 * fz,
        r20 * fx + r21 * fy + r22 * fz - gravity,
    )


class StateEstimator:
    """reset(state) at the first measurement, then step(state, a) per state in time order."""

    def __init__(self, period: float, time_constant: float):
        if time_constant <= 0:
            raise ValueError("time_constant must be > 0")
        self.period, self.time_constant = period, time_constant
        self._p: Vec3 = (0.0, 0.0, 0.0)
        self._v: Vec3 = (0.0, 0.0, 0.0)
        self._t: float | None = None
        self.innovation: Vec3 = (0.0, 0.0, 0.0)  # v − v_predicted at the last step

    def reset(self, state: VehicleState) -> None:
        """Start at `state`: a step at its own time then returns it unchanged."""
        self._p = state.position
        self._v = state.velocity
        self._t = state.t
        self.innovation = (0.0, 0.0, 0.0)

    def step(self, measured: VehicleState, acceleration: Vec3) -> VehicleState:
        """The estimate at `measured.t`, predicted from the last one with `acceleration`
        (world frame, m/s², held over the elapsed time), then corrected."""
        dt = elapsed(measured.t, self._t, self.period)
        self._t = measured.t
        k = min(1.0, dt / self.time_constant)
        (px, py, pz), (vx, vy, vz), (ax, ay, az) = self._p, self._v, acceleration
        (mx, my, mz), (nx, ny, nz) = measured.position, measured.velocity
        h = 0.5 * dt * dt
        px, py, pz = px + vx * dt + ax * h, py + vy * dt + ay * h, pz + vz * dt + az * h
        vx, vy, vz = vx + ax * dt, vy + ay * dt, vz + az * dt
        dx, dy, dz = nx - vx, ny - vy, nz - vz  # the innovation: measured − predicted
        self.innovation = (dx, dy, dz)
        p = self._p = (px + k * (mx - px), py + k * (my - py), pz + k * (mz - pz))
        v = self._v = (vx + k * dx, vy + k * dy, vz + k * dz)
        return VehicleState(measured.t, p, v, measured.attitude, measured.rates)


#: An accelerometer reading exactly zero on this many states in a row while the thrust
#: commanded gives at least `_THRUST_G` g is absent: only free fall reads zero.
_ZERO_STATES = 3
_THRUST_G = 0.3
#: An accelerometer off by b makes the filter's velocity innovation settle at −b T (T its
#: time constant): its mean over each `_WINDOW_S` must stay under `_RESIDUAL_G` g × T
#: (quantisation to cm/s gives about 0.01 g); `_BAD_WINDOWS` windows in a row over it is
#: an implausible accelerometer.
_WINDOW_S = 0.1
_RESIDUAL_G = 0.3
_BAD_WINDOWS = 2


class AccelerometerCheck:
    """Watches the accelerometer against the thrust commanded and the velocity measured.
    Per state: `reads_zero(thrust)` when all three axes read exactly 0, and
    `consistent(t, innovation)` with the estimator's velocity innovation; each returns the
    reason once the accelerometer is found absent or implausible, else None."""

    def __init__(self, gravity: float, time_constant: float):
        self.gravity, self.time_constant = gravity, time_constant
        self.reset()

    def reset(self) -> None:
        self._zeros = 0
        self._sum = [0.0, 0.0, 0.0]
        self._n = 0
        self._window_start: float | None = None
        self._bad = 0

    def reads_zero(self, thrust: float | None) -> str | None:
        """This state's accelerometer read (0, 0, 0) (thrust: u_th/m commanded since the last
        state) or not (None). Absent after `_ZERO_STATES` zeros in a row under real thrust."""
        if thrust is None or thrust < _THRUST_G * self.gravity:
            self._zeros = 0
            return None
        self._zeros += 1
        if self._zeros < _ZERO_STATES:
            return None
        return (
            f"the accelerometer reads 0 while the thrust commanded gives "
            f"{thrust / self.gravity:.2f} g: there is none"
        )

    def consistent(self, t: float, innovation: Vec3) -> str | None:
        """The estimator's velocity innovation (measured − predicted) at a state at t."""
        s = self._sum
        s[0] += innovation[0]
        s[1] += innovation[1]
        s[2] += innovation[2]
        self._n += 1
        start = self._window_start
        if start is None:
            self._window_start = t
            return None
        if t - start < _WINDOW_S:
            return None
        n = self._n
        bias = math.sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]) / n / self.time_constant
        self._sum, self._n, self._window_start = [0.0, 0.0, 0.0], 0, t
        if bias <= _RESIDUAL_G * self.gravity:
            self._bad = 0
            return None
        self._bad += 1
        if self._bad < _BAD_WINDOWS:
            return None
        return (
            f"the accelerometer disagrees with the measured velocity by {bias / self.gravity:.2f}"
            f" g: implausible"
        )
