"""Geometric tracking on SE(3): Lee, Leok and McClamroch (CDC 2010), as RotorPy flies it.

With e₃ = z up (ENU), R = R(η) body → world, Ω the body rates:

    e_x = p − p^d,  e_v = v − v^d
    F^d = m (−k_x e_x − k_v e_v + g e₃ + p̈^d)                   (Lee (12), guarded)
    b₃^d = F^d/‖F^d‖,  b₁^c = (cos ψ^d, sin ψ^d, 0)
    b₂^d = b₃^d × b₁^c / ‖·‖,  R^d = [b₂^d × b₃^d, b₂^d, b₃^d]
    f = F^d · R e₃                                              (Lee (15))
    e_R = ½ (R^dᵀ R − Rᵀ R^d)^∨,  e_Ω = Ω − Rᵀ R^d Ω^d
    M = J (−k_R e_R − k_Ω e_Ω) + Ω × J Ω                        (Lee (16), Ω^d = 0)

The reference carries no jerk, so Ω^d = 0 (its yaw rate aside, which is small on every
path flown here); F^d goes through the same tilt and thrust guard as the other laws
(`quadctl.control.geometry.ThrustVector`), the motors through the same mixer. Gains are
accelerations per error (k_x in 1/s², k_v, k_Ω in 1/s, k_R in 1/s²): scaled by m and J.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from quadctl.airframe import Mixer
from quadctl.control.geometry import ThrustVector, euler_of
from quadctl.params import POSITIVE, VehicleParams
from quadctl.state import ControlOutput, Reference, VehicleState

NAME = "se3"


@dataclass(frozen=True)
class Se3Gains:
    """Lee et al.'s four gains (as accelerations), the guard and the rate."""

    k_x: float = field(default=36.0, metadata=POSITIVE)  # 1/s², position
    k_v: float = field(default=12.0, metadata=POSITIVE)  # 1/s, velocity
    k_R: float = field(default=400.0, metadata=POSITIVE)  # 1/s², attitude
    k_Omega: float = field(default=40.0, metadata=POSITIVE)  # 1/s, body rates
    max_tilt_deg: float = field(default=65.0, metadata=POSITIVE)
    max_thrust_fraction: float = field(default=1.0, metadata=POSITIVE)
    control_rate: float = field(default=500.0, metadata=POSITIVE)


GAINS = Se3Gains


class Se3Controller:
    """reset(state, ref), step(state, ref) → ControlOutput."""

    def __init__(self, vehicle: VehicleParams, gains: Se3Gains):
        self.vehicle, self.gains = vehicle, gains
        self.dt = 1.0 / gains.control_rate
        self.mixer = Mixer(vehicle)
        self.thrust_vector = ThrustVector(vehicle, gains.max_tilt_deg, gains.max_thrust_fraction)

    def reset(self, state: VehicleState, ref: Reference) -> None:
        """Nothing to integrate: the law is static."""

    def sliding(self, out: ControlOutput) -> None:
        """No sliding variables."""
        return None

    def step(self, state: VehicleState, ref: Reference) -> ControlOutput:
        g, veh = self.gains, self.vehicle
        p, v, pd, vd, ad = (
            state.position,
            state.velocity,
            ref.position,
            ref.velocity,
            ref.acceleration,
        )
        a = [-g.k_x * (p[i] - pd[i]) - g.k_v * (v[i] - vd[i]) + ad[i] for i in range(3)]
        a[2] += veh.gravity
        thrust, rd, r, _ = self.thrust_vector.command(a, ref.yaw, state.attitude)  # F^d · R e₃
        # e_R = ½ vee(R_dᵀ R − Rᵀ R_d): the skew part of E = R_dᵀ R
        e = [[sum(rd[k][i] * r[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
        e_r = (0.5 * (e[2][1] - e[1][2]), 0.5 * (e[0][2] - e[2][0]), 0.5 * (e[1][0] - e[0][1]))
        jx, jy, jz = veh.inertia
        wx, wy, wz = state.rates
        torque = (
            jx * (-g.k_R * e_r[0] - g.k_Omega * wx) + (jz - jy) * wy * wz,
            jy * (-g.k_R * e_r[1] - g.k_Omega * wy) + (jx - jz) * wz * wx,
            jz * (-g.k_R * e_r[2] - g.k_Omega * wz) + (jy - jx) * wx * wy,
        )
        omega = self.mixer.mix(thrust, *torque)
        return ControlOutput(omega, thrust, torque, euler_of(rd), self.mixer.saturated)


LAW = Se3Controller
