"""The cascade of Fig. 2: ISMC → command filter → BSMC → mixer, at the control rate.

Pure and I/O-free: the same object runs offline, in the controller daemon and in tests.
Its integrator and filter advance by the time elapsed between the states it is given
(`quadctl.state.elapsed`), so a state lost on the link costs no accuracy.

Kernels (numba nopython, float64, cached; callable from Python and from @njit code, e.g.
a compiled offline loop), over the vectors of `quadctl.control.vectors`:

    cascade_reset(state_vec, ref_vec, S, G) -> None
    cascade_step(state_vec, ref_vec, S, G, out) -> None
        one control step: `elapsed` → ISMC (`ismc_step`) → command filter (`filter_step`)
        → BSMC (`bsmc_step`) → mixer (`quadctl.airframe.mix`) → the boundary layers'
        counts → the disturbance observer (`observer_update`, when G[CP_OBSERVE] is 1)
    cascade_frame(frame) -> None          cascade_step on a `Frame` (the shell's one call)
    cascade_frame_reset(frame) -> None

Parameters G (float64[CASCADE_PARAMS_SIZE], `cascade_params`, packed once), each part the
layout of its module:

    CP_ISMC + ..       ISMC_PARAMS_SIZE (position.IP_*)
    CP_FILTER + ..     FILTER_PARAMS_SIZE (command_filter.FP_*)
    CP_BSMC + ..       BSMC_PARAMS_SIZE (attitude.BP_*)
    CP_MIXER + ..      MIXER_PARAMS_SIZE (airframe.MP_*)
    CP_PERIOD          the control period 1/control_rate, s
    CP_ROTOR_INERTIA   J_r, kg m²          CP_SPIN + 0..3   rotor spins sᵢ (±1)
    CP_OBSERVE         1.0 with the disturbance observer, 0.0 without
    CP_OBSERVER + ..   OBSERVER_PARAMS_SIZE (observer.OP_*)

State S (float64[CASCADE_STATE_SIZE], `cascade_state`):

    CS_ISMC + ..       ISMC_STATE_SIZE (position.IS_*)
    CS_FILTER + ..     FILTER_STATE_SIZE (command_filter.FS_*)
    CS_BSMC + ..       BSMC_STATE_SIZE (attitude.BS_*)
    CS_OMEGA + 0..3    the last command ω, rad/s (hover before the first reset)
    CS_HAS_LAST        1.0 once a step ran since reset      CS_LAST_T   its time, s
    CS_INSIDE_OUTER + 0..1, CS_INSIDE_INNER + 0..1   boundary-layer counts of s_o and ξ^e
                       (switching.COUNT_*)
    CS_OBSERVER + ..   OBSERVER_STATE_SIZE (observer.OS_*)

numba's cache does not see a change in another module: after editing a kernel this one
calls (position, command_filter, attitude, switching, numeric, observer, airframe, the
model), touch this file or clear the __pycache__ directories;
tests/unit/test_law_kernels.py compares the compiled kernels with NUMBA_DISABLE_JIT=1.
"""

from __future__ import annotations

import numpy as np
from numba import float64, njit, void

from quadctl.airframe import MIXER_PARAMS_SIZE, Mixer, mix, mixer_params
from quadctl.control.attitude import (
    BP_WIDTH,
    BS_RATE_ERROR,
    BSMC_PARAMS_SIZE,
    BSMC_STATE_SIZE,
    AttitudeController,
    bsmc_params,
    bsmc_step,
)
from quadctl.control.command_filter import (
    FILTER_PARAMS_SIZE,
    FILTER_STATE_SIZE,
    FP_BANDWIDTH,
    FP_RATE_LIMIT,
    CommandFilter,
    filter_reset,
    filter_step,
)
from quadctl.control.numeric import elapsed_since
from quadctl.control.observer import (
    OBSERVER_PARAMS_SIZE,
    OBSERVER_STATE_SIZE,
    OS_OUTER,
    DisturbanceObserver,
    observer_params,
    observer_reset,
    observer_update,
)
from quadctl.control.position import (
    IP_WIDTH,
    IS_SURFACE,
    ISMC_PARAMS_SIZE,
    ISMC_STATE_SIZE,
    PositionController,
    ismc_params,
    ismc_reset,
    ismc_retune,
    ismc_step,
)
from quadctl.control.switching import COUNTS_SIZE, BoundaryLayerShare, boundary_add
from quadctl.control.vectors import (
    F_LAW,
    F_OUT,
    F_REF,
    F_STATE,
    O_D_INNER,
    O_D_OUTER,
    O_ETA_D,
    O_OMEGA,
    O_RATE_ERROR,
    O_SATURATED,
    O_SURFACE,
    O_THRUST,
    O_TORQUE,
    X_ATT,
    X_T,
    Frame,
    FramedLaw,
    entry_point,
)
from quadctl.params import Gains, VehicleParams
from quadctl.state import ControlOutput, Reference, VehicleState

