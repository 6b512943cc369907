"""The plant: eqs. (1)–(5) of the paper, integrated with fixed-step RK4, as compiled kernels.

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
(`quadctl.model.ground`) takes the vehicle's weight when it stands on it.

The kernels are the model: module-level ``numba.njit(cache=True)`` functions (nopython,
float64, no fastmath: IEEE arithmetic in the order written, sin/cos/exp from the same libm
as Python's math), over explicit state, callable from Python and from other ``@njit`` code
(the observer, a compiled offline loop):

    pack_vehicle(vehicle) -> P                              plain Python, once: float64[P_SIZE]
    clip_into(omega_cmd, P, out) -> None                    motor limits; out: float64[4]
    clip(omega_cmd, P) -> float64[4]
    wrench_into(omega, P, out) -> None                      (4a), (5); out: float64[5]
    wrench(omega, P) -> float64[5]                          [u_th, τ_φ, τ_θ, τ_ψ, J_r Σ sᵢωᵢ]
    derivative_into(x, wrench, d_inner, d_outer, P, out) -> None    (1)–(4); out: float64[12]
    derivative(x, wrench, d_inner, d_outer, P) -> float64[12]
    specific_force_into(x, wrench, d_outer, support, P, out) -> None    what an
        accelerometer reads, body FLU; out: float64[3]
    step(x, omega, omega_cmd, d_inner, d_outer, dt, substeps, P, G, support, work) -> None
        one control period in place: x float64[12], omega (motor speeds) float64[4],
        support float64[3] (out: what the ground gave, `ground_contact`), work a scratch
        float64[STEP_WORK_SIZE]
    quadctl.model.ground.ground_contact(x, thrust, h, G, support) -> None
    quadctl.model.ground.pack_ground(vehicle) -> G                  plain Python, once

Inputs (x, omega, omega_cmd, wrench, d_inner, d_outer) are float64 1-d arrays or tuples of
floats of the sizes above (d_*: 3); dt is float64, substeps int64; outputs are float64
arrays. `step` and the `*_into` forms allocate nothing; the others allocate their result.

Packed vehicle parameters P (float64[P_SIZE]), by index constant:

    P_MASS            m, kg                     P_GRAVITY         g, m/s²
    P_JX, P_JY, P_JZ  J = diag(Jx, Jy, Jz), kg m²
    P_JR              rotor inertia J_r, kg m²
    P_DX, P_DY, P_DZ  translational drag d_p, N s/m
    P_DPHI, P_DTHETA, P_DPSI   rotational drag d_η, N m s
    P_OMEGA_MIN, P_OMEGA_MAX   motor limits, rad/s
    P_TIME_CONSTANT   motor lag T_m, s (0: none)
    P_SPIN + i        spin sᵢ of rotor i (±1), i = 0..3
    P_ALLOC + 4 r + c the allocation matrix A of (5), row-major: [u_th, τ] = A ω²

`Quadrotor` is the thin Python shell the plant process, the predictor, the observer and the
tests use: lists and tuples in and out, its state in one preallocated float64 buffer.

numba's cache does not see a change in another module: a cached kernel keeps its compiled
copy of every kernel it calls from elsewhere until its own file changes. After editing
ground.py, touch this file; after editing this one, touch the @njit callers in other modules
too (or clear their __pycache__). The test that runs the kernels with NUMBA_DISABLE_JIT=1
against the compiled ones (tests/unit/test_model_kernels.py) catches a stale cache here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import float64, njit, types, void

from quadctl.airframe import allocation_matrix
from quadctl.model.ground import G_SIZE, Ground, ground_contact
from quadctl.params import VehicleParams
from quadctl.state import ZERO3, Vec3, VehicleState
from quadctl.state_kernels import rotation

STATE_SIZE = 12

P_MASS = 0
P_GRAVITY = 1
P_JX = 2
P_JY = 3
P_JZ = 4
P_JR = 5
P_DX = 6
P_DY = 7
P_DZ = 8
P_DPHI = 9
P_DTHETA = 10
P_DPSI = 11
P_OMEGA_MIN = 12
P_OMEGA_MAX = 13
P_TIME_CONSTANT = 14
P_SPIN = 15  # 4 entries
P_ALLOC = 19  # 16 entries, row-major
P_SIZE = 35


def pack_vehicle(vehicle: VehicleParams) -> np.ndarray:
    """The vehicle parameters of the kernels (layout: P_* of the module docstring)."""
    P = np.zeros(P_SIZE)
    P[P_MASS] = vehicle.mass
    P[P_GRAVITY] = vehicle.gravity
    P[P_JX], P[P_JY], P[P_JZ] = vehicle.inertia
    P[P_JR] = vehicle.rotor_inertia
    P[P_DX], P[P_DY], P[P_DZ] = vehicle.translational_drag
    P[P_DPHI], P[P_DTHETA], P[P_DPSI] = vehicle.rotational_drag
    P[P_OMEGA_MIN] = vehicle.motors.omega_min
    P[P_OMEGA_MAX] = vehicle.motors.omega_max
    P[P_TIME_CONSTANT] = vehicle.motors.time_constant
    P[P_SPIN : P_SPIN + 4] = [float(s) for s in vehicle.rotor_spin]
    P[P_ALLOC : P_ALLOC + 16] = np.asarray(allocation_matrix(vehicle), dtype=np.float64).ravel()
    return P


@njit(cache=True)
def clip_into(omega_cmd, P, out):
    """out = the motor command ω_cmd (4) clipped to [ω_min, ω_max]."""
    lo = P[P_OMEGA_MIN]
    hi = P[P_OMEGA_MAX]
    for i in range(4):
        w = omega_cmd[i]
        out[i] = hi if w > hi else lo if w < lo else w


@njit(cache=True)
def clip(omega_cmd, P):
    """The motor command ω_cmd clipped to the motor limits (`clip_into`), a new float64[4]."""
    out = np.empty(4)
    clip_into(omega_cmd, P, out)
    return out


@njit(cache=True)
def wrench_into(omega, P, out):
    """out = (u_th, τ_φ, τ_θ, τ_ψ, J_r Σ sᵢωᵢ) for rotor speeds ω, eqs. (4a) and (5):
    [u_th, τ] = A [ω₁², …, ω₄²] with A the allocation matrix, and the rotors' net angular
    momentum J_r (s₁ω₁ + s₂ω₂ + s₃ω₃ + s₄ω₄) of the gyroscopic term f_g."""
    w0 = omega[0]
    w1 = omega[1]
    w2 = omega[2]
    w3 = omega[3]
    q0 = w0 * w0
    q1 = w1 * w1
    q2 = w2 * w2
    q3 = w3 * w3
    for r in range(4):
        a = P_ALLOC + 4 * r
        out[r] = P[a] * q0 + P[a + 1] * q1 + P[a + 2] * q2 + P[a + 3] * q3
    s = P_SPIN
    out[4] = P[P_JR] * (P[s] * w0 + P[s + 1] * w1 + P[s + 2] * w2 + P[s + 3] * w3)


@njit(cache=True)
def wrench(omega, P):
    """The wrench of rotor speeds ω (`wrench_into`), a new float64[5]."""
    out = np.empty(5)
    wrench_into(omega, P, out)
    return out


@njit(cache=True)
def derivative_into(x, wrench, d_inner, d_outer, P, out):
    """out = Ẋ of eqs. (1)–(4) for state x, wrench (u_th, τ, J_r Ω) and disturbances:

    (1a)          η̇ = R_T⁻¹ ξ:  φ̇ = p + (q sφ + r cφ) tθ,  θ̇ = q cφ − r sφ,
                  ψ̇ = (q sφ + r cφ) / cθ
    (1b), (3a), (4):  J ξ̇ = τ − S(ξ) J_r Ω z₃ − d_η η̇ − ξ × Jξ, plus Δf_I:
                  ṗ = (τ_φ − q J_rΩ − d_φ φ̇ − (Jz − Jy) q r) / Jx + Δf_I,x
                  q̇ = (τ_θ + p J_rΩ − d_θ θ̇ − (Jx − Jz) r p) / Jy + Δf_I,y
                  ṙ = (τ_ψ − d_ψ ψ̇ − (Jy − Jx) p q) / Jz + Δf_I,z
    (1c)          (ẋ, ẏ, ż) = v
    (1d), (3b)    v̇ = (u_th/m) R(η) z₃ − g z₃ − d_p v / m + Δf_o, the thrust along the
                  body z axis R(η) z₃ = (cφ sθ cψ + sφ sψ, cφ sθ sψ − sφ cψ, cφ cθ)
    """
    phi = x[0]
    theta = x[1]
    psi = x[2]
    p = x[3]
    q = x[4]
    r = x[5]
    vx = x[9]
    vy = x[10]
    vz = x[11]
    u = wrench[0]
    tx = wrench[1]
    ty = wrench[2]
    tz = wrench[3]
    h = wrench[4]
    jx = P[P_JX]
    jy = P[P_JY]
    jz = P[P_JZ]
    dphi = P[P_DPHI]
    dtheta = P[P_DTHETA]
    dpsi = P[P_DPSI]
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
    m = P[P_MASS]
    um = u / m
    ax = um * (cphi * sth * cpsi + sphi * spsi) - P[P_DX] * vx / m + d_outer[0]
    ay = um * (cphi * sth * spsi - sphi * cpsi) - P[P_DY] * vy / m + d_outer[1]
    az = um * (cphi * cth) - P[P_GRAVITY] - P[P_DZ] * vz / m + d_outer[2]
    out[0] = phi_dot
    out[1] = theta_dot
    out[2] = psi_dot
    out[3] = p_dot
    out[4] = q_dot
    out[5] = r_dot
    out[6] = vx  # (1c)
    out[7] = vy
    out[8] = vz
    out[9] = ax
    out[10] = ay
    out[11] = az


@njit(cache=True)
def derivative(x, wrench, d_inner, d_outer, P):
    """Ẋ of eqs. (1)–(4) (`derivative_into`), a new float64[12]."""
    out = np.empty(STATE_SIZE)
    derivative_into(x, wrench, d_inner, d_outer, P, out)
    return out


@njit(cache=True)
def specific_force_into(x, wrench, d_outer, support, P, out):
    """out = what an accelerometer reads, body FLU (m/s²): f = Rᵀ(η)(v̇ + g z₃) at state x.
    With v̇ of (1d) that is (u_th/m) z₃ + Rᵀ(η)(Δf_o + support − d_p v/m): the thrust, the
    drag, the disturbance and what the ground supports (`ground_contact`), not the whole
    derivative (standing on the ground, the accelerometer reads +g up)."""
    m = P[P_MASS]
    ax = d_outer[0] + support[0] - P[P_DX] * x[9] / m
    ay = d_outer[1] + support[1] - P[P_DY] * x[10] / m
    az = d_outer[2] + support[2] - P[P_DZ] * x[11] / m
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation((x[0], x[1], x[2]))
    out[0] = r00 * ax + r10 * ay + r20 * az  # Rᵀ a: the columns of R are the body axes
    out[1] = r01 * ax + r11 * ay + r21 * az
    out[2] = r02 * ax + r12 * ay + r22 * az + wrench[0] / m


# The scratch array of `step`: target, mid and end motor speeds; the wrenches at the start,
# middle and end of a substep; the RK4 stages k1..k4 and the stage state.
_W_TARGET, _W_MID, _W_END = 0, 4, 8
_W_WSTART, _W_WMID, _W_WEND = 12, 17, 22
_W_K1, _W_K2, _W_K3, _W_K4, _W_XS = 27, 39, 51, 63, 75
STEP_WORK_SIZE = 87


@njit(cache=True)
def step(x, omega, omega_cmd, d_inner, d_outer, dt, substeps, P, G, support, work):
    """Advance one control period `dt` under motor command ω_cmd and disturbances Δf_I
    (`d_inner`, rad/s²) and Δf_o (`d_outer`, m/s²), held over the period, in place.

    ω_cmd is clipped to the motor limits. `substeps` RK4 steps of h = dt / substeps each
    integrate eqs. (1)–(5) (`derivative_into`, `wrench_into`); with a motor lag T_m > 0 the
    motor speeds `omega` follow ω(t) = ω_cmd + (ω₀ − ω_cmd) e^{−t/T_m} exactly, so the
    stages see the wrench at ω(0), ω(h/2) and ω(h); without one `omega` is the clipped
    command. After each substep `ground_contact` applies the ground under the thrust at
    the substep's end, writing `support`. `work` is scratch (float64[STEP_WORK_SIZE]).
    """
    h = dt / substeps
    half = 0.5 * h
    tau = P[P_TIME_CONSTANT]
    lag = math.exp(-0.5 * h / tau) if tau > 0 else 0.0
    target = work[_W_TARGET : _W_TARGET + 4]
    mid = work[_W_MID : _W_MID + 4]
    end = work[_W_END : _W_END + 4]
    w_start = work[_W_WSTART : _W_WSTART + 5]
    w_mid = work[_W_WMID : _W_WMID + 5]
    w_end = work[_W_WEND : _W_WEND + 5]
    k1 = work[_W_K1 : _W_K1 + 12]
    k2 = work[_W_K2 : _W_K2 + 12]
    k3 = work[_W_K3 : _W_K3 + 12]
    k4 = work[_W_K4 : _W_K4 + 12]
    xs = work[_W_XS : _W_XS + 12]
    clip_into(omega_cmd, P, target)
    if lag == 0.0:
        for i in range(4):
            omega[i] = target[i]
        wrench_into(target, P, w_start)
        w_mid = w_start
        w_end = w_start
    for _ in range(substeps):
        if lag != 0.0:
            lag2 = lag * lag
            for i in range(4):
                c = target[i]
                mid[i] = c + (omega[i] - c) * lag
                end[i] = c + (omega[i] - c) * lag2
            wrench_into(omega, P, w_start)
            wrench_into(mid, P, w_mid)
            wrench_into(end, P, w_end)
            for i in range(4):
                omega[i] = end[i]
        derivative_into(x, w_start, d_inner, d_outer, P, k1)
        for i in range(12):
            xs[i] = x[i] + half * k1[i]
        derivative_into(xs, w_mid, d_inner, d_outer, P, k2)
        for i in range(12):
            xs[i] = x[i] + half * k2[i]
        derivative_into(xs, w_mid, d_inner, d_outer, P, k3)
        for i in range(12):
            xs[i] = x[i] + h * k3[i]
        derivative_into(xs, w_end, d_inner, d_outer, P, k4)
        sixth = h / 6.0
        for i in range(12):
            x[i] = x[i] + sixth * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
        ground_contact(x, w_end[0], h, G, support)


# --- the Python boundary ----------------------------------------------------------------------
# Typed entry points for the shell, compiled (or loaded from the cache) at import: scalars and
# tuples in and out, and all the shell's arrays in one buffer, so that a call from Python
# converts little (each array argument costs numba's dispatcher a few hundred ns). Not for
# @njit callers: they call the kernels above.

_F4 = types.UniTuple(float64, 4)
_F3 = types.UniTuple(float64, 3)
_F5 = types.UniTuple(float64, 5)
_F12 = types.UniTuple(float64, 12)
_VEC = float64[::1]

# The shell's buffer: the state, the motor speeds, the ground's support, the disturbances of
# the last step, dt and substeps, the packed vehicle and ground, and the scratch of `step`.
_B_X = 0
_B_OMEGA = _B_X + STATE_SIZE
_B_SUPPORT = _B_OMEGA + 4
_B_D_INNER = _B_SUPPORT + 3
_B_D_OUTER = _B_D_INNER + 3
_B_DT = _B_D_OUTER + 3
_B_SUBSTEPS = _B_DT + 1
_B_P = _B_SUBSTEPS + 1
_B_G = _B_P + P_SIZE
_B_WORK = _B_G + G_SIZE
_B_SIZE = _B_WORK + STEP_WORK_SIZE


@njit(void(_VEC, *(float64,) * 10), cache=True)
def _py_step(buf, w1, w2, w3, w4, i1, i2, i3, o1, o2, o3):
    buf[_B_D_INNER] = i1
    buf[_B_D_INNER + 1] = i2
    buf[_B_D_INNER + 2] = i3
    buf[_B_D_OUTER] = o1
    buf[_B_D_OUTER + 1] = o2
    buf[_B_D_OUTER + 2] = o3
    step(
        buf[_B_X : _B_X + STATE_SIZE],
        buf[_B_OMEGA : _B_OMEGA + 4],
        (w1, w2, w3, w4),
        (i1, i2, i3),
        (o1, o2, o3),
        buf[_B_DT],
        int(buf[_B_SUBSTEPS]),
        buf[_B_P : _B_P + P_SIZE],
        buf[_B_G : _B_G + G_SIZE],
        buf[_B_SUPPORT : _B_SUPPORT + 3],
        buf[_B_WORK : _B_WORK + STEP_WORK_SIZE],
    )


@njit(void(_VEC, float64[:, ::1], *(float64,) * 6), cache=True)
def _py_run(buf, commands, i1, i2, i3, o1, o2, o3):
    for k in range(commands.shape[0]):
        c = commands[k]
        _py_step(buf, c[0], c[1], c[2], c[3], i1, i2, i3, o1, o2, o3)


@njit(_F3(_VEC), cache=True)
def _py_specific_force(buf):
    P = buf[_B_P : _B_P + P_SIZE]
    out = np.empty(3)
    specific_force_into(
        buf[_B_X : _B_X + STATE_SIZE],
        wrench(buf[_B_OMEGA : _B_OMEGA + 4], P),
        buf[_B_D_OUTER : _B_D_OUTER + 3],
        buf[_B_SUPPORT : _B_SUPPORT + 3],
        P,
        out,
    )
    return (out[0], out[1], out[2])


@njit(_F4(_F4, _VEC), cache=True)
def _py_clip(omega_cmd, P):
    out = clip(omega_cmd, P)
    return (out[0], out[1], out[2], out[3])


@njit(_F5(_F4, _VEC), cache=True)
def _py_wrench(omega, P):
    out = wrench(omega, P)
    return (out[0], out[1], out[2], out[3], out[4])


@njit(_F5(_F4, _VEC), cache=True)
def _py_wrench_of(omega_cmd, P):
    out = wrench(clip(omega_cmd, P), P)
    return (out[0], out[1], out[2], out[3], out[4])


@njit(_F12(_F12, _F5, _F3, _F3, _VEC), cache=True)
def _py_derivative(x, wrench, d_inner, d_outer, P):
    o = derivative(x, wrench, d_inner, d_outer, P)
    return (o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7], o[8], o[9], o[10], o[11])


@njit(cache=True)
def acceleration(x, omega_cmd, P):
    """v̇ of eqs. (1c)–(1d) at state x under motor command ω_cmd (clipped as `step` clips
    it), no disturbance: `derivative`'s last three."""
    o = derivative(x, wrench(clip(omega_cmd, P), P), ZERO3, ZERO3, P)
    return (o[9], o[10], o[11])


