"""The lumped disturbances the sliding-mode laws must dominate, estimated online.

The model of eqs. (1b) and (1d) with the wrench of the command in force, against the
motion measured between two states: over the interval [t₀, t₁]

    Δf̂_o = (v₁ − v₀)/Δt − v̇(x₀)|Δf=0            (1d), (3b)
    Δf̂_I = (ξ₁ − ξ₀)/Δt − ξ̇(x₀)|Δf=0            (1b), (3a)

(the model's own derivative, the kernels `derivative_into` and `wrench_into` of
`quadctl.model.dynamics`, the one source of the model, at the interval's start: one
evaluation a step; its error, ½Δt times the change of the modelled acceleration, is
mm/s² in flight), low-passed over `time_constant`. Whatever the model does not
explain — gusts, a wrong mass or inertia, a motor lag, the ground — is in it. The
reaching conditions (26) and (36) ask β_I > |Δf_I| and β_o > |Δf_o| on every axis; the
estimate says whether they hold now. Passive: it never changes a command.

Kernels (numba nopython, float64, cached; callable from Python and from @njit code):

    observer_reset(S) -> None
    observer_update(state_vec, omega, S, P) -> (Δf̂_o, Δf̂_I)    omega: 4 floats; each result
                                                               a 3-tuple

Parameters P (float64[OBSERVER_PARAMS_SIZE], `observer_params`): OP_PERIOD the control
period, s; OP_TIME_CONSTANT the low-pass time constant, s; OP_VEHICLE + 0.. the model's
packed vehicle (`quadctl.model.dynamics.pack_vehicle`, P_SIZE entries).

State S (float64[OBSERVER_STATE_SIZE]): OS_OUTER + 0..2 Δf̂_o, OS_INNER + 0..2 Δf̂_I;
OS_HAS_LAST 1.0 once a state was seen since reset, OS_LAST_T its time, OS_X0 + 0..11 its
X, OS_F0 + 0..11 the model's Ẋ there under the command sent then; OS_COMMAND + 0..3 and
OS_WRENCH + 0..4 are the kernel's scratch (the clipped command and its wrench).

numba's cache does not see a change in another module: after editing the model's
kernels, touch this file (or clear quadctl/control/__pycache__); tests/unit/
test_law_kernels.py runs the kernels with NUMBA_DISABLE_JIT=1 against the compiled ones.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from quadctl.control.numeric import elapsed
from quadctl.control.vectors import STATE_VEC_SIZE, X_T, state_array
from quadctl.model.dynamics import (
    P_SIZE,
    STATE_SIZE,
    Quadrotor,
    clip_into,
    derivative_into,
    pack_vehicle,
    wrench_into,
)
from quadctl.params import VehicleParams
from quadctl.state import Vec3, VehicleState

DEFAULT_TIME_CONSTANT_S = 0.05

OP_PERIOD = 0
OP_TIME_CONSTANT = 1
OP_VEHICLE = 2
OBSERVER_PARAMS_SIZE = OP_VEHICLE + P_SIZE

OS_OUTER = 0
OS_INNER = 3
OS_HAS_LAST = 6
OS_LAST_T = 7
OS_X0 = 8
OS_F0 = OS_X0 + STATE_SIZE
OS_COMMAND = OS_F0 + STATE_SIZE
OS_WRENCH = OS_COMMAND + 4
OBSERVER_STATE_SIZE = OS_WRENCH + 5

_NO_DISTURBANCE = (0.0, 0.0, 0.0)


def observer_params(
    vehicle: VehicleParams, period: float, time_constant: float = DEFAULT_TIME_CONSTANT_S
) -> np.ndarray:
    """P of the observer kernels (layout OP_*)."""
    P = np.zeros(OBSERVER_PARAMS_SIZE)
    P[OP_PERIOD], P[OP_TIME_CONSTANT] = period, time_constant
    P[OP_VEHICLE:] = pack_vehicle(vehicle)
    return P


@njit(cache=True)
def observer_reset(S):
    """No estimate and no state seen."""
    for i in range(OBSERVER_STATE_SIZE):
        S[i] = 0.0


@njit(cache=True)
def observer_update(state_vec, omega, S, P):
    """One control step: `state_vec` measured now, `omega` the command just sent (which
    acts until the next state) → (Δf̂_o, Δf̂_I) of (1b), (1d), (3a), (3b), low-passed.
    A state seen again (a delayed sensor gives that) tells nothing new."""
    t = state_vec[X_T]
    dt = 0.0
    if S[OS_HAS_LAST] != 0.0:
        dt = elapsed(t, S[OS_LAST_T], P[OP_PERIOD])
    if dt > 0.0:
        k = dt / P[OP_TIME_CONSTANT]
        k = k if k < 1.0 else 1.0  # Python's min(1.0, ·)
        for i in range(3):
            j = 9 + i  # v
            o = S[OS_OUTER + i]
            S[OS_OUTER + i] = o + k * ((state_vec[j] - S[OS_X0 + j]) / dt - S[OS_F0 + j] - o)
        for i in range(3):
            j = 3 + i  # ξ
            o = S[OS_INNER + i]
            S[OS_INNER + i] = o + k * ((state_vec[j] - S[OS_X0 + j]) / dt - S[OS_F0 + j] - o)
    S[OS_HAS_LAST] = 1.0
    S[OS_LAST_T] = t
    x0 = S[OS_X0 : OS_X0 + STATE_SIZE]
    for i in range(STATE_SIZE):
        x0[i] = state_vec[i]
    vehicle = P[OP_VEHICLE : OP_VEHICLE + P_SIZE]
    command = S[OS_COMMAND : OS_COMMAND + 4]
    wrench = S[OS_WRENCH : OS_WRENCH + 5]
    clip_into(omega, vehicle, command)  # the wrench of the command as the plant applies it
    wrench_into(command, vehicle, wrench)
    derivative_into(x0, wrench, _NO_DISTURBANCE, _NO_DISTURBANCE, vehicle,
                    S[OS_F0 : OS_F0 + STATE_SIZE])  # fmt: skip
    return ((S[OS_OUTER], S[OS_OUTER + 1], S[OS_OUTER + 2]),
            (S[OS_INNER], S[OS_INNER + 1], S[OS_INNER + 2]))  # fmt: skip


class DisturbanceObserver:
    """update(state, omega) per control step (omega: the command just sent, which acts
    until the next state) → (Δf̂_o, Δf̂_I). The shell of the observer kernels; `S` and
    `P` may be views into a cascade's arrays."""

    def __init__(
        self,
        vehicle: VehicleParams,
        period: float,
        time_constant: float = DEFAULT_TIME_CONSTANT_S,
        S: np.ndarray | None = None,
        P: np.ndarray | None = None,
    ):
        self.model = Quadrotor(vehicle, period)
        self.period, self.time_constant = period, time_constant
        self.S = np.zeros(OBSERVER_STATE_SIZE) if S is None else S
        self.P = np.zeros(OBSERVER_PARAMS_SIZE) if P is None else P
        self.P[:] = observer_params(vehicle, period, time_constant)
        self.reset()

    @property
    def outer(self) -> Vec3:
        return tuple(self.S[OS_OUTER : OS_OUTER + 3].tolist())

    @property
    def inner(self) -> Vec3:
        return tuple(self.S[OS_INNER : OS_INNER + 3].tolist())

    def reset(self) -> None:
        observer_reset(self.S)

    def update(self, state: VehicleState, omega) -> tuple[Vec3, Vec3]:
        w = (float(omega[0]), float(omega[1]), float(omega[2]), float(omega[3]))
        return observer_update(state_array(state), w, self.S, self.P)


assert STATE_VEC_SIZE == STATE_SIZE + 1  # X, then t
