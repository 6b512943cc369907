"""The plant: eqs. (1)–(5) of the paper, integrated with fixed-step RK4.

State X = [φ, θ, ψ, p, q, r, x, y, z, vx, vy, vz] (ENU world, FLU body, ZYX Euler).

    η̇ = R_T(η)⁻¹ ξ                                                    (1a)
    ξ̇ = −J⁻¹(f_g + f_a + S(ξ) J ξ) + Δf_I + J⁻¹ τ                      (1b), (3a)
    f_g = S(ξ) J_r (ω₁ − ω₂ + ω₃ − ω₄) z₃,   f_a = d_η R_T(η)⁻¹ ξ      (4a), (4b)
    ṗ = v,  v̇ = −d_p v / m − g z₃ + Δf_o + R(η) (u_th / m) z₃          (1c), (1d), (3b)
    [u_th, τ] from ωᵢ² by the rotor geometry                            (5)

(1d) is written with R(η); the paper's R_T there is a slip. Motors are clipped to
[ω_min, ω_max]; the optional first-order lag ω̇ = (ω_cmd − ω)/T_m is solved exactly over
each substep, so RK4 sees the motor speed at its stage times. Disturbances are held
constant over one control period (zero-order hold). After each substep the ground plane
(`quadctl.model.ground`) takes the vehicle's weight when it stands on it. Plain float math
throughout: at this size it is several times faster than numpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from quadctl.airframe import allocation_matrix
from quadctl.model.ground import Ground
from quadctl.params import VehicleParams
from quadctl.state import ZERO3, Vec3, VehicleState

STATE_SIZE = 12


class Quadrotor:
    """Rigid-body quadrotor stepped one control period at a time: reset() / step(ω_cmd)."""

    def __init__(self, vehicle: VehicleParams, dt: float, substeps: int = 1):
        if dt <= 0 or substeps < 1:
            raise ValueError("dt must be > 0 and substeps >= 1")
        self.vehicle = vehicle
        self.dt = dt
        self.substeps = substeps
        self._h = dt / substeps
        self._alloc = tuple(tuple(float(v) for v in row) for row in allocation_matrix(vehicle))
        self._spin = tuple(float(s) for s in vehicle.rotor_spin)
        tau_m = vehicle.motors.time_constant
        self._lag_half = math.exp(-0.5 * self._h / tau_m) if tau_m > 0 else 0.0
        self.ground = Ground(vehicle, vehicle.ground)
        self.reset()

    def reset(self, x: list[float] | None = None, omega: Sequence[float] | None = None) -> None:
        """Start at state `x` (default: all zero, as in section IV) with motors at `omega`."""
        self.t = 0.0
        self.x = list(x) if x is not None else [0.0] * STATE_SIZE
        self.omega = list(omega) if omega is not None else [0.0] * 4
        self.disturbance_inner: Vec3 = ZERO3
        self.disturbance_outer: Vec3 = ZERO3
        self.ground.support = ZERO3

    def clip(self, omega_cmd) -> list[float]:
        lo, hi = self.vehicle.motors.omega_min, self.vehicle.motors.omega_max
        return [hi if w > hi else lo if w < lo else float(w) for w in omega_cmd]

    def wrench(self, omega) -> tuple[float, float, float, float, float]:
        """(u_th, τ_φ, τ_θ, τ_ψ, J_r Σ sᵢωᵢ) for rotor speeds ω, eqs. (4a) and (5)."""
        w2 = [w * w for w in omega]
        a0, a1, a2, a3 = self._alloc
        s = self._spin
        return (
            a0[0] * w2[0] + a0[1] * w2[1] + a0[2] * w2[2] + a0[3] * w2[3],
            a1[0] * w2[0] + a1[1] * w2[1] + a1[2] * w2[2] + a1[3] * w2[3],
            a2[0] * w2[0] + a2[1] * w2[1] + a2[2] * w2[2] + a2[3] * w2[3],
            a3[0] * w2[0] + a3[1] * w2[1] + a3[2] * w2[2] + a3[3] * w2[3],
            self.vehicle.rotor_inertia
            * (s[0] * omega[0] + s[1] * omega[1] + s[2] * omega[2] + s[3] * omega[3]),
        )

    def derivative(self, x, wrench, d_inner: Vec3, d_outer: Vec3) -> list[float]:
        """Ẋ of eqs. (1)–(4) for state x, wrench (u_th, τ, J_r Ω) and disturbances."""
        phi, theta, psi, p, q, r, _, _, _, vx, vy, vz = x
        u, tx, ty, tz, h = wrench
        veh = self.vehicle
        jx, jy, jz = veh.inertia
        dphi, dtheta, dpsi = veh.rotational_drag
        sphi, cphi = math.sin(phi), math.cos(phi)
        sth, cth = math.sin(theta), math.cos(theta)
        spsi, cpsi = math.sin(psi), math.cos(psi)
        # (1a): η̇ = R_T⁻¹ ξ
        qs_rc = q * sphi + r * cphi
        phi_dot = p + qs_rc * sth / cth
        theta_dot = q * cphi - r * sphi
        psi_dot = qs_rc / cth
        # (1b), (3a), (4): J ξ̇ = τ − S(ξ)J_r Ω z₃ − d_η η̇ − ξ × Jξ, plus Δf_I
        p_dot = (tx - q * h - dphi * phi_dot - (jz - jy) * q * r) / jx + d_inner[0]
        q_dot = (ty + p * h - dtheta * theta_dot - (jx - jz) * r * p) / jy + d_inner[1]
        r_dot = (tz - dpsi * psi_dot - (jy - jx) * p * q) / jz + d_inner[2]
        # (1d), (3b): thrust along the body z axis R(η) z₃
        m = veh.mass
        um = u / m
        dx, dy, dz = veh.translational_drag
        ax = um * (cphi * sth * cpsi + sphi * spsi) - dx * vx / m + d_outer[0]
        ay = um * (cphi * sth * spsi - sphi * cpsi) - dy * vy / m + d_outer[1]
        az = um * (cphi * cth) - veh.gravity - dz * vz / m + d_outer[2]
        return [phi_dot, theta_dot, psi_dot, p_dot, q_dot, r_dot, vx, vy, vz, ax, ay, az]

    def _motor_speeds_at(self, omega0, target, decay: float) -> list[float]:
        return [c + (w - c) * decay for w, c in zip(omega0, target, strict=True)]

    def step(self, omega_cmd, d_inner: Vec3 = ZERO3, d_outer: Vec3 = ZERO3) -> None:
        """Advance one control period under motor command ω_cmd and disturbances."""
        target = self.clip(omega_cmd)
        self.disturbance_inner, self.disturbance_outer = d_inner, d_outer
        h = self._h
        half = 0.5 * h
        x = self.x
        lag = self._lag_half
        f = self.derivative
        omega = target if lag == 0.0 else self.omega
        w_start = w_mid = w_end = self.wrench(target)
        for _ in range(self.substeps):
            if lag != 0.0:
                omega_mid = self._motor_speeds_at(omega, target, lag)
                omega_end = self._motor_speeds_at(omega, target, lag * lag)
                w_start, w_mid, w_end = (
                    self.wrench(omega),
                    self.wrench(omega_mid),
                    self.wrench(omega_end),
                )
                omega = omega_end
            k1 = f(x, w_start, d_inner, d_outer)
            k2 = f([a + half * b for a, b in zip(x, k1, strict=True)], w_mid, d_inner, d_outer)
            k3 = f([a + half * b for a, b in zip(x, k2, strict=True)], w_mid, d_inner, d_outer)
            k4 = f([a + h * b for a, b in zip(x, k3, strict=True)], w_end, d_inner, d_outer)
            sixth = h / 6.0
            x = [
                a + sixth * (b1 + 2.0 * (b2 + b3) + b4)
                for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)
            ]
            self.ground.contact(x, w_end[0], h)
        self.omega = omega
        self.x = x
        self.t += self.dt

    def wrench_of(self, omega_cmd) -> tuple[float, float, float, float, float]:
        """The wrench of a motor command, clipped to the motor limits as `step` does."""
        return self.wrench(self.clip(omega_cmd))

    def state(self) -> VehicleState:
        x = self.x
        return VehicleState(
            self.t, (x[6], x[7], x[8]), (x[9], x[10], x[11]), (x[0], x[1], x[2]), (x[3], x[4], x[5])
        )


def state_vector(s: VehicleState) -> list[float]:
    """X = [φ, θ, ψ, p, q, r, x, y, z, vx, vy, vz] of a VehicleState (`Quadrotor.state`'s
    inverse)."""
    return [*s.attitude, *s.rates, *s.position, *s.velocity]