CP_ISMC = 0
CP_FILTER = CP_ISMC + ISMC_PARAMS_SIZE
CP_BSMC = CP_FILTER + FILTER_PARAMS_SIZE
CP_MIXER = CP_BSMC + BSMC_PARAMS_SIZE
CP_PERIOD = CP_MIXER + MIXER_PARAMS_SIZE
CP_ROTOR_INERTIA = CP_PERIOD + 1
CP_SPIN = CP_ROTOR_INERTIA + 1
CP_OBSERVE = CP_SPIN + 4
CP_OBSERVER = CP_OBSERVE + 1
CASCADE_PARAMS_SIZE = CP_OBSERVER + OBSERVER_PARAMS_SIZE

CS_ISMC = 0
CS_FILTER = CS_ISMC + ISMC_STATE_SIZE
CS_BSMC = CS_FILTER + FILTER_STATE_SIZE
CS_OMEGA = CS_BSMC + BSMC_STATE_SIZE
CS_HAS_LAST = CS_OMEGA + 4
CS_LAST_T = CS_HAS_LAST + 1
CS_INSIDE_OUTER = CS_LAST_T + 1
CS_INSIDE_INNER = CS_INSIDE_OUTER + COUNTS_SIZE
CS_OBSERVER = CS_INSIDE_INNER + COUNTS_SIZE
CASCADE_STATE_SIZE = CS_OBSERVER + OBSERVER_STATE_SIZE

_G = F_LAW + CASCADE_STATE_SIZE  # where the parameters start in a frame


def cascade_params(vehicle: VehicleParams, gains: Gains, observe: bool = True) -> np.ndarray:
    """G of the cascade kernels for `vehicle` and `gains` (layout CP_*)."""
    G = np.zeros(CASCADE_PARAMS_SIZE)
    G[CP_ISMC:CP_FILTER] = ismc_params(vehicle, gains)
    G[CP_FILTER + FP_BANDWIDTH] = gains.filter_bandwidth
    G[CP_FILTER + FP_RATE_LIMIT] = gains.filter_rate_limit
    G[CP_BSMC:CP_MIXER] = bsmc_params(vehicle, gains)
    G[CP_MIXER:CP_PERIOD] = mixer_params(vehicle)
    G[CP_PERIOD] = period = 1.0 / gains.control_rate
    G[CP_ROTOR_INERTIA] = vehicle.rotor_inertia
    G[CP_SPIN : CP_SPIN + 4] = [float(s) for s in vehicle.rotor_spin]
    # the feedforward needs the observer's estimate: it runs whenever the gains use it
    G[CP_OBSERVE] = 1.0 if observe or gains.disturbance_feedforward > 0 else 0.0
    G[CP_OBSERVER:] = observer_params(vehicle, period)
    return G


def cascade_state(vehicle: VehicleParams) -> np.ndarray:
    """S of a new cascade (layout CS_*): zero, the last command hover."""
    S = np.zeros(CASCADE_STATE_SIZE)
    S[CS_OMEGA : CS_OMEGA + 4] = vehicle.hover_omega
    return S


@njit(cache=True)
def cascade_reset(state_vec, ref_vec, S, G):
    """Start from the state: ∫p^e on s_o = 0 (`ismc_reset`), the filter at rest at the
    measured attitude, the motors taken as off, no last step, the boundary-layer counts
    and the observer cleared."""
    ismc_reset(state_vec, ref_vec, S[CS_ISMC:CS_FILTER], G[CP_ISMC:CP_FILTER])
    attitude = (state_vec[X_ATT], state_vec[X_ATT + 1], state_vec[X_ATT + 2])
    filter_reset(S[CS_FILTER:CS_BSMC], attitude, (0.0, 0.0, 0.0))
    for i in range(4):
        S[CS_OMEGA + i] = 0.0
    S[CS_HAS_LAST] = 0.0
    S[CS_LAST_T] = 0.0
    for i in range(2 * COUNTS_SIZE):
        S[CS_INSIDE_OUTER + i] = 0.0
    observer_reset(S[CS_OBSERVER : CS_OBSERVER + OBSERVER_STATE_SIZE])