@njit(_F3(_F12, _F4, _VEC), cache=True)
def _py_acceleration(x, omega_cmd, P):
    return acceleration(x, omega_cmd, P)


@njit(_F12(_VEC, _F12, _F4, float64[:, ::1], _F3), cache=True)
def _py_run_from(buf, x, omega, commands, d_outer):
    for i in range(STATE_SIZE):
        buf[_B_X + i] = x[i]
    for i in range(4):
        buf[_B_OMEGA + i] = omega[i]
    buf[_B_D_INNER : _B_D_OUTER + 3] = 0.0
    buf[_B_SUPPORT : _B_SUPPORT + 3] = 0.0
    o1, o2, o3 = d_outer
    _py_run(buf, commands, 0.0, 0.0, 0.0, o1, o2, o3)
    s = buf[_B_X : _B_X + STATE_SIZE]
    return (s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8], s[9], s[10], s[11])


def _floats(v) -> tuple:
    return v if type(v) is tuple else tuple(v)


class Quadrotor:
    """Rigid-body quadrotor stepped one control period at a time: reset() / step(ω_cmd).

    The Python shell of the kernels: `x` (list, the state X), `omega` (list, the motor
    speeds) and the disturbances of the last step read and write views of one float64
    buffer the kernels update in place (`state_array` is the state's view itself, for
    kernels); `P` is the packed vehicle, `ground.G` the packed ground (`pack_vehicle`,
    `pack_ground`)."""

    def __init__(self, vehicle: VehicleParams, dt: float, substeps: int = 1):
        if dt <= 0 or substeps < 1:
            raise ValueError("dt must be > 0 and substeps >= 1")
        self.vehicle = vehicle
        self.dt = dt
        self.substeps = substeps
        buf = self._buf = np.zeros(_B_SIZE)
        self._x = buf[_B_X : _B_X + STATE_SIZE]
        self._omega = buf[_B_OMEGA : _B_OMEGA + 4]
        self._d_inner = buf[_B_D_INNER : _B_D_INNER + 3]
        self._d_outer = buf[_B_D_OUTER : _B_D_OUTER + 3]
        self.state_array = self._x  # X itself (float64[12], stepped in place), for kernels
        buf[_B_DT] = dt
        buf[_B_SUBSTEPS] = substeps
        self.P = buf[_B_P : _B_P + P_SIZE]
        self.P[:] = pack_vehicle(vehicle)
        self.ground = Ground(vehicle, vehicle.ground, buf[_B_SUPPORT : _B_SUPPORT + 3])
        buf[_B_G : _B_G + G_SIZE] = self.ground.G
        self.ground.G = buf[_B_G : _B_G + G_SIZE]
        self.reset()

    @property
    def x(self) -> list[float]:
        """X = [φ, θ, ψ, p, q, r, x, y, z, vx, vy, vz] (a copy)."""
        return self._x.tolist()

    @x.setter
    def x(self, value: Sequence[float]) -> None:
        self._x[:] = value

    @property
    def omega(self) -> list[float]:
        """The motor speeds ω₁..ω₄, rad/s (a copy)."""
        return self._omega.tolist()

    @omega.setter
    def omega(self, value: Sequence[float]) -> None:
        self._omega[:] = value

    @property
    def disturbance_inner(self) -> Vec3:
        """Δf_I of the last step, rad/s²."""
        d = self._d_inner.tolist()
        return (d[0], d[1], d[2])

    @disturbance_inner.setter
    def disturbance_inner(self, value: Vec3) -> None:
        self._d_inner[:] = value

    @property
    def disturbance_outer(self) -> Vec3:
        """Δf_o of the last step, m/s²."""
        d = self._d_outer.tolist()
        return (d[0], d[1], d[2])

    @disturbance_outer.setter
    def disturbance_outer(self, value: Vec3) -> None:
        self._d_outer[:] = value

    def reset(self, x: Sequence[float] | None = None, omega: Sequence[float] | None = None) -> None:
        """Start at state `x` (default: all zero, as in section IV) with motors at `omega`."""
        self.t = 0.0
        self._x[:] = 0.0 if x is None else x
        self._omega[:] = 0.0 if omega is None else omega
        self._d_inner[:] = 0.0
        self._d_outer[:] = 0.0
        self.ground.support = ZERO3

    def clip(self, omega_cmd) -> list[float]:
        return list(_py_clip(_floats(omega_cmd), self.P))

    def wrench(self, omega) -> tuple[float, float, float, float, float]:
        """(u_th, τ_φ, τ_θ, τ_ψ, J_r Σ sᵢωᵢ) for rotor speeds ω, eqs. (4a) and (5)."""
        return _py_wrench(_floats(omega), self.P)

    def derivative(self, x, wrench, d_inner: Vec3, d_outer: Vec3) -> list[float]:
        """Ẋ of eqs. (1)–(4) for state x, wrench (u_th, τ, J_r Ω) and disturbances."""
        return list(
            _py_derivative(_floats(x), _floats(wrench), _floats(d_inner), _floats(d_outer), self.P)
        )

    def acceleration(self, x, omega_cmd) -> Vec3:
        """v̇ of eqs. (1c)–(1d) at state x under motor command ω_cmd (clipped as `step`
        clips it), no disturbance: `derivative`'s last three, in one kernel call."""
        return _py_acceleration(_floats(x), _floats(omega_cmd), self.P)

    def step(self, omega_cmd, d_inner: Vec3 = ZERO3, d_outer: Vec3 = ZERO3) -> None:
        """Advance one control period under motor command ω_cmd and disturbances."""
        w1, w2, w3, w4 = omega_cmd
        i1, i2, i3 = d_inner
        o1, o2, o3 = d_outer
        _py_step(self._buf, w1, w2, w3, w4, i1, i2, i3, o1, o2, o3)
        self.t += self.dt

    def run(self, omega_cmds: np.ndarray, d_inner: Vec3 = ZERO3, d_outer: Vec3 = ZERO3) -> None:
        """`step` once per row of `omega_cmds` (float64[n, 4]), the disturbances held over
        all n periods: one kernel call."""
        i1, i2, i3 = d_inner
        o1, o2, o3 = d_outer
        _py_run(self._buf, omega_cmds, i1, i2, i3, o1, o2, o3)
        for _ in range(len(omega_cmds)):  # as n steps would
            self.t += self.dt

    def run_from(self, x, omega, omega_cmds: np.ndarray, d_outer: Vec3 = ZERO3) -> tuple:
        """`reset(x, omega)`, then `run(omega_cmds, ZERO3, d_outer)`, in one kernel call:
        the state X after (a tuple)."""
        out = _py_run_from(self._buf, _floats(x), _floats(omega), omega_cmds, _floats(d_outer))
        self.t = 0.0
        for _ in range(len(omega_cmds)):  # as run would
            self.t += self.dt
        return out

    def specific_force(self) -> Vec3:
        """What an accelerometer reads now, body FLU (m/s²): `specific_force_into` at the
        state, motor speeds, ground support and outer disturbance of the last step."""
        return _py_specific_force(self._buf)

    def wrench_of(self, omega_cmd) -> tuple[float, float, float, float, float]:
        """The wrench of a motor command, clipped to the motor limits as `step` does."""
        return _py_wrench_of(_floats(omega_cmd), self.P)

    def state(self) -> VehicleState:
        x = self._x.tolist()
        return VehicleState(
            self.t, (x[6], x[7], x[8]), (x[9], x[10], x[11]), (x[0], x[1], x[2]), (x[3], x[4], x[5])
        )


def state_vector(s: VehicleState) -> tuple:
    """X = (φ, θ, ψ, p, q, r, x, y, z, vx, vy, vz) of a VehicleState (`Quadrotor.state`'s
    inverse), the tuple the kernels' shells take."""
    a, w, p, v = s.attitude, s.rates, s.position, s.velocity
    return (a[0], a[1], a[2], w[0], w[1], w[2], p[0], p[1], p[2], v[0], v[1], v[2])
