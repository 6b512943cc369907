"""The control law: its pieces, the closed loop's Lyapunov decrease, and the scenarios."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from quadctl.airframe import Mixer
from quadctl.control import CascadedController
from quadctl.control.attitude import AttitudeController
from quadctl.control.command_filter import CommandFilter
from quadctl.control.switching import sgn
from quadctl.model.dynamics import Quadrotor
from quadctl.offline.simulate import RunSettings, fly_offline
from quadctl.params import MotorParams, load_gains
from quadctl.state import Reference

DT = 0.002


def test_sgn_boundary_layer_and_literal_sign():
    assert sgn(0.3, 0.0) == 1.0 and sgn(-1e-9, 0.0) == -1.0 and sgn(0.0, 0.0) == 0.0
    assert sgn(0.05, 0.1) == pytest.approx(0.5) and sgn(-3.0, 0.1) == -1.0


def test_command_filter_is_critically_damped_with_consistent_derivatives():
    f = CommandFilter(bandwidth=40.0)
    out = [f.step((0.2, -0.1, 0.0), DT) for _ in range(500)]
    x = np.array([o[0][0] for o in out])
    xd = np.array([o[1][0] for o in out])
    xdd = np.array([o[2][0] for o in out])
    assert x.max() <= 0.2 + 1e-12  # no overshoot
    assert x[-1] == pytest.approx(0.2, abs=1e-6)
    np.testing.assert_allclose(np.gradient(x, DT)[5:-5], xd[5:-5], atol=2e-2)
    np.testing.assert_allclose(np.gradient(xd, DT)[5:-5], xdd[5:-5], atol=2.0)


def test_command_filter_takes_yaw_the_short_way():
    f = CommandFilter(bandwidth=40.0)
    f.reset((0.0, 0.0, 3.0))
    yaw = [f.step((0.0, 0.0, -3.0), DT)[0][2] for _ in range(500)]
    assert all(y >= 3.0 - 1e-12 for y in yaw)  # moves up through π, not down through 0
    assert math.cos(yaw[-1] - (-3.0)) == pytest.approx(1.0, abs=1e-9)


def _unlimited(vehicle):
    return replace(vehicle, motors=MotorParams(0.0, 1e6, 0.0))


def test_bsmc_closed_loop_follows_its_lyapunov_derivative(in_the_air):
    """With η^d constant, β_I = 0 and no motor limits, V = ½‖η^e‖² + ½‖φ^e‖² of section
    III.A obeys V̇ = −η^eᵀΓη^e − c‖φ^e‖² (the corrected (16)–(19)); the attitude converges."""
    veh = _unlimited(replace(in_the_air, rotor_inertia=0.0))
    gains = replace(load_gains("paper"), beta_inner=0.0, control_rate=4000.0)
    dt = 1.0 / gains.control_rate
    ctrl = AttitudeController(veh, gains)
    mixer = Mixer(veh)
    plant = Quadrotor(veh, dt, substeps=2)
    plant.reset([0.4, -0.3, 0.6] + [1.5, -1.0, 0.8] + [0.0] * 6)
    zero = (0.0, 0.0, 0.0)
    weight = veh.mass * veh.gravity
    v, predicted = [], []
    for _ in range(8000):
        state = plant.state()
        tau = ctrl.step(state, zero, zero, zero, 0.0)
        eta_e = -np.array(state.attitude)
        phi_e = np.array(ctrl.rate_error) + _rt(state.attitude) @ (5.0 * eta_e)  # ξ^e − Φ
        v.append(0.5 * eta_e @ eta_e + 0.5 * phi_e @ phi_e)
        predicted.append(-5.0 * eta_e @ eta_e - 1.0 * phi_e @ phi_e)
        plant.step(mixer.mix(weight, *tau))
    v, predicted = np.array(v), np.array(predicted)
    measured = np.gradient(v, dt)
    early = slice(2, 2000)  # while V is large enough for a clean comparison
    np.testing.assert_allclose(
        measured[early], predicted[early], rtol=0.02, atol=1e-3 * abs(predicted[2])
    )
    assert np.all(np.diff(v) <= 0.0)
    assert v[-1] < 0.02 * v[0]  # slowest closed-loop pole of Γ = 5, c = 1 is −1.27


def _rt(eta):
    phi, theta = eta[0], eta[1]
    return np.array(
        [
            [1, 0, -math.sin(theta)],
            [0, math.cos(phi), math.cos(theta) * math.sin(phi)],
            [0, -math.sin(phi), math.cos(theta) * math.cos(phi)],
        ]
    )


def test_hover_equilibrium_commands_omega_h(vehicle, tuned):
    ctrl = CascadedController(vehicle, tuned)
    plant = Quadrotor(vehicle, ctrl.dt)
    plant.reset([0.0] * 6 + [1.0, 2.0, 3.0, 0.0, 0.0, 0.0], omega=(vehicle.hover_omega,) * 4)
    ref = Reference((1.0, 2.0, 3.0))
    ctrl.reset(plant.state(), ref)
    for _ in range(1000):
        out = ctrl.step(plant.state(), ref)
        plant.step(out.omega)
    np.testing.assert_allclose(out.omega, (vehicle.hover_omega,) * 4, rtol=1e-6)
    np.testing.assert_allclose(plant.x[6:9], (1.0, 2.0, 3.0), atol=1e-9)


@pytest.fixture(scope="module")
def tuned_runs(vehicle):
    return {
        n: fly_offline(vehicle, load_gains("tuned", n), RunSettings(scenario=n, seed=0)).metrics
        for n in (1, 2, 3)
    }


def test_scenario_1_meets_the_papers_headline(tuned_runs, vehicle):
    m = tuned_runs[1]
    assert m["settle_time_s"] < 1.0
    assert m["overshoot_z"] < 0.10
    assert max(m["peak_error_m"]) < 0.005
    assert m["peak_motor_speed"] <= vehicle.motors.omega_max


def test_scenario_2_white_noise_is_rejected(tuned_runs):
    m = tuned_runs[2]
    assert m["settle_time_s"] < 1.2
    assert max(m["peak_error_m"]) < 0.01


def test_scenario_3_gusts_stay_within_a_tenth_of_a_metre(tuned_runs):
    m = tuned_runs[3]
    assert max(m["peak_error_m"]) <= 0.1
    assert max(m["rms_error_m"]) < 0.02
    assert m["settle_time_s"] < 1.5


@pytest.mark.parametrize("seed", [1, 2])
def test_scenario_3_holds_for_other_seeds(vehicle, seed):
    m = fly_offline(
        vehicle, load_gains("tuned", 3), RunSettings(scenario=3, seed=seed, duration=15.0)
    ).metrics
    assert max(m["peak_error_m"]) <= 0.1


def test_paper_gains_case_1_tracks_but_does_not_settle_within_the_run(vehicle):
    """Table 2's case I is stable but slow (outer poles −1.38/−3.62, inner −1.27/−4.73):
    the README reports its numbers; this pins that behaviour."""
    m = fly_offline(vehicle, load_gains("paper", 1), RunSettings(scenario=1)).metrics
    assert m["settle_time_s"] is None or m["settle_time_s"] > 2.0
    assert max(m["peak_error_m"]) < 0.5
