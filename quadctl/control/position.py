"""Outer loop: integral sliding mode position control, paper eqs. (28)–(35).

    p^e = p^d − p,  v^e = v^d − v
    s_o = α₁ ∫p^e + α₂ p^e + v^e                                        (29)
    E   = α₁ p^e + α₂ v^e + p̈^d + g z₃ − f₂(v),  f₂(v) = −d_p v / m        (31)
    Ê   = E + β_o Sgn(s_o)                                              (33)
    φ^d = asin((ε₁ s_ψ − ε₂ c_ψ)/‖Ê‖),  θ^d = atan2(ε₁ c_ψ + ε₂ s_ψ, ε₃)   (34)
    u_T = (R(η^d) z₃)ᵀ Ê,  u_th = m u_T                                 (35)

Beyond the paper, optional (gains.disturbance_feedforward = k, default 0): Ê − k Δf̂_o,
the disturbance observer's estimate of Δf_o (`quadctl.control.observer`) taken off the
demand before (34), so that what the model does not explain — a gust, and as much a wrong
mass or an unmodelled motor lag, which appear as Δf_o — need not be dominated by β_o alone.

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

Kernels (numba nopython, float64, cached; callable from Python and from @njit code), over
the state and reference vectors of `quadctl.control.vectors`:

    tilt_guard(e1, e2, e3, min_vertical, tan_tilt, max_accel, max_accel_sq)
        -> (e1, e2, e3, limited)
    ismc_reset(state_vec, ref_vec, S, P) -> None
    ismc_step(state_vec, ref_vec, dt, S, P, d_outer) -> (φ^d, θ^d, ψ^d, u_th)
        d_outer: Δf̂_o (3 floats), taken off Ê × IP_FEEDFORWARD
    ismc_retune(state_vec, ref_vec, S, P_old, P_new) -> None

Guard parameters (float64[GUARD_SIZE], `pack_guard`; every law's guard):

    GUARD_MIN_VERTICAL   0.1 g          GUARD_TAN_TILT     tan(max_tilt)
    GUARD_MAX_ACCEL      a_max          GUARD_MAX_ACCEL_SQ a_max**2 (Python's power)

ISMC parameters P (float64[ISMC_PARAMS_SIZE], `ismc_params`):

    IP_ALPHA1, IP_ALPHA2   α₁, α₂ (29)       IP_BETA, IP_WIDTH   β_o, ε_o (33)
    IP_LIMIT               integral_limit    IP_BAND_SQ          integral_band**2
    IP_DRAG + 0..2         d_p / m           IP_GRAVITY, IP_MASS g, m
    IP_GUARD + 0..3        the guard (GUARD_*)
    IP_FEEDFORWARD         k, the share of Δf̂_o taken off Ê (0: the paper's law)

ISMC state S (float64[ISMC_STATE_SIZE]):

    IS_INTEGRAL + 0..2     ∫p^e              IS_SURFACE + 0..2   s_o of the last step
    IS_LIMITED             1.0 when the guard limited the last step's demand
"""

from __future__ import annotations

import math

import numpy as np
from numba import float64, njit, void

from quadctl.control.numeric import clamp, hypot, py_max, py_min
from quadctl.control.switching import sgn
from quadctl.control.vectors import (
    R_ACC,
    R_POS,
    R_VEL,
    R_YAW,
    X_POS,
    X_VEL,
    floats3,
    ref_array,
    state_array,
)
from quadctl.params import Gains, VehicleParams
from quadctl.state import ZERO3, Reference, Vec3, VehicleState

GUARD_MIN_VERTICAL = 0
GUARD_TAN_TILT = 1
GUARD_MAX_ACCEL = 2
GUARD_MAX_ACCEL_SQ = 3
GUARD_SIZE = 4

IP_ALPHA1 = 0
IP_ALPHA2 = 1
IP_BETA = 2
IP_WIDTH = 3
IP_LIMIT = 4
IP_BAND_SQ = 5
IP_DRAG = 6
IP_GRAVITY = 9
IP_MASS = 10
IP_GUARD = 11
IP_FEEDFORWARD = IP_GUARD + GUARD_SIZE
ISMC_PARAMS_SIZE = IP_FEEDFORWARD + 1

IS_INTEGRAL = 0
IS_SURFACE = 3
IS_LIMITED = 6
ISMC_STATE_SIZE = 7


def pack_guard(vehicle: VehicleParams, max_tilt_deg: float, max_thrust_fraction: float):
    """The tilt and thrust guard's parameters (GUARD_*) as a list of floats."""
    max_accel = max_thrust_fraction * vehicle.max_thrust / vehicle.mass
    return [0.1 * vehicle.gravity, math.tan(math.radians(max_tilt_deg)), max_accel,
            max_accel**2]  # fmt: skip