@njit(cache=True)
def cascade_step(state_vec, ref_vec, S, G, out):
    """One step of Fig. 2 at the state and reference into `out` (vectors.O_*): ISMC (28)–(35)
    → command filter → BSMC (6)–(25) with the rotors' momentum J_r Σ sᵢωᵢ of the last
    command → mixer (5), over the time elapsed since the last step; then the boundary
    layers' counts of s_o and ξ^e and, with G[CP_OBSERVE], the disturbance estimates."""
    t = state_vec[X_T]
    dt = elapsed_since(t, S[CS_HAS_LAST], S[CS_LAST_T], G[CP_PERIOD])
    S[CS_HAS_LAST] = 1.0
    S[CS_LAST_T] = t
    ismc = S[CS_ISMC:CS_FILTER]
    d_o = S[CS_OBSERVER + OS_OUTER : CS_OBSERVER + OS_OUTER + 3]  # Δf̂_o of the last step
    phi_d, theta_d, psi_d, thrust = ismc_step(
        state_vec, ref_vec, dt, ismc, G[CP_ISMC:CP_FILTER], (d_o[0], d_o[1], d_o[2])
    )
    eta_d, eta_d_dot, eta_d_ddot = filter_step(
        (phi_d, theta_d, psi_d), dt, S[CS_FILTER:CS_BSMC], G[CP_FILTER:CP_BSMC]
    )
    w, s = S[CS_OMEGA : CS_OMEGA + 4], G[CP_SPIN : CP_SPIN + 4]
    momentum = G[CP_ROTOR_INERTIA] * (s[0] * w[0] + s[1] * w[1] + s[2] * w[2] + s[3] * w[3])
    bsmc = S[CS_BSMC:CS_OMEGA]
    tx, ty, tz = bsmc_step(
        state_vec, eta_d, eta_d_dot, eta_d_ddot, momentum, bsmc, G[CP_BSMC:CP_MIXER]
    )
    w0, w1, w2, w3, saturated = mix(thrust, tx, ty, tz, G[CP_MIXER:CP_PERIOD])
    w[0], w[1], w[2], w[3] = w0, w1, w2, w3
    so = IS_SURFACE
    xe = BS_RATE_ERROR
    boundary_add(S[CS_INSIDE_OUTER:CS_INSIDE_INNER], ismc[so], ismc[so + 1], ismc[so + 2],
                 G[CP_ISMC + IP_WIDTH])  # fmt: skip
    boundary_add(S[CS_INSIDE_INNER:CS_OBSERVER], bsmc[xe], bsmc[xe + 1], bsmc[xe + 2],
                 G[CP_BSMC + BP_WIDTH])  # fmt: skip
    out[O_OMEGA], out[O_OMEGA + 1], out[O_OMEGA + 2], out[O_OMEGA + 3] = w0, w1, w2, w3
    out[O_THRUST] = thrust
    out[O_TORQUE], out[O_TORQUE + 1], out[O_TORQUE + 2] = tx, ty, tz
    for i in range(3):
        out[O_ETA_D + i] = eta_d[i]
        out[O_SURFACE + i] = ismc[so + i]
        out[O_RATE_ERROR + i] = bsmc[xe + i]
    out[O_SATURATED] = 1.0 if saturated else 0.0
    if G[CP_OBSERVE] != 0.0:
        outer, inner = observer_update(
            state_vec, (w0, w1, w2, w3), S[CS_OBSERVER:], G[CP_OBSERVER:]
        )
        for i in range(3):
            out[O_D_OUTER + i] = outer[i]
            out[O_D_INNER + i] = inner[i]
    else:
        for i in range(3):
            out[O_D_OUTER + i] = 0.0
            out[O_D_INNER + i] = 0.0


_FRAME = void(float64[::1])  # the shells' entry points: typed, so compiled at import


@njit(_FRAME, cache=True)
def cascade_frame(frame):
    """`cascade_step` on a frame [state_vec | ref_vec | out | S | G] (vectors.F_*)."""
    cascade_step(frame[F_STATE:F_REF], frame[F_REF:F_OUT], frame[F_LAW:_G], frame[_G:],
                 frame[F_OUT:F_LAW])  # fmt: skip


@njit(_FRAME, cache=True)
def cascade_frame_reset(frame):
    """`cascade_reset` on a frame."""
    cascade_reset(frame[F_STATE:F_REF], frame[F_REF:F_OUT], frame[F_LAW:_G], frame[_G:])


