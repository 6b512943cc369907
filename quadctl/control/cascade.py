"""The cascade of Fig. 2: ISMC → command filter → BSMC → mixer, at the control rate.

Pure and I/O-free: the same object runs offline, in the controller daemon and in tests.
Its integrator and filter advance by the time elapsed between the states it is given
(`quadctl.state.elapsed`), so a state lost on the link costs no accuracy.
"""

from __future__ import annotations

from quadctl.airframe import Mixer
from quadctl.control.attitude import AttitudeController
from quadctl.control.command_filter import CommandFilter
from quadctl.control.observer import DisturbanceObserver
from quadctl.control.position import PositionController
from quadctl.control.switching import BoundaryLayerShare
from quadctl.params import Gains, VehicleParams
from quadctl.state import ControlOutput, Reference, VehicleState, elapsed


class CascadedController:
    """reset(state, ref) once, then step(state, ref) at about the control rate."""

    def __init__(self, vehicle: VehicleParams, gains: Gains, observe: bool = True):
        self.vehicle, self.gains = vehicle, gains
        self.dt = 1.0 / gains.control_rate
        # the lumped disturbances, estimated (passive; off where only speed matters)
        self.observer = DisturbanceObserver(vehicle, self.dt) if observe else None
        self.inside_outer = BoundaryLayerShare()  # of s_o in ε_o
        self.inside_inner = BoundaryLayerShare()  # of ξ^e in ε_I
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
        if self.observer is not None:
            self.observer.reset()
        self.inside_outer.reset()
        self.inside_inner.reset()

    def set_gains(self, gains: Gains, state: VehicleState, ref: Reference) -> None:
        """New gains (the same control rate) from the next step on, bumplessly: the sliding
        surface s_o keeps its value, the command filter its state."""
        if gains.control_rate != self.gains.control_rate:
            raise ValueError("the control rate cannot change in flight")
        self.gains = gains
        self.position.set_gains(gains, state, ref)
        self.filter.set_bandwidth(gains.filter_bandwidth)
        self.attitude.gains = gains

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
        self.omega = omega = self.mixer.mix(thrust, *torque)
        surface, rate_error = self.position.surface, self.attitude.rate_error
        g = self.gains
        self.inside_outer.add(surface, g.boundary_outer)
        self.inside_inner.add(rate_error, g.boundary_inner)
        if self.observer is None:
            return ControlOutput(omega, thrust, torque, eta_d, self.mixer.saturated, surface,
                                 rate_error)  # fmt: skip
        outer, inner = self.observer.update(state, omega)
        return ControlOutput(
            omega, thrust, torque, eta_d, self.mixer.saturated, surface, rate_error, outer, inner
        )
