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

import numpy as np
from numba import float64, njit, types, void

from quadctl.control.numeric import elapsed, elapsed_since, py_min, rotation
from quadctl.model.dynamics import acceleration
from quadctl.state import Vec3, VehicleState

_F3 = types.UniTuple(float64, 3)
_F6 = types.UniTuple(float64, 6)

# The estimate's explicit state, float64[E_SIZE]: p̂, v̂, the time of the last step (and
# whether there is one), the last velocity innovation.
E_P = 0
E_V = 3
E_T = 6
E_HAS_T = 7
E_INNOVATION = 8
E_SIZE = 11


@njit(_F3(_F3, _F3, float64), cache=True)
def accelerometer_acceleration(attitude, specific_force, gravity):
    """World acceleration a = R(η) f − g z₃ from the body specific force f (FLU, m/s²)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation(attitude)
    fx, fy, fz = specific_force
    return (
        r00 * fx + r01 * fy + r02 * fz,
        r10 * fx + r11 * fy + r12 * fz,
        r20 * fx + r21 * fy + r22 * fz - gravity,
    )


@njit(_F6(float64[::1], float64, _F3, _F3, _F3, float64, float64), cache=True)
def estimator_step(E, t, position, velocity, acceleration, period, time_constant):
    """One step of the complementary filter on its state E (in place) for a measurement
    (position, velocity) at t: predicted over the elapsed time with `acceleration` (world
    frame, held), then pulled towards the measurement by dt/T. Returns (p̂, v̂)."""
    dt = elapsed_since(t, E[E_HAS_T], E[E_T], period)
    E[E_T], E[E_HAS_T] = t, 1.0
    k = py_min(1.0, dt / time_constant)
    h = 0.5 * dt * dt
    for i in range(3):
        p = E[E_P + i] + E[E_V + i] * dt + acceleration[i] * h
        v = E[E_V + i] + acceleration[i] * dt
        innovation = velocity[i] - v  # measured − predicted
        E[E_INNOVATION + i] = innovation
        E[E_P + i] = p + k * (position[i] - p)
        E[E_V + i] = v + k * innovation
    return (E[0], E[1], E[2], E[3], E[4], E[5])


class StateEstimator:
    """reset(state) at the first measurement, then step(state, a) per state in time order
    (the shell of `estimator_step`)."""

    def __init__(self, period: float, time_constant: float):
        if time_constant <= 0:
            raise ValueError("time_constant must be > 0")
        self.period, self.time_constant = period, time_constant
        self._E = np.zeros(E_SIZE)

    @property
    def state_array(self) -> np.ndarray:
        """The filter's explicit state (E_* layout), for `measure_step`."""
        return self._E

    @property
    def innovation(self) -> Vec3:
        """v − v_predicted at the last step."""
        i = self._E[E_INNOVATION : E_INNOVATION + 3].tolist()
        return (i[0], i[1], i[2])

    def reset(self, state: VehicleState) -> None:
        """Start at `state`: a step at its own time then returns it unchanged."""
        E = self._E
        E[E_P : E_P + 3] = state.position
        E[E_V : E_V + 3] = state.velocity
        E[E_T], E[E_HAS_T] = state.t, 1.0
        E[E_INNOVATION : E_INNOVATION + 3] = 0.0

    def step(self, measured: VehicleState, acceleration: Vec3) -> VehicleState:
        """The estimate at `measured.t`, predicted from the last one with `acceleration`
        (world frame, m/s², held over the elapsed time), then corrected."""
        px, py, pz, vx, vy, vz = estimator_step(
            self._E,
            measured.t,
            measured.position,
            measured.velocity,
            acceleration,
            self.period,
            self.time_constant,
        )
        p, v = (px, py, pz), (vx, vy, vz)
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


# The check's explicit state, float64[C_SIZE]: zero readings in a row, the innovation's sum
# over the window and its count, the window's start (and whether it has one), bad windows in
# a row.
C_ZEROS = 0
C_SUM = 1
C_N = 4
C_START = 5
C_HAS_START = 6
C_BAD = 7
C_SIZE = 8


@njit(float64(float64[::1], float64, _F3, float64, float64), cache=True)
def innovation_bias(C, t, innovation, gravity, time_constant):
    """The check's step on its state C (in place) for the velocity innovation at a state at
    t: the accelerometer's bias implied by the innovation's mean, |mean| / T, once a
    `_WINDOW_S` window closes, and that bias if it is the `_BAD_WINDOWS`-th window in a row
    over `_RESIDUAL_G` g; else −1 (nothing to say)."""
    for i in range(3):
        C[C_SUM + i] += innovation[i]
    C[C_N] += 1.0
    if C[C_HAS_START] == 0.0:
        C[C_START], C[C_HAS_START] = t, 1.0
        return -1.0
    if t - C[C_START] < _WINDOW_S:
        return -1.0
    sx, sy, sz = C[C_SUM], C[C_SUM + 1], C[C_SUM + 2]
    bias = math.sqrt(sx * sx + sy * sy + sz * sz) / C[C_N] / time_constant
    C[C_SUM : C_SUM + 3] = 0.0
    C[C_N], C[C_START] = 0.0, t
    if bias <= _RESIDUAL_G * gravity:
        C[C_BAD] = 0.0
        return -1.0
    C[C_BAD] += 1.0
    return bias if C[C_BAD] >= _BAD_WINDOWS else -1.0