class CascadedController(FramedLaw):
    """reset(state, ref) once, then step(state, ref) at about the control rate. The shell
    of `cascade_step`: its state and parameters are one frame (`quadctl.control.vectors`),
    and `position`, `filter`, `attitude`, `mixer`, `observer`, `inside_outer` and
    `inside_inner` are shells over views of it."""

    def __init__(self, vehicle: VehicleParams, gains: Gains, observe: bool = True):
        self.vehicle, self.gains = vehicle, gains
        self.dt = 1.0 / gains.control_rate
        f = Frame(CASCADE_STATE_SIZE, cascade_params(vehicle, gains, observe))
        self._use_frame(f, cascade_frame)
        self._reset = entry_point(cascade_frame_reset)
        S, G = f.law_state, f.params
        S[:] = cascade_state(vehicle)
        # the lumped disturbances, estimated (passive; off where only speed matters)
        self.observer = (
            DisturbanceObserver(vehicle, self.dt, S=S[CS_OBSERVER:], P=G[CP_OBSERVER:])
            if observe
            else None
        )
        self.inside_outer = BoundaryLayerShare(S[CS_INSIDE_OUTER:CS_INSIDE_INNER])  # of s_o in ε_o
        self.inside_inner = BoundaryLayerShare(S[CS_INSIDE_INNER:CS_OBSERVER])  # of ξ^e in ε_I
        self.position = PositionController(vehicle, gains, S[CS_ISMC:CS_FILTER],
                                           G[CP_ISMC:CP_FILTER])  # fmt: skip
        self.filter = CommandFilter(gains.filter_bandwidth, S[CS_FILTER:CS_BSMC],
                                    G[CP_FILTER:CP_BSMC], gains.filter_rate_limit)  # fmt: skip
        self.attitude = AttitudeController(vehicle, gains, S[CS_BSMC:CS_OMEGA],
                                           G[CP_BSMC:CP_MIXER])  # fmt: skip
        self.mixer = Mixer(vehicle, G[CP_MIXER:CP_PERIOD])

    @property
    def omega(self) -> tuple[float, float, float, float]:
        """The last command (hover before the first reset, off after it)."""
        return tuple(self.frame.law_state[CS_OMEGA : CS_OMEGA + 4].tolist())

    @property
    def _t(self) -> float | None:
        """The time of the last step, None before the first since reset."""
        S = self.frame.law_state
        return float(S[CS_LAST_T]) if S[CS_HAS_LAST] else None

    def reset(self, state: VehicleState, ref: Reference) -> None:
        """Start from `state`: the filter at the measured attitude, ∫p^e on s_o = 0."""
        self.frame.load(state, ref)
        self._reset(self._array)

    def set_gains(self, gains: Gains, state: VehicleState, ref: Reference) -> None:
        """New gains (the same control rate) from the next step on, bumplessly: the sliding
        surface s_o keeps its value, the command filter its state."""
        if gains.control_rate != self.gains.control_rate:
            raise ValueError("the control rate cannot change in flight")
        f = self.frame
        f.load(state, ref)
        position = self.position
        ismc_retune(f.state_vec, f.ref_vec, position.S, position.P,
                    ismc_params(self.vehicle, gains))  # fmt: skip
        position._use(gains)
        self.filter.set_bandwidth(gains.filter_bandwidth, gains.filter_rate_limit)
        self.attitude.gains = gains
        self.gains = gains

    def sliding(self, out: ControlOutput) -> dict:
        """The sliding-mode internals of `out` (a step of this law) for telemetry: s_o,
        ξ^e, the boundary layers' shares since reset, the disturbance estimates against
        β_o and β_I, and whether the reaching conditions (26), (36) hold on every axis."""
        g = self.gains
        do, di = out.disturbance_outer, out.disturbance_inner
        return {
            "surface": out.surface,
            "rate_error": out.rate_error,
            "boundary_outer": g.boundary_outer,
            "boundary_inner": g.boundary_inner,
            "inside_outer": round(self.inside_outer.share, 4),
            "inside_inner": round(self.inside_inner.share, 4),
            "disturbance_outer": do,
            "disturbance_inner": di,
            "beta_outer": g.beta_outer,
            "beta_inner": g.beta_inner,
            "reaching_outer": max(map(abs, do)) < g.beta_outer,
            "reaching_inner": max(map(abs, di)) < g.beta_inner,
        }

    # step(state, ref) -> ControlOutput: FramedLaw.step, `cascade_step` on the frame
