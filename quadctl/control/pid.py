"""A PX4-style cascade: position P → velocity PID → thrust vector (tilt-limited) →
quaternion attitude P → body-rate PID with feed-forward, after PX4's mc_pos_control,
mc_att_control and mc_rate_control.

    v^sp = K_p (p^d − p) + v^d,  ‖v^sp_xy‖ ≤ v_xy,max, |v^sp_z| ≤ v_z,max
    a^sp = K_vp e_v + K_vi ∫e_v − K_vd v̇ + p̈^d,  e_v = v^sp − v     (∫ held while limited)
    a = a^sp + g e₃ → tilt and thrust guard → b₃^d;  u_th = m a · R e₃
    R^d from b₃^d and ψ^d;  q_e = quat(Rᵀ R^d);  ω^sp = 2 K_att sign(q_e,w) q_e,xyz
    τ = J (K_rp e_ω + K_ri ∫e_ω − K_rd ω̇ + K_ff ω^sp),  e_ω = ω^sp − ω

PX4's defaults (MPC_XY_P 0.95, MPC_Z_P 1.0, MPC_XY_VEL_P/I/D_ACC 1.8/0.4/0.2,
MPC_Z_VEL_P/I_ACC 4/2, MC_ROLL/PITCH_P 6.5, MC_YAW_P 2.8, MPC_XY_VEL_MAX 12 m/s) are made
for gentler paths: on the paper's 14 m/s spiral the speed limit alone leaves it metres
behind, and with it raised they lag 0.42 m RMS. The shipped gains
(quadctl/data/gains_pid.toml) keep the structure and scale the loops' bandwidths to this
0.47 kg airframe and path, the same tilt guard as the tuned BSMC; PX4's rate gains act on
normalised torque, so those here are angular accelerations per rate error. Derivatives are
of the measurement (no kick on a reference step), low-passed; integrators advance by the
time elapsed between states and are clamped. Differences from PX4 left out: its yaw
weighting in the attitude error and its thrust curve.

Kernels (numba nopython, float64, cached; callable from Python and from @njit code), over
the vectors of `quadctl.control.vectors`:

    pid_reset(S) -> None
    pid_step(state_vec, ref_vec, S, G, out) -> None
    pid_frame(frame) -> None, pid_frame_reset(frame) -> None     on a `Frame`

Parameters G (float64[PID_PARAMS_SIZE], `pid_params`, packed once from `PidGains` and the
vehicle):

    KP_POSITION_P + 0..2    K_p, 1/s            KP_MAX_SPEED_XY, KP_MAX_SPEED_Z   m/s
    KP_VELOCITY_P/I/D + 0..2   K_vp, K_vi, K_vd  KP_VELOCITY_LIMIT   ∫e_v clamp, m/s
    KP_ATTITUDE_P + 0..2    K_att, 1/s
    KP_RATE_P/I/D/FF + 0..2    K_rp, K_ri, K_rd, K_ff                KP_RATE_LIMIT  rad/s
    KP_DERIVATIVE_TC        the derivatives' low-pass time constant, s
    KP_PERIOD               1/control_rate, s     KP_GRAVITY   g     KP_J + 0..2  J, kg m²
    KP_THRUST + ..          geometry.THRUST_PARAMS_SIZE (geometry.TP_*: m and the guard)
    KP_MIXER + ..           airframe.MIXER_PARAMS_SIZE (airframe.MP_*)

State S (float64[PID_STATE_SIZE], zero at reset):

    KS_VELOCITY_INTEGRAL + 0..2   ∫e_v        KS_RATE_INTEGRAL + 0..2   ∫e_ω
    KS_ACCELERATION + 0..2        v̇, low-passed      KS_ANGULAR_ACCELERATION + 0..2   ω̇
    KS_LIMITED                    1.0 when the guard limited the last demand
    KS_HAS_LAST, KS_LAST_T        a last state since reset, and its time
    KS_LAST_VELOCITY + 0..2, KS_LAST_RATES + 0..2   its v and ω
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import float64, njit, void

from quadctl.airframe import MIXER_PARAMS_SIZE, Mixer, mix, mixer_params
from quadctl.control.geometry import (
    THRUST_PARAMS_SIZE,
    ThrustVector,
    euler_of,
    quaternion_of,
    thrust_command,
    thrust_params,
)
from quadctl.control.numeric import clamp, elapsed_since, hypot
from quadctl.control.vectors import (
    F_LAW,
    F_OUT,
    F_REF,
    F_STATE,
    O_ETA_D,
    O_OMEGA,
    O_SATURATED,
    O_THRUST,
    O_TORQUE,
    OUT_SIZE,
    R_ACC,
    R_POS,
    R_VEL,
    R_YAW,
    X_ATT,
    X_POS,
    X_RATES,
    X_T,
    X_VEL,
    Frame,
    FramedLaw,
    entry_point,
)
from quadctl.params import NON_NEGATIVE, POSITIVE, Vec3, VehicleParams
from quadctl.state import ControlOutput, Reference, VehicleState

NAME = "pid"


@dataclass(frozen=True)
class PidGains:
    position_p: Vec3 = field(default=(3.0, 3.0, 3.0), metadata=POSITIVE)  # 1/s
    max_speed_xy: float = field(default=20.0, metadata=POSITIVE)  # m/s
    max_speed_z: float = field(default=3.0, metadata=POSITIVE)  # m/s
    velocity_p: Vec3 = field(default=(8.0, 8.0, 8.0), metadata=NON_NEGATIVE)  # 1/s
    velocity_i: Vec3 = field(default=(4.0, 4.0, 4.0), metadata=NON_NEGATIVE)  # 1/s²
    velocity_d: Vec3 = field(default=(0.2, 0.2, 0.0), metadata=NON_NEGATIVE)  # 1
    velocity_integral_limit: float = field(default=5.0, metadata=POSITIVE)  # m/s
    attitude_p: Vec3 = field(default=(15.0, 15.0, 5.0), metadata=POSITIVE)  # 1/s
    rate_p: Vec3 = field(default=(60.0, 60.0, 20.0), metadata=NON_NEGATIVE)  # 1/s
    rate_i: Vec3 = field(default=(10.0, 10.0, 5.0), metadata=NON_NEGATIVE)  # 1/s²
    rate_d: Vec3 = field(default=(0.3, 0.3, 0.0), metadata=NON_NEGATIVE)  # 1
    rate_ff: Vec3 = field(default=(0.0, 0.0, 0.0), metadata=NON_NEGATIVE)  # 1/s
    rate_integral_limit: float = field(default=2.0, metadata=POSITIVE)  # rad/s
    derivative_time_constant: float = field(default=0.01, metadata=POSITIVE)  # s
    max_tilt_deg: float = field(default=65.0, metadata=POSITIVE)
    max_thrust_fraction: float = field(default=1.0, metadata=POSITIVE)
    control_rate: float = field(default=500.0, metadata=POSITIVE)


GAINS = PidGains

KP_POSITION_P = 0
KP_MAX_SPEED_XY = 3
KP_MAX_SPEED_Z = 4
KP_VELOCITY_P = 5
KP_VELOCITY_I = 8
KP_VELOCITY_D = 11
KP_VELOCITY_LIMIT = 14
KP_ATTITUDE_P = 15
KP_RATE_P = 18
KP_RATE_I = 21
KP_RATE_D = 24
KP_RATE_FF = 27
KP_RATE_LIMIT = 30
KP_DERIVATIVE_TC = 31
KP_PERIOD = 32
KP_GRAVITY = 33
KP_J = 34
KP_THRUST = 37
KP_MIXER = KP_THRUST + THRUST_PARAMS_SIZE
PID_PARAMS_SIZE = KP_MIXER + MIXER_PARAMS_SIZE

KS_VELOCITY_INTEGRAL = 0
KS_RATE_INTEGRAL = 3
KS_ACCELERATION = 6
KS_ANGULAR_ACCELERATION = 9
KS_LIMITED = 12
KS_HAS_LAST = 13
KS_LAST_T = 14
KS_LAST_VELOCITY = 15
KS_LAST_RATES = 18
PID_STATE_SIZE = 21

_G = F_LAW + PID_STATE_SIZE  # where the parameters start in a frame


def pid_params(vehicle: VehicleParams, gains: PidGains) -> np.ndarray:
    """G of the PID kernels (layout KP_*)."""
    G = np.zeros(PID_PARAMS_SIZE)
    G[KP_POSITION_P : KP_POSITION_P + 3] = gains.position_p
    G[KP_MAX_SPEED_XY], G[KP_MAX_SPEED_Z] = gains.max_speed_xy, gains.max_speed_z
    G[KP_VELOCITY_P : KP_VELOCITY_P + 3] = gains.velocity_p
    G[KP_VELOCITY_I : KP_VELOCITY_I + 3] = gains.velocity_i
    G[KP_VELOCITY_D : KP_VELOCITY_D + 3] = gains.velocity_d
    G[KP_VELOCITY_LIMIT] = gains.velocity_integral_limit
    G[KP_ATTITUDE_P : KP_ATTITUDE_P + 3] = gains.attitude_p
    G[KP_RATE_P : KP_RATE_P + 3] = gains.rate_p
    G[KP_RATE_I : KP_RATE_I + 3] = gains.rate_i
    G[KP_RATE_D : KP_RATE_D + 3] = gains.rate_d
    G[KP_RATE_FF : KP_RATE_FF + 3] = gains.rate_ff
    G[KP_RATE_LIMIT] = gains.rate_integral_limit
    G[KP_DERIVATIVE_TC] = gains.derivative_time_constant
    G[KP_PERIOD] = 1.0 / gains.control_rate
    G[KP_GRAVITY] = vehicle.gravity
    G[KP_J : KP_J + 3] = vehicle.inertia
    G[KP_THRUST:KP_MIXER] = thrust_params(vehicle, gains.max_tilt_deg, gains.max_thrust_fraction)
    G[KP_MIXER:] = mixer_params(vehicle)
    return G


@njit(cache=True)
def pid_reset(S):
    """Integrators, derivatives and the last state cleared."""
    for i in range(PID_STATE_SIZE):
        S[i] = 0.0


@njit(cache=True)
def pid_step(state_vec, ref_vec, S, G, out):
    """One step of the cascade of the module docstring into `out` (vectors.O_*; the sliding
    fields zero)."""
    t = state_vec[X_T]
    has_last = S[KS_HAS_LAST] != 0.0
    dt = elapsed_since(t, S[KS_HAS_LAST], S[KS_LAST_T], G[KP_PERIOD])
    k = dt / G[KP_DERIVATIVE_TC]
    k = k if k < 1.0 else 1.0  # Python's min(1.0, ·)
    if has_last and dt > 0.0:  # the measurement's derivatives, low-passed
        for i in range(3):
            acc = (state_vec[X_VEL + i] - S[KS_LAST_VELOCITY + i]) / dt
            S[KS_ACCELERATION + i] += k * (acc - S[KS_ACCELERATION + i])
            ang = (state_vec[X_RATES + i] - S[KS_LAST_RATES + i]) / dt
            S[KS_ANGULAR_ACCELERATION + i] += k * (ang - S[KS_ANGULAR_ACCELERATION + i])
    S[KS_HAS_LAST] = 1.0
    S[KS_LAST_T] = t
    for i in range(3):
        S[KS_LAST_VELOCITY + i] = state_vec[X_VEL + i]
        S[KS_LAST_RATES + i] = state_vec[X_RATES + i]
    # position P with velocity feed-forward, speed-limited
    pp = KP_POSITION_P
    v0 = G[pp] * (ref_vec[R_POS] - state_vec[X_POS]) + ref_vec[R_VEL]
    v1 = G[pp + 1] * (ref_vec[R_POS + 1] - state_vec[X_POS + 1]) + ref_vec[R_VEL + 1]
    v2 = G[pp + 2] * (ref_vec[R_POS + 2] - state_vec[X_POS + 2]) + ref_vec[R_VEL + 2]
    horizontal = hypot(v0, v1)
    vmax = G[KP_MAX_SPEED_XY]
    if horizontal > vmax:
        v0, v1 = v0 * vmax / horizontal, v1 * vmax / horizontal
    v2 = clamp(v2, -G[KP_MAX_SPEED_Z], G[KP_MAX_SPEED_Z])
    v_sp = (v0, v1, v2)
    # velocity PID with acceleration feed-forward; the integral held while limited
    lim = G[KP_VELOCITY_LIMIT]
    limited = S[KS_LIMITED] != 0.0
    a0 = _velocity_pid(0, v_sp[0], limited, dt, lim, state_vec, ref_vec, S, G)
    a1 = _velocity_pid(1, v_sp[1], limited, dt, lim, state_vec, ref_vec, S, G)
    a2 = _velocity_pid(2, v_sp[2], limited, dt, lim, state_vec, ref_vec, S, G)
    a2 += G[KP_GRAVITY]
    thrust, rd, r, limited = thrust_command(
        a0, a1, a2, ref_vec[R_YAW], state_vec[X_ATT], state_vec[X_ATT + 1],
        state_vec[X_ATT + 2], G[KP_THRUST:KP_MIXER],
    )  # fmt: skip
    S[KS_LIMITED] = 1.0 if limited else 0.0
    # attitude P on the quaternion of Rᵀ R^d (body frame)
    e = (_column_dot(r, rd, 0), _column_dot(r, rd, 1), _column_dot(r, rd, 2))
    w, x, y, z = quaternion_of(e)
    sign = 1.0 if w >= 0.0 else -1.0
    ap = KP_ATTITUDE_P
    rate_sp = (2.0 * G[ap] * sign * x, 2.0 * G[ap + 1] * sign * y, 2.0 * G[ap + 2] * sign * z)
    # rate PID with feed-forward
    rlim = G[KP_RATE_LIMIT]
    alpha0 = _rate_pid(0, rate_sp[0], dt, rlim, state_vec, S, G)
    alpha1 = _rate_pid(1, rate_sp[1], dt, rlim, state_vec, S, G)
    alpha2 = _rate_pid(2, rate_sp[2], dt, rlim, state_vec, S, G)
    tx, ty, tz = G[KP_J] * alpha0, G[KP_J + 1] * alpha1, G[KP_J + 2] * alpha2
    w0, w1, w2, w3, saturated = mix(thrust, tx, ty, tz, G[KP_MIXER:])
    roll_d, pitch_d, _ = euler_of(rd)
    for i in range(OUT_SIZE):
        out[i] = 0.0
    out[O_OMEGA], out[O_OMEGA + 1], out[O_OMEGA + 2], out[O_OMEGA + 3] = w0, w1, w2, w3
    out[O_THRUST] = thrust
    out[O_TORQUE], out[O_TORQUE + 1], out[O_TORQUE + 2] = tx, ty, tz
    out[O_ETA_D], out[O_ETA_D + 1], out[O_ETA_D + 2] = roll_d, pitch_d, ref_vec[R_YAW]
    out[O_SATURATED] = 1.0 if saturated else 0.0


@njit(cache=True)
def _column_dot(r, rd, i):
    """Row i of Rᵀ R^d, each entry summed as Python's sum() does (from 0)."""
    return (
        0.0 + r[0][i] * rd[0][0] + r[1][i] * rd[1][0] + r[2][i] * rd[2][0],
        0.0 + r[0][i] * rd[0][1] + r[1][i] * rd[1][1] + r[2][i] * rd[2][1],
        0.0 + r[0][i] * rd[0][2] + r[1][i] * rd[1][2] + r[2][i] * rd[2][2],
    )