# The frame of `measure_step`, float64[M_SIZE]: what the flight computer packs for each
# state (`M_PACKED` values from 0), then what the kernel gives back.
M_T = 0  # the state: t, position, velocity, attitude, rates (ENU/FLU, SI)
M_POSITION = 1
M_VELOCITY = 4
M_ATTITUDE = 7
M_RATES = 10
M_FORCE = 13  # its accelerometer reading, body FLU
M_LAST_ACCEL = 16  # the world acceleration the previous state's reading gave
M_OMEGA = 19  # the motor command in force at the previous state
M_T_LAST = 23  # the previous state's time
M_CHECK = 24  # 1.0: the accelerometer check runs
M_DISTURBANCE = 25  # 1.0: the disturbance beyond the model is estimated (real time)
M_D = 26  # that disturbance: in, and out updated
M_PACKED = 29
M_BIAS = 29  # out: the check's bias (`innovation_bias`), −1 when it has nothing to say
M_ACCEL = 30  # out: this reading's world acceleration
M_ESTIMATE = 33  # out: p̂, v̂
M_SIZE = 39
# its constants, float64[K_SIZE]
K_GRAVITY = 0
K_PERIOD = 1
K_TIME_CONSTANT = 2
K_DISTURBANCE_TIME_CONSTANT = 3
K_SIZE = 4


@njit(void(float64[::1], float64[::1], float64[::1], float64[::1], float64[::1]), cache=True)
def measure_step(M, K, E, C, P):
    """A measured state with its accelerometer after the previous one, in one call: the
    reading's world acceleration (`accelerometer_acceleration`); the check on the last
    innovation (`innovation_bias`, the reading not zero), and if it finds the
    accelerometer implausible nothing more; the filter's step (`estimator_step`) with the
    previous reading's acceleration; and in real time the disturbance beyond the model,
    low-passed: d += k (a − v̇_model − d), v̇_model at the estimate under the command in
    force since the previous state (P: the packed vehicle, `Quadrotor.P`)."""
    g, period, tc = K[K_GRAVITY], K[K_PERIOD], K[K_TIME_CONSTANT]
    t = M[M_T]
    a, w = M_ATTITUDE, M_RATES
    attitude = (M[a], M[a + 1], M[a + 2])
    force = (M[M_FORCE], M[M_FORCE + 1], M[M_FORCE + 2])
    accel = accelerometer_acceleration(attitude, force, g)
    M[M_ACCEL], M[M_ACCEL + 1], M[M_ACCEL + 2] = accel
    M[M_BIAS] = -1.0
    if M[M_CHECK] != 0.0:
        C[C_ZEROS] = 0.0  # a reading not zero
        innovation = (E[E_INNOVATION], E[E_INNOVATION + 1], E[E_INNOVATION + 2])
        M[M_BIAS] = innovation_bias(C, t, innovation, g, tc)
        if M[M_BIAS] >= 0.0:
            return
    last = (M[M_LAST_ACCEL], M[M_LAST_ACCEL + 1], M[M_LAST_ACCEL + 2])
    p, v = M_POSITION, M_VELOCITY
    position, velocity = (M[p], M[p + 1], M[p + 2]), (M[v], M[v + 1], M[v + 2])
    estimate = estimator_step(E, t, position, velocity, last, period, tc)
    for i in range(6):
        M[M_ESTIMATE + i] = estimate[i]
    if M[M_DISTURBANCE] == 0.0:
        return
    x = (*attitude, M[w], M[w + 1], M[w + 2], *estimate)
    omega = (M[M_OMEGA], M[M_OMEGA + 1], M[M_OMEGA + 2], M[M_OMEGA + 3])
    model = acceleration(x, omega, P)
    k = py_min(1.0, elapsed(t, M[M_T_LAST], period) / K[K_DISTURBANCE_TIME_CONSTANT])
    for i in range(3):
        d = M[M_D + i]
        M[M_D + i] = d + k * (accel[i] - model[i] - d)


class AccelerometerCheck:
    """Watches the accelerometer against the thrust commanded and the velocity measured.
    Per state: `reads_zero(thrust)` when all three axes read exactly 0, and
    `consistent(t, innovation)` with the estimator's velocity innovation
    (`innovation_bias`); each returns the reason once the accelerometer is found absent or
    implausible, else None."""

    def __init__(self, gravity: float, time_constant: float):
        self.gravity, self.time_constant = gravity, time_constant
        self._C = np.zeros(C_SIZE)

    def reset(self) -> None:
        self._C[:] = 0.0

    def reads_zero(self, thrust: float | None) -> str | None:
        """This state's accelerometer read (0, 0, 0) (thrust: u_th/m commanded since the last
        state) or not (None). Absent after `_ZERO_STATES` zeros in a row under real thrust."""
        C = self._C
        if thrust is None or thrust < _THRUST_G * self.gravity:
            C[C_ZEROS] = 0.0
            return None
        C[C_ZEROS] += 1.0
        if C[C_ZEROS] < _ZERO_STATES:
            return None
        return (
            f"the accelerometer reads 0 while the thrust commanded gives "
            f"{thrust / self.gravity:.2f} g: there is none"
        )

    def consistent(self, t: float, innovation: Vec3) -> str | None:
        """The estimator's velocity innovation (measured − predicted) at a state at t."""
        bias = innovation_bias(self._C, t, innovation, self.gravity, self.time_constant)
        return None if bias < 0.0 else self.implausible(bias)

    def implausible(self, bias: float) -> str:
        """The reason given for an accelerometer off by `bias` (m/s²)."""
        return (
            f"the accelerometer disagrees with the measured velocity by {bias / self.gravity:.2f}"
            f" g: implausible"
        )

    @property
    def state_array(self) -> np.ndarray:
        """The check's explicit state (C_* layout), for `measure_step`."""
        return self._C
