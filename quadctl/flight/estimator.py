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

import collections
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
        self._p = [0.0, 0.0, 0.0]
        self._v = [0.0, 0.0, 0.0]
        self._t: float | None = None

    def reset(self, state: VehicleState) -> None:
        self._p = list(state.position)
        self._v = list(state.velocity)
        self._t = None

    def step(self, measured: VehicleState, acceleration: Vec3) -> VehicleState:
        """The estimate at `measured.t`, predicted from the last one with `acceleration`
        (world frame, m/s², held over the elapsed time), then corrected."""
        dt = elapsed(measured.t, self._t, self.period)
        self._t = measured.t
        k = min(1.0, dt / self.time_constant)
        p, v, a = self._p, self._v, acceleration
        pm, vm = measured.position, measured.velocity
        for i in range(3):
            pi = p[i] + v[i] * dt + 0.5 * a[i] * dt * dt
            vi = v[i] + a[i] * dt
            p[i] = pi + k * (pm[i] - pi)
            v[i] = vi + k * (vm[i] - vi)
        return measured._replace(position=(p[0], p[1], p[2]), velocity=(v[0], v[1], v[2]))


#: An accelerometer reading exactly zero on this many states in a row while the thrust
#: commanded gives at least `_THRUST_G` g is absent: only free fall reads zero.
_ZERO_STATES = 3
_THRUST_G = 0.3
#: Over `_WINDOW_S` the velocity measured must change as the accelerometer says, to within
#: `_RESIDUAL_G` g on average (the quantisation of cm/s over the window is 0.01 g); a
#: larger residual on every state for `_PERSIST_S` is an implausible accelerometer.
_WINDOW_S = 0.1
_RESIDUAL_G = 0.3
_PERSIST_S = 0.1


class AccelerometerCheck:
    """Watches the accelerometer against the thrust commanded and the velocity measured;
    `check` returns the reason once it is found absent or implausible, else None."""

    def __init__(self, gravity: float):
        self.gravity = gravity
        self.reset()

    def reset(self) -> None:
        self._zeros = 0
        self._history: collections.deque[tuple[float, Vec3, Vec3]] = collections.deque()
        self._integral = [0.0, 0.0, 0.0]
        self._last: tuple[float, Vec3] | None = None  # (t, acceleration) of the last state
        self._bad_since: float | None = None

    def check(
        self, t: float, velocity: Vec3, specific_force: Vec3, acceleration: Vec3, thrust: float
    ) -> str | None:
        """One measured state: its velocity, accelerometer reading (body) and the world
        acceleration it gives, and the thrust acceleration u_th/m commanded since the last."""
        if specific_force == (0.0, 0.0, 0.0) and thrust >= _THRUST_G * self.gravity:
            self._zeros += 1
            if self._zeros >= _ZERO_STATES:
                return (
                    f"the accelerometer reads 0 while the thrust commanded gives "
                    f"{thrust / self.gravity:.2f} g: there is none"
                )
        else:
            self._zeros = 0
        if self._last is not None:  # ∫a dt with the acceleration of the interval's start
            t0, a0 = self._last
            dt = t - t0
            for i in range(3):
                self._integral[i] += a0[i] * dt
        self._last = (t, acceleration)
        history = self._history
        history.append((t, velocity, tuple(self._integral)))
        while len(history) > 1 and t - history[1][0] >= _WINDOW_S:
            history.popleft()
        t0, v0, i0 = history[0]
        span = t - t0
        if span < _WINDOW_S:
            return None
        residual = math.sqrt(
            sum(((velocity[i] - v0[i]) - (self._integral[i] - i0[i])) ** 2 for i in range(3))
        )
        if residual / span <= _RESIDUAL_G * self.gravity:
            self._bad_since = None
            return None
        if self._bad_since is None:
            self._bad_since = t
        if t - self._bad_since < _PERSIST_S:
            return None
        return (
            f"the accelerometer disagrees with the measured velocity by "
            f"{residual / span / self.gravity:.2f} g over {span:.2f} s: implausible"
        )
