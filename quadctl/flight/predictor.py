"""The state at the moment a command will act: the newest estimate run forward through
the vehicle model under the commands already sent (SPEC §7, a Smith predictor).

In real time the newest state is already old when it arrives (the link's delay, a lost
datagram) and a command acts later still (the way back). The controller computes each
command for the state the vehicle will have when it acts: from the estimate at t_s it
integrates eqs. (1)–(5) — `quadctl.model.dynamics.Quadrotor`, the plant's own model, the one
source of it — interval by interval to the target time, each interval under the motor
command in force then (`CommandHistory`; all intervals in one call of the model's
kernel), with the translational disturbance estimated from the accelerometer held
constant. On a clean link the newest state is the target's and nothing is predicted.
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right

import numpy as np

from quadctl.model.dynamics import Quadrotor, state_vector
from quadctl.params import VehicleParams
from quadctl.state import ZERO3, Vec3, VehicleState

Omega = tuple[float, float, float, float]
_OFF: Omega = (0.0, 0.0, 0.0, 0.0)
_HISTORY = 512  # commands kept: ≈ 1 s at 500 Hz, longer than any horizon flown


class CommandHistory:
    """The motor commands sent, each with the plant time from which it acts (the last
    `capacity` at least)."""

    def __init__(self, capacity: int = _HISTORY):
        self.capacity = capacity
        self._times: list[float] = []
        self._omegas: list[Omega] = []

    def __len__(self) -> int:
        return len(self._times)

    def add(self, t: float, omega: Omega) -> None:
        """A command acting from `t` on; it replaces any sent for `t` or later."""
        if self._times and t <= self._times[-1]:
            keep = bisect_left(self._times, t)
            del self._times[keep:], self._omegas[keep:]
        self._times.append(t)
        self._omegas.append(omega)
        if len(self._times) >= 2 * self.capacity:  # trimmed in blocks: cheap per command
            del self._times[: self.capacity], self._omegas[: self.capacity]

    def at(self, t: float) -> Omega:
        """The command in force at `t`: the last one acting from t or earlier (motors off
        before the first)."""
        i = bisect_right(self._times, t + 0.5e-6)  # time stamps are whole µs
        return self._omegas[i - 1] if i else _OFF

    @property
    def last_time(self) -> float | None:
        """The time the last command acts from."""
        return self._times[-1] if self._times else None

    def clear(self) -> None:
        self._times.clear()
        self._omegas.clear()


class StatePredictor:
    """`predict(state, t, history, disturbance)`: the state at plant time t ≥ state.t."""

    def __init__(self, vehicle: VehicleParams, period: float):
        self.period = period
        self.model = Quadrotor(vehicle, period)

    def predict(
        self, state: VehicleState, t: float, history: CommandHistory, disturbance: Vec3 = ZERO3
    ) -> VehicleState:
        n = round((t - state.t) / self.period)
        if n <= 0:
            return state
        start, dt = state.t, self.period
        commands = np.array([history.at(start + k * dt) for k in range(n)])
        s = self.model.run_from(state_vector(state), history.at(start - dt), commands, disturbance)
        return VehicleState(
            t, (s[6], s[7], s[8]), (s[9], s[10], s[11]), (s[0], s[1], s[2]), (s[3], s[4], s[5])
        )