def ismc_params(vehicle: VehicleParams, gains: Gains) -> np.ndarray:
    """P of the ISMC kernels for `vehicle` and `gains` (layout IP_*)."""
    P = np.zeros(ISMC_PARAMS_SIZE)
    P[IP_ALPHA1], P[IP_ALPHA2] = gains.alpha1, gains.alpha2
    P[IP_BETA], P[IP_WIDTH] = gains.beta_outer, gains.boundary_outer
    P[IP_LIMIT], P[IP_BAND_SQ] = gains.integral_limit, gains.integral_band**2
    P[IP_DRAG : IP_DRAG + 3] = [d / vehicle.mass for d in vehicle.translational_drag]
    P[IP_GRAVITY], P[IP_MASS] = vehicle.gravity, vehicle.mass
    P[IP_GUARD : IP_GUARD + GUARD_SIZE] = pack_guard(
        vehicle, gains.max_tilt_deg, gains.max_thrust_fraction
    )
    P[IP_FEEDFORWARD] = gains.disturbance_feedforward
    return P


@njit(cache=True)
def tilt_guard(e1, e2, e3, min_vertical, tan_tilt, max_accel, max_accel_sq):
    """A demanded acceleration (world, gravity included) kept flyable: vertical part in
    [min_vertical, max_accel], the horizontal part scaled into the tilt cone and into
    ‖a‖ ≤ max_accel — vertical first, as PX4's position controller; and whether it had to
    be. Every law of `quadctl.control` asks its thrust vector through it (max_accel_sq is
    max_accel**2, computed once by `pack_guard`)."""
    limited = False
    if e3 < min_vertical:
        e3, limited = min_vertical, True
    horizontal = hypot(e1, e2)
    cone = e3 * tan_tilt
    if e3 > max_accel:
        e3, limited = max_accel, True
    cone = py_min(cone, math.sqrt(py_max(0.0, max_accel_sq - e3 * e3)))
    if horizontal > cone:
        e1, e2, limited = e1 * cone / horizontal, e2 * cone / horizontal, True
    return e1, e2, e3, limited


@njit(cache=True)
def ismc_reset(state_vec, ref_vec, S, P):
    """Start ∫p^e on the sliding surface s_o = 0 (29) for the current errors:
    ∫p^e = −(α₂ p^e + v^e)/α₁, clamped to ±integral_limit."""
    a1, a2, lim = P[IP_ALPHA1], P[IP_ALPHA2], P[IP_LIMIT]
    for i in range(3):
        pe = ref_vec[R_POS + i] - state_vec[X_POS + i]
        ve = ref_vec[R_VEL + i] - state_vec[X_VEL + i]
        S[IS_INTEGRAL + i] = clamp(-(a2 * pe + ve) / a1, -lim, lim)


@njit(void(*(float64[::1],) * 5), cache=True)  # typed: compiled with the core, not in flight
def ismc_retune(state_vec, ref_vec, S, P_old, P_new):
    """New gains P_new from the next step on, bumplessly: ∫p^e is moved so that s_o (29)
    keeps its value at the state and reference under the new α₁, α₂."""
    for i in range(3):
        pe = ref_vec[R_POS + i] - state_vec[X_POS + i]
        ve = ref_vec[R_VEL + i] - state_vec[X_VEL + i]
        s = P_old[IP_ALPHA1] * S[IS_INTEGRAL + i] + P_old[IP_ALPHA2] * pe + ve
        S[IS_INTEGRAL + i] = (s - P_new[IP_ALPHA2] * pe - ve) / P_new[IP_ALPHA1]


@njit(cache=True)
def _ismc_axis(i, pe, hold, dt, state_vec, ref_vec, S, P):
    """Axis i of ∫p^e, s_o (29) and Ê (31), (33); ∫p^e and s_o into S, Ê returned."""
    a1, a2, lim = P[IP_ALPHA1], P[IP_ALPHA2], P[IP_LIMIT]
    vel = state_vec[X_VEL + i]
    ve = ref_vec[R_VEL + i] - vel
    if hold:
        acc_int = -(a2 * pe + ve) / a1
    else:
        acc_int = S[IS_INTEGRAL + i] + pe * dt
    integral = lim if acc_int > lim else -lim if acc_int < -lim else acc_int
    S[IS_INTEGRAL + i] = integral
    si = a1 * integral + a2 * pe + ve  # (29)
    S[IS_SURFACE + i] = si
    return (
        a1 * pe
        + a2 * ve
        + ref_vec[R_ACC + i]
        + P[IP_DRAG + i] * vel
        + P[IP_BETA] * sgn(si, P[IP_WIDTH])
    )


