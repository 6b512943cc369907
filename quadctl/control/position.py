"""Outer loop: integral sliding mode position control, paper eqs. (28)–(35).

    p^e = p^d − p,  v^e = v^d − v
    s_o = α₁ ∫p^e + α₂ p^e + v^e                                        (29)
    E   = α₁ p^e + α₂ v^e + p̈^d + g z₃ − f₂(v),  f₂(v) = −d_p v / m        (31)
    Ê   = E + β_o Sgn(s_o)                                              (33)
    φ^d = asin((ε₁ s_ψ − ε₂ c_ψ)/‖Ê‖),  θ^d = atan2(ε₁ c_ψ + ε₂ s_ψ, ε₃)   (34)
    u_T = (R(η^d) z₃)ᵀ Ê,  u_th = m u_T                                 (35)

Implementation choices (README, "Controller"):
- ∫p^e starts where s_o(0) = 0, i.e. ∫p^e(0) = −(α₂ p^e(0) + v^e(0))/α₁: the classical
  integral sliding mode start, with no reaching phase. Anti-windup: while the guard below
  limits the demand or ‖p^e‖ exceeds integral_band, ∫p^e is held on s_o = 0 the same
  way (the sliding condition cannot be kept then, so it restarts bumplessly when it
  can); each axis is also clamped to ±integral_limit.
- Tilt and thrust guard: ε₃ is kept in [0.1 g, a_max] (the vehicle never asks to fly
  upside down), with a_max = max_thrust_fraction · 4bω_max²/m; the horizontal part of Ê
  is then scaled into the cone of half-angle max_tilt around z₃ and into ‖Ê‖ ≤ a_max,
  so vertical thrust has priority over horizontal, as in PX4's position controller.
"""

from __future__ import annotations

import math

from quadctl.control.switching import sgn
from quadctl.params import Gains, VehicleParams
from quadctl.state import Reference, VehicleState


def tilt_guard(
    e1: float, e2: float, e3: float, min_vertical: float, tan_tilt: float, max_accel: float
) -> tuple[float, float, float, bool]:
    """A demanded acceleration (world, gravity included) kept flyable: vertical part in
    [min_vertical, max_accel], the horizontal part scaled into the tilt cone and into
    ‖a‖ ≤ max_accel — vertical first, as PX4's position controller; and whether it had to
    be. Every law of `quadctl.control` asks its thrust vector through it."""
    limited = False
    if e3 < min_vertical:
        e3, limited = min_vertical, True
    horizontal = math.hypot(e1, e2)
    cone = e3 * tan_tilt
    if e3 > max_accel:
        e3, limited = max_accel, True
    cone = min(cone, math.sqrt(max(0.0, max_accel**2 - e3 * e3)))
    if horizontal > cone:
        e1, e2, limited = e1 * cone / horizontal, e2 * cone / horizontal, True
    return e1, e2, e3, limited


class PositionController:
    """ISMC: (state, reference) → desired roll, pitch, yaw and total thrust u_th."""

    def __init__(self, vehicle: VehicleParams, gains: Gains):
        self.vehicle = vehicle
        self._drag = tuple(d / vehicle.mass for d in vehicle.translational_drag)
        self._min_vertical = 0.1 * vehicle.gravity
        self._use(gains)
        self.integral = [0.0, 0.0, 0.0]
        self.surface = (0.0, 0.0, 0.0)
        self.limited = False

    def _use(self, gains: Gains) -> None:
        self.gains = gains
        self._tan_tilt = math.tan(math.radians(gains.max_tilt_deg))
        self._band2 = gains.integral_band**2
        v = self.vehicle
        self._max_accel = gains.max_thrust_fraction * v.max_thrust / v.mass

    def set_gains(self, gains: Gains, state: VehicleState, ref: Reference) -> None:
        """New gains from the next step on, bumplessly: ∫p^e is moved so that s_o (29) keeps
        its value at `state`, `ref` under the new α₁, α₂."""
        old = self.gains
        for i in range(3):
            pe = ref.position[i] - state.position[i]
            ve = ref.velocity[i] - state.velocity[i]
            s = old.alpha1 * self.integral[i] + old.alpha2 * pe + ve
            self.integral[i] = (s - gains.alpha2 * pe - ve) / gains.alpha1
        self._use(gains)

    def reset(self, state: VehicleState, ref: Reference) -> None:
        """Start ∫p^e on the sliding surface s_o = 0 for the current errors."""
        a1, a2 = self.gains.alpha1, self.gains.alpha2
        lim = self.gains.integral_limit
        self.integral = [
            max(-lim, min(lim, -(a2 * (pd - p) + (vd - v)) / a1))
            for pd, p, vd, v in zip(
                ref.position, state.position, ref.velocity, state.velocity, strict=True
            )
        ]

    def step(
        self, state: VehicleState, ref: Reference, dt: float
    ) -> tuple[float, float, float, float]:
        """φ^d, θ^d, ψ^d, u_th; ∫p^e advances by `dt`, the time since the last step."""
        g = self.gains
        a1, a2, beta, width = g.alpha1, g.alpha2, g.beta_outer, g.boundary_outer
        lim = g.integral_limit
        pos, vel = state.position, state.velocity
        pd, vd, ad = ref.position, ref.velocity, ref.acceleration
        integral = self.integral
        pe = [pd[0] - pos[0], pd[1] - pos[1], pd[2] - pos[2]]
        ve = [vd[0] - vel[0], vd[1] - vel[1], vd[2] - vel[2]]
        # Anti-windup: integrate on the surface only while the demand is feasible and the
        # error is inside the band; otherwise restart ∫p^e on s_o = 0 (bumpless re-entry).
        hold = self.limited or pe[0] * pe[0] + pe[1] * pe[1] + pe[2] * pe[2] > self._band2
        e = [0.0, 0.0, 0.0]
        s = [0.0, 0.0, 0.0]
        for i in range(3):
            if hold:
                acc_int = -(a2 * pe[i] + ve[i]) / a1
            else:
                acc_int = integral[i] + pe[i] * dt
            integral[i] = lim if acc_int > lim else -lim if acc_int < -lim else acc_int
            s[i] = si = a1 * integral[i] + a2 * pe[i] + ve[i]
            e[i] = a1 * pe[i] + a2 * ve[i] + ad[i] + self._drag[i] * vel[i] + beta * sgn(si, width)
        e[2] += self.vehicle.gravity
        self.surface = (s[0], s[1], s[2])
        # Tilt guard (see module docstring); inactive while the demand is inside the cone.
        e1, e2, e3, self.limited = tilt_guard(
            e[0], e[1], e[2], self._min_vertical, self._tan_tilt, self._max_accel
        )
        psi = ref.yaw
        sp, cp = math.sin(psi), math.cos(psi)
        norm = math.sqrt(e1 * e1 + e2 * e2 + e3 * e3)
        phi_d = math.asin(max(-1.0, min(1.0, (e1 * sp - e2 * cp) / norm)))  # (34a)
        theta_d = math.atan2(e1 * cp + e2 * sp, e3)  # (34b)
        sf, cf = math.sin(phi_d), math.cos(phi_d)
        st, ct = math.sin(theta_d), math.cos(theta_d)
        u_t = (cf * cp * st + sp * sf) * e1 + (st * sp * cf - cp * sf) * e2 + cf * ct * e3  # (35)
        return phi_d, theta_d, psi, self.vehicle.mass * u_t
