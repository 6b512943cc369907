"""The complementary filter that the controller daemon puts behind the MAVLink link."""

from __future__ import annotations

import numpy as np

from bridge import mavlink as wire
from bridge.frames import LocalTangentPlane
from quadctl.control import CascadedController
from quadctl.flight.estimator import StateEstimator, accelerometer_acceleration
from quadctl.model.dynamics import Quadrotor
from quadctl.trajectory import Helix


def fly_measured(vehicle, gains, seconds=6.0):
    """Fly the helix on true states; yield (true state, state as HIL_STATE carries it,
    the acceleration since the previous state from the accelerometer of that state, as
    HIL_STATE carries it)."""
    ctrl = CascadedController(vehicle, gains)
    plant = Quadrotor(vehicle, ctrl.dt)
    ltp, mav, path = LocalTangentPlane(), wire.new_mavlink(1, 1), Helix()
    ctrl.reset(plant.state(), path.sample(0.0))
    accel = (0.0, 0.0, 0.0)
    for _ in range(round(seconds / ctrl.dt)):
        true = plant.state()
        frame = wire.encode_hil_state(mav, ltp, true, plant.specific_force())
        values = wire.HIL_STATE.unpack(frame)
        measured = wire.state_from_hil_state(values, ltp)
        yield true, measured, accel
        force = wire.specific_force_from(values)
        accel = accelerometer_acceleration(measured.attitude, force, vehicle.gravity)
        plant.step(ctrl.step(true, path.sample(true.t)).omega)


def test_the_estimate_beats_the_quantised_measurement(vehicle, tuned):
    est = StateEstimator(1.0 / tuned.control_rate, 0.05)
    raw_err, est_err, vel_raw, vel_est = [], [], [], []
    for k, (true, measured, accel) in enumerate(fly_measured(vehicle, tuned)):
        if k == 0:
            est.reset(measured)
        estimate = est.step(measured, accel)
        if true.t > 2.0:  # after the move onto the path
            raw_err.append(np.subtract(measured.position, true.position))
            est_err.append(np.subtract(estimate.position, true.position))
            vel_raw.append(np.subtract(measured.velocity, true.velocity))
            vel_est.append(np.subtract(estimate.velocity, true.velocity))
        assert estimate.attitude == measured.attitude and estimate.rates == measured.rates

    def rms(e):
        return float(np.sqrt(np.mean(np.square(e))))

    assert rms(raw_err) > 2e-3  # degE7 and mm steps: a few millimetres
    assert rms(est_err) < 0.5 * rms(raw_err)
    assert rms(vel_est) < 0.5 * rms(vel_raw)
    assert np.abs(est_err).max() < 0.01  # no drift, no lag


def test_the_step_to_step_change_is_smooth(vehicle, tuned):
    """What the outer loop differentiates in effect: no centimetre steps in the estimate."""
    est = StateEstimator(1.0 / tuned.control_rate, 0.05)
    raw, smooth = [], []
    for k, (_true, measured, accel) in enumerate(fly_measured(vehicle, tuned, 4.0)):
        if k == 0:
            est.reset(measured)
        raw.append(measured.position)
        smooth.append(est.step(measured, accel).position)
    jerk_raw = np.abs(np.diff(np.array(raw), 2, axis=0)).max()
    jerk_est = np.abs(np.diff(np.array(smooth), 2, axis=0)).max()
    assert jerk_raw > 5e-3  # a quantisation step of ≈ 1 cm
    assert jerk_est < 0.1 * jerk_raw


def test_the_compiled_measurement_is_the_measurement_step_by_step(vehicle, tuned):
    """`FlightComputer.measure` in one kernel call (`measure_step`) against the same steps
    one by one (`_measure_steps`): the estimate, the disturbance beyond the model, the
    filter's and the check's state, bit for bit over a real-time flight, and through an
    accelerometer that turns implausible (half its reading from 1 s on)."""
    from quadctl.flight.computer import EstimatorSettings, FlightComputer

    settings = EstimatorSettings("auto", 0.05)
    one = FlightComputer(vehicle, tuned, "helix", lockstep=False, estimator=settings)
    steps = FlightComputer(vehicle, tuned, "helix", lockstep=False, estimator=settings)
    ltp, mav = LocalTangentPlane(), wire.new_mavlink(1, 1)
    plant = Quadrotor(vehicle, one.dt)
    plant.reset([0.0] * 6 + [0.0, 0.0, 1.0] + [0.0] * 3, [vehicle.hover_omega] * 4)
    for k in range(1500):
        force = plant.specific_force()
        if k >= 500:
            force = tuple(0.5 * c for c in force)
        values = wire.HIL_STATE.unpack(wire.encode_hil_state(mav, ltp, plant.state(), force))
        state, f = wire.state_from_hil_state(values, ltp), wire.specific_force_from(values)
        a = one.measure(state, f)
        if k == 0:
            b = steps.measure(state, f)
        else:
            b = steps._measure_steps(state, f, steps._last, steps.estimator_source != "model")
        assert a == b and one.disturbance == steps.disturbance and one._last == steps._last
        assert one.estimator.state_array.tolist() == steps.estimator.state_array.tolist()
        assert (one.check is None) == (steps.check is None)
        if one.check is not None:
            assert one.check.state_array.tolist() == steps.check.state_array.tolist()
        t = state.t + (one.dt if k % 3 else 0.0)  # now and then predicted a period ahead
        out = one.command(t)
        assert steps.command(t) == out
        plant.step(out.omega)
    assert one.estimator_source == "model" and list(one.notices) == list(steps.notices)
    assert any("implausible" in text for _, text in one.notices)