@njit(cache=True)
def ismc_step(state_vec, ref_vec, dt, S, P, d_outer):
    """φ^d, θ^d, ψ^d, u_th of (28)–(35); ∫p^e advances by `dt`, the time since the last
    step. s_o (29), Ê (31), (33) less IP_FEEDFORWARD × Δf̂_o (`d_outer`), with the
    anti-windup and the guard of the module docstring, then (34) and (35)."""
    pe0 = ref_vec[R_POS] - state_vec[X_POS]
    pe1 = ref_vec[R_POS + 1] - state_vec[X_POS + 1]
    pe2 = ref_vec[R_POS + 2] - state_vec[X_POS + 2]
    # Anti-windup: integrate on the surface only while the demand is feasible and the
    # error is inside the band; otherwise restart ∫p^e on s_o = 0 (bumpless re-entry).
    hold = S[IS_LIMITED] != 0.0 or pe0 * pe0 + pe1 * pe1 + pe2 * pe2 > P[IP_BAND_SQ]
    d0 = _ismc_axis(0, pe0, hold, dt, state_vec, ref_vec, S, P)
    d1 = _ismc_axis(1, pe1, hold, dt, state_vec, ref_vec, S, P)
    d2 = _ismc_axis(2, pe2, hold, dt, state_vec, ref_vec, S, P)
    k = P[IP_FEEDFORWARD]
    if k != 0.0:
        d0, d1, d2 = d0 - k * d_outer[0], d1 - k * d_outer[1], d2 - k * d_outer[2]
    d2 += P[IP_GRAVITY]
    # Tilt guard (see module docstring); inactive while the demand is inside the cone.
    g = IP_GUARD
    e1, e2, e3, limited = tilt_guard(
        d0, d1, d2, P[g + GUARD_MIN_VERTICAL], P[g + GUARD_TAN_TILT], P[g + GUARD_MAX_ACCEL],
        P[g + GUARD_MAX_ACCEL_SQ],
    )  # fmt: skip
    S[IS_LIMITED] = 1.0 if limited else 0.0
    psi = ref_vec[R_YAW]
    sp, cp = math.sin(psi), math.cos(psi)
    norm = math.sqrt(e1 * e1 + e2 * e2 + e3 * e3)
    phi_d = math.asin(clamp((e1 * sp - e2 * cp) / norm, -1.0, 1.0))  # (34a)
    theta_d = math.atan2(e1 * cp + e2 * sp, e3)  # (34b)
    sf, cf = math.sin(phi_d), math.cos(phi_d)
    st, ct = math.sin(theta_d), math.cos(theta_d)
    u_t = (cf * cp * st + sp * sf) * e1 + (st * sp * cf - cp * sf) * e2 + cf * ct * e3  # (35)
    return phi_d, theta_d, psi, P[IP_MASS] * u_t


class PositionController:
    """ISMC: (state, reference) → desired roll, pitch, yaw and total thrust u_th. The
    shell of the ISMC kernels; `S` and `P` may be views into a cascade's arrays."""

    def __init__(
        self,
        vehicle: VehicleParams,
        gains: Gains,
        S: np.ndarray | None = None,
        P: np.ndarray | None = None,
    ):
        self.vehicle = vehicle
        self.S = np.zeros(ISMC_STATE_SIZE) if S is None else S
        self.P = np.zeros(ISMC_PARAMS_SIZE) if P is None else P
        self._use(gains)

    def _use(self, gains: Gains) -> None:
        self.gains = gains
        self.P[:] = ismc_params(self.vehicle, gains)

    @property
    def integral(self) -> np.ndarray:
        """∫p^e (a view of the state)."""
        return self.S[IS_INTEGRAL : IS_INTEGRAL + 3]

    @property
    def surface(self) -> tuple[float, float, float]:
        """s_o of the last step."""
        return tuple(self.S[IS_SURFACE : IS_SURFACE + 3].tolist())

    @property
    def limited(self) -> bool:
        return bool(self.S[IS_LIMITED])

    def set_gains(self, gains: Gains, state: VehicleState, ref: Reference) -> None:
        """New gains from the next step on, bumplessly: ∫p^e is moved so that s_o (29) keeps
        its value at `state`, `ref` under the new α₁, α₂."""
        new = ismc_params(self.vehicle, gains)
        ismc_retune(state_array(state), ref_array(ref), self.S, self.P, new)
        self._use(gains)

    def reset(self, state: VehicleState, ref: Reference) -> None:
        """Start ∫p^e on the sliding surface s_o = 0 for the current errors."""
        ismc_reset(state_array(state), ref_array(ref), self.S, self.P)

    def step(
        self, state: VehicleState, ref: Reference, dt: float, d_outer: Vec3 = ZERO3
    ) -> tuple[float, float, float, float]:
        """φ^d, θ^d, ψ^d, u_th; ∫p^e advances by `dt`, the time since the last step."""
        return ismc_step(state_array(state), ref_array(ref), float(dt), self.S, self.P,
                         floats3(d_outer))  # fmt: skip