@njit(cache=True)
def _velocity_pid(i, v_sp, limited, dt, lim, state_vec, ref_vec, S, G):
    """Axis i of the velocity PID: a = K_vp e + K_vi ∫e − K_vd v̇ + p̈^d, ∫e into S."""
    e = v_sp - state_vec[X_VEL + i]
    if not limited:
        S[KS_VELOCITY_INTEGRAL + i] = clamp(S[KS_VELOCITY_INTEGRAL + i] + e * dt, -lim, lim)
    return (G[KP_VELOCITY_P + i] * e + G[KP_VELOCITY_I + i] * S[KS_VELOCITY_INTEGRAL + i]
            - G[KP_VELOCITY_D + i] * S[KS_ACCELERATION + i] + ref_vec[R_ACC + i])  # fmt: skip


@njit(cache=True)
def _rate_pid(i, rate_sp, dt, rlim, state_vec, S, G):
    """Axis i of the rate PID: α = K_rp e + K_ri ∫e − K_rd ω̇ + K_ff ω^sp, ∫e into S."""
    e_w = rate_sp - state_vec[X_RATES + i]
    S[KS_RATE_INTEGRAL + i] = clamp(S[KS_RATE_INTEGRAL + i] + e_w * dt, -rlim, rlim)
    return (
        G[KP_RATE_P + i] * e_w
        + G[KP_RATE_I + i] * S[KS_RATE_INTEGRAL + i]
        - G[KP_RATE_D + i] * S[KS_ANGULAR_ACCELERATION + i]
        + G[KP_RATE_FF + i] * rate_sp
    )


