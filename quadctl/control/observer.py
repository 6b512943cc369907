"""The lumped disturbances the sliding-mode laws must dominate, estimated online.

The model of eqs. (1b) and (1d) with the wrench of the command in force, against the
motion measured between two states: over the interval [t₀, t₁]

    Δf̂_o = (v₁ − v₀)/Δt − v̇(x₀)|Δf=0            (1d), (3b)
    Δf̂_I = (ξ₁ − ξ₀)/Δt − ξ̇(x₀)|Δf=0            (1b), (3a)

(the model's own derivative, `quadctl.model.dynamics.Quadrotor.derivative`, the one source of
the model, at the interval's start: one evaluation a step; its error, ½Δt times the
change of the modelled acceleration, is mm/s² in flight), low-passed over
`time_constant`. Whatever the model does not
explain — gusts, a wrong mass or inertia, a motor lag, the ground — is in it. The
reaching conditions (26) and (36) ask β_I > |Δf_I| and β_o > |Δf_o| on every axis; the
estimate says whether they hold now. Passive: it never changes a command.
"""

from __future__ import annotations

from quadctl.model.dynamics import Quadrotor, state_vector
from quadctl.params import VehicleParams
from quadctl.state import ZERO3, Vec3, VehicleState, elapsed

DEFAULT_TIME_CONSTANT_S = 0.05


class DisturbanceObserver:
    """update(state, omega) per control step (omega: the command just sent, which acts
    until the next state) → (Δf̂_o, Δf̂_I)."""

    def __init__(
        self, vehicle: VehicleParams, period: float, time_constant: float = DEFAULT_TIME_CONSTANT_S
    ):
        self.model = Quadrotor(vehicle, period)
        self.period, self.time_constant = period, time_constant
        self.outer: Vec3 = ZERO3
        self.inner: Vec3 = ZERO3
        self._last: tuple[float, list[float], list[float]] | None = None  # t, x, ẋ

    def reset(self) -> None:
        self.outer = self.inner = ZERO3
        self._last = None

    def update(self, state: VehicleState, omega) -> tuple[Vec3, Vec3]:
        model = self.model
        x1 = state_vector(state)
        last = self._last
        dt = 0.0 if last is None else elapsed(state.t, last[0], self.period)
        if dt > 0.0:  # (a state seen again, as a delayed sensor gives, tells nothing new)
            _, x0, f0 = last
            k = min(1.0, dt / self.time_constant)
            o, i = self.outer, self.inner
            self.outer = (
                o[0] + k * ((x1[9] - x0[9]) / dt - f0[9] - o[0]),
                o[1] + k * ((x1[10] - x0[10]) / dt - f0[10] - o[1]),
                o[2] + k * ((x1[11] - x0[11]) / dt - f0[11] - o[2]),
            )
            self.inner = (
                i[0] + k * ((x1[3] - x0[3]) / dt - f0[3] - i[0]),
                i[1] + k * ((x1[4] - x0[4]) / dt - f0[4] - i[1]),
                i[2] + k * ((x1[5] - x0[5]) / dt - f0[5] - i[2]),
            )
        self._last = (state.t, x1, model.derivative(x1, model.wrench_of(omega), ZERO3, ZERO3))
        return self.outer, self.inner
