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

Kernel (numba nopython, float64, cached; callable from Python and from @njit code), over
the state vector of `quadctl.control.vectors`:

    bsmc_step(state_vec, eta_d, eta_d_dot, eta_d_ddot, rotor_momentum, S, P)
        -> (τ_φ, τ_θ, τ_ψ)          eta_d, eta_d_dot, eta_d_ddot: 3 floats each

Parameters P (float64[BSMC_PARAMS_SIZE], `bsmc_params`):

    BP_J + 0..2       J = diag(Jx, Jy, Jz), kg m²     BP_DRAG + 0..2   d_η, N m s
    BP_GAMMA + 0..2   Γ (13)                          BP_C             c, the φ^e gain (19)
    BP_BETA           β_I (25)                        BP_WIDTH         ε_I of Sgn in (25)

State S (float64[BSMC_STATE_SIZE]): BS_RATE_ERROR + 0..2, ξ^e (6) of the last step.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from quadctl.control.numeric import wrap_pi
from quadctl.control.switching import sgn
from quadctl.control.vectors import X_ATT, X_RATES, floats3, state_array
from quadctl.params import Gains, VehicleParams
from quadctl.state import Vec3, VehicleState

BP_J = 0
BP_DRAG = 3
BP_GAMMA = 6
BP_C = 9
BP_BETA = 10
BP_WIDTH = 11
BSMC_PARAMS_SIZE = 12

BS_RATE_ERROR = 0
BSMC_STATE_SIZE = 3


def bsmc_params(vehicle: VehicleParams, gains: Gains) -> np.ndarray:
    """P of `bsmc_step` for `vehicle` and `gains` (layout BP_*)."""
    P = np.zeros(BSMC_PARAMS_SIZE)
    P[BP_J : BP_J + 3] = vehicle.inertia
    P[BP_DRAG : BP_DRAG + 3] = vehicle.rotational_drag
    P[BP_GAMMA : BP_GAMMA + 3] = gains.gamma
    P[BP_C], P[BP_BETA], P[BP_WIDTH] = gains.phi_e_gain, gains.beta_inner, gains.boundary_inner
    return P


@njit(cache=True)
def bsmc_step(state_vec, eta_d, eta_d_dot, eta_d_ddot, rotor_momentum, S, P):
    """τ = [τ_φ, τ_θ, τ_ψ] of (6)–(25); rotor_momentum is J_r Σ sᵢ ωᵢ of (4a) for the last
    command; ξ^e (6) into S."""
    jx, jy, jz = P[BP_J], P[BP_J + 1], P[BP_J + 2]
    dphi, dtheta, dpsi = P[BP_DRAG], P[BP_DRAG + 1], P[BP_DRAG + 2]
    g1, g2, g3 = P[BP_GAMMA], P[BP_GAMMA + 1], P[BP_GAMMA + 2]
    c = P[BP_C]
    beta, width = P[BP_BETA], P[BP_WIDTH]

    phi, theta, psi = state_vec[X_ATT], state_vec[X_ATT + 1], state_vec[X_ATT + 2]
    p, q, r = state_vec[X_RATES], state_vec[X_RATES + 1], state_vec[X_RATES + 2]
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
    dphi_d, dtheta_d, dpsi_d = eta_d_dot[0], eta_d_dot[1], eta_d_dot[2]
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
    S[BS_RATE_ERROR] = xe0
    S[BS_RATE_ERROR + 1] = xe1
    S[BS_RATE_ERROR + 2] = xe2
    return (-jx * u0, -jy * u1, -jz * u2)


class AttitudeController:
    """BSMC: (state, filtered η^d, η̇^d, η̈^d, rotor speeds) → body torques τ. The shell of
    `bsmc_step`; `S` and `P` may be views into a cascade's arrays."""

    def __init__(
        self,
        vehicle: VehicleParams,
        gains: Gains,
        S: np.ndarray | None = None,
        P: np.ndarray | None = None,
    ):
        self.vehicle = vehicle
        self.S = np.zeros(BSMC_STATE_SIZE) if S is None else S
        self.P = np.zeros(BSMC_PARAMS_SIZE) if P is None else P
        self.gains = gains

    @property
    def gains(self) -> Gains:
        return self._gains

    @gains.setter
    def gains(self, gains: Gains) -> None:
        self._gains = gains
        self.P[:] = bsmc_params(self.vehicle, gains)

    @property
    def rate_error(self) -> Vec3:
        """ξ^e (6) of the last step."""
        return tuple(self.S[BS_RATE_ERROR : BS_RATE_ERROR + 3].tolist())

    def step(
        self,
        state: VehicleState,
        eta_d: Vec3,
        eta_d_dot: Vec3,
        eta_d_ddot: Vec3,
        rotor_momentum: float,
    ) -> Vec3:
        """τ = [τ_φ, τ_θ, τ_ψ]; rotor_momentum is J_r Σ sᵢ ωᵢ of (4a) for the last command."""
        return bsmc_step(state_array(state), floats3(eta_d), floats3(eta_d_dot),
                         floats3(eta_d_ddot), float(rotor_momentum), self.S, self.P)  # fmt: skip
