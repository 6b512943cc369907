"""Inner loop: backstepping sliding mode attitude control, paper eqs. (6)–(25).

With η̇ = R_T(η)⁻¹ ξ the measured Euler rates:

    ξ^d = R_T(η^d) η̇^d,  η^e = η^d − η,  ξ^e = ξ^d − ξ                  (6)
    ϱ = Γ η^e + η̇^d,  Φ = ξ^d − R_T(η) ϱ,  φ^e = ξ^e − Φ                 (12), (13), (15)
    Φ̇ = ξ̇^d − Ṙ_T(η) ϱ − R_T(η) ϱ̇,  ϱ̇ = Γ η̇^e + η̈^d                   (17), (18)
    u_I^b = Φ̇ + f₁ − R_T(η)⁻ᵀ η^e − ξ̇^d − c φ^e                         (19)
    u_I^s = −β_I Sgn(ξ^e),  τ = −J (u_I^b + u_I^s)                      (25), (8), (9)

Corrected slips: (17) uses Ṙ_T(η) ϱ (the text prints R_T(η) ϱ); ξ̇^a of (7b)/(16b) is ξ̇^d;
(16a) keeps Γ. c is the φ^e gain (1 in the paper). ξ̇^d enters (17) and (19) with opposite
signs and cancels, so it is not computed. The closed loop is then
η̇^e = −Γη^e + R_T⁻¹φ^e, φ̇^e = −R_T⁻ᵀη^e − cφ^e (V̇ = −η^eᵀΓη^e − c‖φ^e‖²).
"""

from __future__ import annotations

import math

from quadctl.control.switching import sgn
from quadctl.params import Gains, VehicleParams
from quadctl.state import Vec3, VehicleState, wrap_pi


class AttitudeController:
    """BSMC: (state, filtered η^d, η̇^d, η̈^d, rotor speeds) → body torques τ."""

    def __init__(self, vehicle: VehicleParams, gains: Gains):
        self.vehicle, self.gains = vehicle, gains
        self.rate_error: Vec3 = (0.0, 0.0, 0.0)

    def step(
        self,
        state: VehicleState,
        eta_d: Vec3,
        eta_d_dot: Vec3,
        eta_d_ddot: Vec3,
        rotor_momentum: float,
    ) -> Vec3:
        """τ = [τ_φ, τ_θ, τ_ψ]; rotor_momentum is J_r Σ sᵢ ωᵢ of (4a) for the last command."""
        veh, g = self.vehicle, self.gains
        jx, jy, jz = veh.inertia
        dphi, dtheta, dpsi = veh.rotational_drag
        g1, g2, g3 = g.gamma
        c = g.phi_e_gain
        beta, width = g.beta_inner, g.boundary_inner

        phi, theta, psi = state.attitude
        p, q, r = state.rates
        sf, cf = math.sin(phi), math.cos(phi)
        st, ct = math.sin(theta), math.cos(theta)
        # measured Euler rates, (1a): η̇ = W ξ with W = R_T(η)⁻¹
        tt = st / ct
        w01, w02 = sf * tt, cf * tt
        w21, w22 = sf / ct, cf / ct
        phi_dot = p + w01 * q + w02 * r
        theta_dot = cf * q - sf * r
        psi_dot = w21 * q + w22 * r

        # (6): ξ^d = R_T(η^d) η̇^d
        dphi_d, dtheta_d, dpsi_d = eta_d_dot
        sfd, cfd = math.sin(eta_d[0]), math.cos(eta_d[0])
        std, ctd = math.sin(eta_d[1]), math.cos(eta_d[1])
        pd = dphi_d - std * dpsi_d
        qd = cfd * dtheta_d + ctd * sfd * dpsi_d
        rd = -sfd * dtheta_d + ctd * cfd * dpsi_d

        ex = eta_d[0] - phi
        ey = eta_d[1] - theta
        ez = wrap_pi(eta_d[2] - psi)
        # (13) ϱ and ϱ̇ = Γ η̇^e + η̈^d
        rho0, rho1, rho2 = g1 * ex + dphi_d, g2 * ey + dtheta_d, g3 * ez + dpsi_d
        rd0 = g1 * (dphi_d - phi_dot) + eta_d_ddot[0]
        rd1 = g2 * (dtheta_d - theta_dot) + eta_d_ddot[1]
        rd2 = g3 * (dpsi_d - psi_dot) + eta_d_ddot[2]
        # R_T(η) ϱ, R_T(η) ϱ̇ and Ṙ_T(η) ϱ of (2) and (18)
        ctsf, ctcf = ct * sf, ct * cf
        rt_rho = (rho0 - st * rho2, cf * rho1 + ctsf * rho2, -sf * rho1 + ctcf * rho2)
        rt_rhod = (rd0 - st * rd2, cf * rd1 + ctsf * rd2, -sf * rd1 + ctcf * rd2)
        rtd_rho = (
            -theta_dot * ct * rho2,
            -phi_dot * sf * rho1 + (-theta_dot * st * sf + phi_dot * ctcf) * rho2,
            -phi_dot * cf * rho1 + (-theta_dot * st * cf - phi_dot * ctsf) * rho2,
        )
        # ξ^e (6) and φ^e = ξ^e − Φ = R_T(η) ϱ − ξ (12), (15)
        xe0, xe1, xe2 = pd - p, qd - q, rd - r
        fe0, fe1, fe2 = rt_rho[0] - p, rt_rho[1] - q, rt_rho[2] - r
        # R_T(η)⁻ᵀ η^e = Wᵀ η^e
        wt0 = ex
        wt1 = w01 * ex + cf * ey + w21 * ez
        wt2 = w02 * ex - sf * ey + w22 * ez
        # f₁ (3a) with f_g (4a) and f_a (4b)
        h = rotor_momentum
        f0 = -(q * h + dphi * phi_dot + (jz - jy) * q * r) / jx
        f1 = -(-p * h + dtheta * theta_dot + (jx - jz) * r * p) / jy
        f2 = -(dpsi * psi_dot + (jy - jx) * p * q) / jz
        # (19) with ξ̇^d cancelled, plus (25)
        u0 = -rtd_rho[0] - rt_rhod[0] + f0 - wt0 - c * fe0 - beta * sgn(xe0, width)
        u1 = -rtd_rho[1] - rt_rhod[1] + f1 - wt1 - c * fe1 - beta * sgn(xe1, width)
        u2 = -rtd_rho[2] - rt_rhod[2] + f2 - wt2 - c * fe2 - beta * sgn(xe2, width)
        self.rate_error = (xe0, xe1, xe2)
        return (-jx * u0, -jy * u1, -jz * u2)