_FRAME = void(float64[::1])  # the shells' entry points: typed, so compiled at import


@njit(_FRAME, cache=True)
def pid_frame(frame):
    """`pid_step` on a frame [state_vec | ref_vec | out | S | G] (vectors.F_*)."""
    pid_step(frame[F_STATE:F_REF], frame[F_REF:F_OUT], frame[F_LAW:_G], frame[_G:],
             frame[F_OUT:F_LAW])  # fmt: skip


@njit(_FRAME, cache=True)
def pid_frame_reset(frame):
    """`pid_reset` on a frame."""
    pid_reset(frame[F_LAW:_G])


class PidController(FramedLaw):
    """reset(state, ref), step(state, ref) → ControlOutput. The shell of `pid_step`."""

    def __init__(self, vehicle: VehicleParams, gains: PidGains):
        self.vehicle, self.gains = vehicle, gains
        self.dt = 1.0 / gains.control_rate
        f = Frame(PID_STATE_SIZE, pid_params(vehicle, gains))
        self._use_frame(f, pid_frame)
        self._reset = entry_point(pid_frame_reset)
        self.mixer = Mixer(vehicle, f.params[KP_MIXER:])
        self.thrust_vector = ThrustVector(vehicle, gains.max_tilt_deg, gains.max_thrust_fraction)
        self.reset_integrators()

    def reset_integrators(self) -> None:
        self._reset(self._array)

    @property
    def velocity_integral(self) -> np.ndarray:
        return self.frame.law_state[KS_VELOCITY_INTEGRAL : KS_VELOCITY_INTEGRAL + 3]

    @property
    def rate_integral(self) -> np.ndarray:
        return self.frame.law_state[KS_RATE_INTEGRAL : KS_RATE_INTEGRAL + 3]

    @property
    def acceleration(self) -> np.ndarray:
        """v̇, low-passed."""
        return self.frame.law_state[KS_ACCELERATION : KS_ACCELERATION + 3]

    @property
    def angular_acceleration(self) -> np.ndarray:
        """ω̇, low-passed."""
        return self.frame.law_state[KS_ANGULAR_ACCELERATION : KS_ANGULAR_ACCELERATION + 3]

    @property
    def limited(self) -> bool:
        return bool(self.frame.law_state[KS_LIMITED])

    def reset(self, state: VehicleState, ref: Reference) -> None:
        self.reset_integrators()

    def sliding(self, out: ControlOutput) -> None:
        """No sliding variables."""
        return None

    # step(state, ref) -> ControlOutput: FramedLaw.step, `pid_step` on the frame


LAW = PidController
