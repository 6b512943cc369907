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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from quadctl.airframe import Mixer
from quadctl.control.geometry import ThrustVector, euler_of, quaternion_of
from quadctl.params import NON_NEGATIVE, POSITIVE, Vec3, VehicleParams
from quadctl.state import ControlOutput, Reference, VehicleState, elapsed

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


class PidController:
    """reset(state, ref), step(state, ref) → ControlOutput."""

    def __init__(self, vehicle: VehicleParams, gains: PidGains):
        self.vehicle, self.gains = vehicle, gains
        self.dt = 1.0 / gains.control_rate
        self.mixer = Mixer(vehicle)
        self.thrust_vector = ThrustVector(vehicle, gains.max_tilt_deg, gains.max_thrust_fraction)
        self.reset_integrators()

    def reset_integrators(self) -> None:
        self.velocity_integral = [0.0, 0.0, 0.0]
        self.rate_integral = [0.0, 0.0, 0.0]
        self.acceleration = [0.0, 0.0, 0.0]  # v̇, low-passed
        self.angular_acceleration = [0.0, 0.0, 0.0]  # ω̇, low-passed
        self.limited = False
        self._last: VehicleState | None = None

    def reset(self, state: VehicleState, ref: Reference) -> None:
        self.reset_integrators()

    def sliding(self, out: ControlOutput) -> None:
        """No sliding variables."""
        return None

    def step(self, state: VehicleState, ref: Reference) -> ControlOutput:
        g, veh = self.gains, self.vehicle
        last = self._last
        dt = elapsed(state.t, None if last is None else last.t, self.dt)
        self._last = state
        k = min(1.0, dt / g.derivative_time_constant)
        if last is not None and dt > 0.0:  # the measurement's derivatives, low-passed
            for i in range(3):
                acc = (state.velocity[i] - last.velocity[i]) / dt
                self.acceleration[i] += k * (acc - self.acceleration[i])
                ang = (state.rates[i] - last.rates[i]) / dt
                self.angular_acceleration[i] += k * (ang - self.angular_acceleration[i])
        # position P with velocity feed-forward, speed-limited
        v_sp = [g.position_p[i] * (ref.position[i] - state.position[i]) + ref.velocity[i]
                for i in range(3)]  # fmt: skip
        horizontal = math.hypot(v_sp[0], v_sp[1])
        if horizontal > g.max_speed_xy:
            v_sp[0], v_sp[1] = (v_sp[0] * g.max_speed_xy / horizontal,
                                v_sp[1] * g.max_speed_xy / horizontal)  # fmt: skip
        v_sp[2] = max(-g.max_speed_z, min(g.max_speed_z, v_sp[2]))
        # velocity PID with acceleration feed-forward; the integral held while limited
        lim = g.velocity_integral_limit
        a = [0.0, 0.0, 0.0]
        for i in range(3):
            e = v_sp[i] - state.velocity[i]
            if not self.limited:
                self.velocity_integral[i] = max(-lim, min(lim, self.velocity_integral[i] + e * dt))
            a[i] = (g.velocity_p[i] * e + g.velocity_i[i] * self.velocity_integral[i]
                    - g.velocity_d[i] * self.acceleration[i] + ref.acceleration[i])  # fmt: skip
        a[2] += veh.gravity
        thrust, rd, r, self.limited = self.thrust_vector.command(a, ref.yaw, state.attitude)
        # attitude P on the quaternion of Rᵀ R^d (body frame)
        e = [[sum(r[k][i] * rd[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
        w, x, y, z = quaternion_of(e)
        sign = 1.0 if w >= 0.0 else -1.0
        rate_sp = (2.0 * g.attitude_p[0] * sign * x, 2.0 * g.attitude_p[1] * sign * y,
                   2.0 * g.attitude_p[2] * sign * z)  # fmt: skip
        # rate PID with feed-forward
        rlim = g.rate_integral_limit
        alpha = [0.0, 0.0, 0.0]
        for i in range(3):
            e_w = rate_sp[i] - state.rates[i]
            self.rate_integral[i] = max(-rlim, min(rlim, self.rate_integral[i] + e_w * dt))
            alpha[i] = (
                g.rate_p[i] * e_w
                + g.rate_i[i] * self.rate_integral[i]
                - g.rate_d[i] * self.angular_acceleration[i]
                + g.rate_ff[i] * rate_sp[i]
            )
        jx, jy, jz = veh.inertia
        torque = (jx * alpha[0], jy * alpha[1], jz * alpha[2])
        omega = self.mixer.mix(thrust, *torque)
        roll_d, pitch_d, _ = euler_of(rd)
        return ControlOutput(
            omega, thrust, torque, (roll_d, pitch_d, ref.yaw), self.mixer.saturated
        )


LAW = PidController
