"""The cascade of Fig. 2: ISMC → command filter → BSMC → mixer, at the control rate.

Pure and I/O-free: the same object runs offline, in the controller daemon and in tests.
Its integrator and filter advance by the time elapsed between the states it is given
(`quadctl.state.elapsed`), so a state lost on the link costs no accuracy.
"""

from __future__ import annotations

from typing import NamedTuple

from quadctl.airframe import Mixer
from quadctl.control.attitude import AttitudeController
from quadctl.control.command_filter import CommandFilter
from quadctl.control.position import PositionController
from quadctl.params import Gains, VehicleParams
from quadctl.state import Reference, Vec3, VehicleState, elapsed


class ControlOutput(NamedTuple):
    """One control step: motor speeds and the intermediate signals worth logging."""

    omega: tuple[float, float, float, float]  # rad/s, motors 1..4
    thrust: float  # u_th, N (demanded)
    torque: Vec3  # τ, N m (demanded)
    eta_d: Vec3  # filtered η^d, rad
    saturated: bool  # a motor was at a limit


class CascadedController:
    """reset(state, ref) once, then step(state, ref) at about the control rate."""

    def __init__(self, vehicle: VehicleParams, gains: Gains):
        self.vehicle, self.gains = vehicle, gains
        self.dt = 1.0 / gains.control_rate
        self.position = PositionController(vehicle, gains)
        self.filter = CommandFilter(gains.filter_bandwidth)
        self.attitude = AttitudeController(vehicle, gains)
        self.mixer = Mixer(vehicle)
        self._spin = tuple(float(s) for s in vehicle.rotor_spin)
        self.omega = (vehicle.hover_omega,) * 4
        self._t: float | None = None  # time of the last step

    def reset(self, state: VehicleState, ref: Reference) -> None:
        """Start from `state`: the filter at the measured attitude, ∫p^e on s_o = 0."""
        self.position.reset(state, ref)
        self.filter.reset(state.attitude)
        self.omega = (0.0,) * 4
        self._t = None

    def set_gains(self, gains: Gains, state: VehicleState, ref: Reference) -> None:
        """New gains (the same control rate) from the next step on, bumplessly: the sliding
        surface s_o keeps its value, the command filter its state."""
        if gains.control_rate != self.gains.control_rate:
            raise ValueError("the control rate cannot change in flight")
        self.gains = gains
        self.position.set_gains(gains, state, ref)
        self.filter.set_bandwidth(gains.filter_bandwidth)
        self.attitude.gains = gains

    def step(self, state: VehicleState, ref: Reference) -> ControlOutput:
        dt = elapsed(state.t, self._t, self.dt)
        self._t = state.t
        phi_d, theta_d, psi_d, thrust = self.position.step(state, ref, dt)
        eta_d, eta_d_dot, eta_d_ddot = self.filter.step((phi_d, theta_d, psi_d), dt)
        w, s = self.omega, self._spin
        momentum = self.vehicle.rotor_inertia * (
            s[0] * w[0] + s[1] * w[1] + s[2] * w[2] + s[3] * w[3]
        )
        torque = self.attitude.step(state, eta_d, eta_d_dot, eta_d_ddot, momentum)
        self.omega = self.mixer.mix(thrust, *torque)
        return ControlOutput(self.omega, thrust, torque, eta_d, self.mixer.saturated)
