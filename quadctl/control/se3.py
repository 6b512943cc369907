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

Kernels (numba nopython, float64, cached; callable from Python and from @njit code), over
the vectors of `quadctl.control.vectors`:

    se3_step(state_vec, ref_vec, S, G, out) -> None     (S: float64[SE3_STATE_SIZE], unused:
                                                         the law is static)
    se3_frame(frame) -> None                            on a `Frame`

Parameters G (float64[SE3_PARAMS_SIZE], `se3_params`, packed once from `Se3Gains` and the
vehicle):

    EP_K_X, EP_K_V, EP_K_R, EP_K_OMEGA   k_x, k_v, k_R, k_Ω (accelerations per error)
    EP_GRAVITY   g                        EP_J + 0..2   J, kg m²
    EP_THRUST + ..   geometry.THRUST_PARAMS_SIZE (geometry.TP_*: m and the guard)
    EP_MIXER + ..    airframe.MIXER_PARAMS_SIZE (airframe.MP_*)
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
    thrust_command,
    thrust_params,
)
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
    X_VEL,
    Frame,
    FramedLaw,
)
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

EP_K_X = 0
EP_K_V = 1
EP_K_R = 2
EP_K_OMEGA = 3
EP_GRAVITY = 4
EP_J = 5
EP_THRUST = 8
EP_MIXER = EP_THRUST + THRUST_PARAMS_SIZE
SE3_PARAMS_SIZE = EP_MIXER + MIXER_PARAMS_SIZE

SE3_STATE_SIZE = 0

_G = F_LAW + SE3_STATE_SIZE  # where the parameters start in a frame


def se3_params(vehicle: VehicleParams, gains: Se3Gains) -> np.ndarray:
    """G of `se3_step` (layout EP_*)."""
    G = np.zeros(SE3_PARAMS_SIZE)
    G[EP_K_X], G[EP_K_V], G[EP_K_R], G[EP_K_OMEGA] = gains.k_x, gains.k_v, gains.k_R, gains.k_Omega
    G[EP_GRAVITY] = vehicle.gravity
    G[EP_J : EP_J + 3] = vehicle.inertia
    G[EP_THRUST:EP_MIXER] = thrust_params(vehicle, gains.max_tilt_deg, gains.max_thrust_fraction)
    G[EP_MIXER:] = mixer_params(vehicle)
    return G


@njit(cache=True)
def _demand(i, k_x, k_v, state_vec, ref_vec):
    """Axis i of F^d/m: −k_x e_x − k_v e_v + p̈^d (Lee (12), without g)."""
    return (-k_x * (state_vec[X_POS + i] - ref_vec[R_POS + i])
            - k_v * (state_vec[X_VEL + i] - ref_vec[R_VEL + i]) + ref_vec[R_ACC + i])  # fmt: skip


@njit(cache=True)
def se3_step(state_vec, ref_vec, S, G, out):
    """One step of Lee et al.'s law (module docstring) into `out` (vectors.O_*; the sliding
    fields zero)."""
    k_x, k_v = G[EP_K_X], G[EP_K_V]
    a0 = _demand(0, k_x, k_v, state_vec, ref_vec)
    a1 = _demand(1, k_x, k_v, state_vec, ref_vec)
    a2 = _demand(2, k_x, k_v, state_vec, ref_vec)
    a2 += G[EP_GRAVITY]
    # f = F^d · R e₃ through the guard, R^d and R
    thrust, rd, r, _ = thrust_command(
        a0, a1, a2, ref_vec[R_YAW], state_vec[X_ATT], state_vec[X_ATT + 1],
        state_vec[X_ATT + 2], G[EP_THRUST:EP_MIXER],
    )  # fmt: skip
    # e_R = ½ vee(R_dᵀ R − Rᵀ R_d): the skew part of E = R_dᵀ R
    e10, e20 = _entry(rd, r, 1, 0), _entry(rd, r, 2, 0)
    e01, e21 = _entry(rd, r, 0, 1), _entry(rd, r, 2, 1)
    e02, e12 = _entry(rd, r, 0, 2), _entry(rd, r, 1, 2)
    e_r = (0.5 * (e21 - e12), 0.5 * (e02 - e20), 0.5 * (e10 - e01))
    jx, jy, jz = G[EP_J], G[EP_J + 1], G[EP_J + 2]
    k_r, k_om = G[EP_K_R], G[EP_K_OMEGA]
    wx, wy, wz = state_vec[X_RATES], state_vec[X_RATES + 1], state_vec[X_RATES + 2]
    tx = jx * (-k_r * e_r[0] - k_om * wx) + (jz - jy) * wy * wz
    ty = jy * (-k_r * e_r[1] - k_om * wy) + (jx - jz) * wz * wx
    tz = jz * (-k_r * e_r[2] - k_om * wz) + (jy - jx) * wx * wy
    w0, w1, w2, w3, saturated = mix(thrust, tx, ty, tz, G[EP_MIXER:])
    roll_d, pitch_d, yaw_d = euler_of(rd)
    for i in range(OUT_SIZE):
        out[i] = 0.0
    out[O_OMEGA], out[O_OMEGA + 1], out[O_OMEGA + 2], out[O_OMEGA + 3] = w0, w1, w2, w3
    out[O_THRUST] = thrust
    out[O_TORQUE], out[O_TORQUE + 1], out[O_TORQUE + 2] = tx, ty, tz
    out[O_ETA_D], out[O_ETA_D + 1], out[O_ETA_D + 2] = roll_d, pitch_d, yaw_d
    out[O_SATURATED] = 1.0 if saturated else 0.0


@njit(cache=True)
def _entry(rd, r, i, j):
    """E[i][j] of E = R_dᵀ R, summed as Python's sum() does (from 0)."""
    return 0.0 + rd[0][i] * r[0][j] + rd[1][i] * r[1][j] + rd[2][i] * r[2][j]


_FRAME = void(float64[::1])  # the shells' entry points: typed, so compiled at import


@njit(_FRAME, cache=True)
def se3_frame(frame):
    """`se3_step` on a frame [state_vec | ref_vec | out | S | G] (vectors.F_*)."""
    se3_step(frame[F_STATE:F_REF], frame[F_REF:F_OUT], frame[F_LAW:_G], frame[_G:],
             frame[F_OUT:F_LAW])  # fmt: skip


class Se3Controller(FramedLaw):
    """reset(state, ref), step(state, ref) → ControlOutput. The shell of `se3_step`."""

    def __init__(self, vehicle: VehicleParams, gains: Se3Gains):
        self.vehicle, self.gains = vehicle, gains
        self.dt = 1.0 / gains.control_rate
        f = Frame(SE3_STATE_SIZE, se3_params(vehicle, gains))
        self._use_frame(f, se3_frame)
        self.mixer = Mixer(vehicle, f.params[EP_MIXER:])
        self.thrust_vector = ThrustVector(vehicle, gains.max_tilt_deg, gains.max_thrust_fraction)

    def reset(self, state: VehicleState, ref: Reference) -> None:
        """Nothing to integrate: the law is static."""

    def sliding(self, out: ControlOutput) -> None:
        """No sliding variables."""
        return None

    # step(state, ref) -> ControlOutput: FramedLaw.step, `se3_step` on the frame


LAW = Se3Controller
