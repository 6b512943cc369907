"""Plant physics: equilibria, invariants, and agreement with scipy's solve_ivp."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from quadctl.airframe import Mixer, allocation_matrix
from quadctl.model.disturbances import DrydenGust, WhiteNoise, for_scenario
from quadctl.model.dynamics import Quadrotor
from quadctl.params import MotorParams

DT = 0.002


def rotation(phi, theta, psi):
    """R(η) of section II, written out as in the paper."""
    cf, sf, ct, st, cp, sp = (
        math.cos(phi),
        math.sin(phi),
        math.cos(theta),
        math.sin(theta),
        math.cos(psi),
        math.sin(psi),
    )
    return np.array(
        [
            [cp * ct, cp * st * sf - cf * sp, cf * cp * st + sf * sp],
            [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
            [-st, ct * sf, cf * ct],
        ]
    )


def euler_rate_matrix(phi, theta):
    """R_T(η) of (2)."""
    return np.array(
        [
            [1.0, 0.0, -math.sin(theta)],
            [0.0, math.cos(phi), math.cos(theta) * math.sin(phi)],
            [0.0, -math.sin(phi), math.cos(theta) * math.cos(phi)],
        ]
    )


def skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def reference_model(vehicle):
    """Eqs. (1)-(5) in matrix form, independent of the plant's scalar code."""
    m, g, arm, b, k = (
        vehicle.mass,
        vehicle.gravity,
        vehicle.arm_length,
        vehicle.thrust_coefficient,
        vehicle.drag_coefficient,
    )
    J = np.diag(vehicle.inertia)
    d_p = np.diag(vehicle.translational_drag)
    d_eta = np.diag(vehicle.rotational_drag)
    z3 = np.array([0.0, 0.0, 1.0])

    def rhs(t, x, omega):
        eta, xi, v = x[0:3], x[3:6], x[9:12]
        w2 = omega**2
        u_th = b * w2.sum()
        tau = np.array(
            [
                arm * b * (w2[3] - w2[1]),
                arm * b * (w2[2] - w2[0]),
                k * (w2[1] + w2[3] - w2[0] - w2[2]),
            ]
        )  # (5)
        rt_inv = np.linalg.inv(euler_rate_matrix(eta[0], eta[1]))
        f_g = skew(xi) @ (
            vehicle.rotor_inertia * (omega[0] - omega[1] + omega[2] - omega[3]) * z3
        )  # (4a)
        f_a = d_eta @ rt_inv @ xi  # (4b)
        f1 = -np.linalg.solve(J, f_g + f_a + skew(xi) @ J @ xi)  # (3a)
        eta_dot = rt_inv @ xi  # (1a)
        xi_dot = f1 + np.linalg.solve(J, tau)  # (1b)
        v_dot = -d_p @ v / m - g * z3 + rotation(*eta) @ z3 * u_th / m  # (1d)
        return np.concatenate([eta_dot, xi_dot, v, v_dot])

    return rhs


def test_hover_at_omega_h_holds_position_and_attitude(vehicle):
    plant = Quadrotor(vehicle, DT)
    start = [0.0, 0.0, 0.7, 0.0, 0.0, 0.0, 3.0, -2.0, 5.0, 0.0, 0.0, 0.0]
    plant.reset(start)
    w_h = vehicle.hover_omega
    assert w_h == pytest.approx(math.sqrt(0.47 * 9.81 / (4 * 2.9e-6)))
    for _ in range(5000):  # 10 s
        plant.step((w_h,) * 4)
    assert np.allclose(plant.x, start, atol=1e-9)


def test_free_fall_with_motors_off_matches_linear_drag_solution(vehicle):
    plant = Quadrotor(vehicle, DT)
    plant.reset([0.0] * 8 + [100.0, 0.0, 0.0, 0.0])
    for _ in range(1500):  # 3 s
        plant.step((0.0,) * 4)
    m, g, d = vehicle.mass, vehicle.gravity, vehicle.translational_drag[2]
    t = 3.0
    c = d / m
    vz = g / c * math.expm1(-c * t)
    # z0 − (g/c)(t − (1 − e^{−ct})/c), as its series: c ≈ 1e-6 cancels catastrophically
    z = 100.0 - g * (t**2 / 2 - c * t**3 / 6 + c**2 * t**4 / 24)
    assert plant.x[11] == pytest.approx(vz, rel=1e-9)
    assert plant.x[8] == pytest.approx(z, rel=1e-9)
    assert plant.x[8] == pytest.approx(100.0 - 0.5 * g * t * t, abs=1e-4)  # drag is tiny
    assert np.allclose(plant.x[:6], 0.0) and np.allclose(plant.x[6:8], 0.0)


def test_torque_free_spin_keeps_angular_momentum_and_energy(in_the_air):
    frictionless = replace(in_the_air, rotational_drag=(0.0, 0.0, 0.0))
    plant = Quadrotor(frictionless, DT, substeps=4)
    xi0 = np.array([0.8, -0.5, 1.5])
    plant.reset([0.1, -0.2, 0.3, *xi0, 0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
    J = np.diag(frictionless.inertia)

    def momentum_world():
        return rotation(*plant.x[0:3]) @ J @ np.array(plant.x[3:6])

    h0 = momentum_world()
    e0 = 0.5 * xi0 @ J @ xi0
    for _ in range(1000):  # 2 s, through several tumbling periods
        plant.step((0.0,) * 4)
    xi = np.array(plant.x[3:6])
    assert np.linalg.norm(momentum_world() - h0) < 1e-7 * np.linalg.norm(h0)
    assert 0.5 * xi @ J @ xi == pytest.approx(e0, rel=1e-7)
    assert np.linalg.norm(xi - xi0) > 0.1  # it really tumbled: the body rates changed


def _motor_sequence(vehicle, n_segments, seed=3):
    rng = np.random.default_rng(seed)
    w_h = vehicle.hover_omega
    return w_h * (1.0 + 0.03 * rng.standard_normal((n_segments, 4)))


@pytest.mark.parametrize("time_constant", [0.0, 0.03])
def test_rk4_plant_agrees_with_solve_ivp(in_the_air, time_constant):
    veh = replace(in_the_air, motors=MotorParams(0.0, 1100.0, time_constant))
    segment_steps, n_segments = 50, 40  # 0.1 s segments, 4 s
    commands = _motor_sequence(veh, n_segments)
    plant = Quadrotor(veh, DT)
    x0 = [0.05, -0.03, 0.2, 0.1, -0.2, 0.05, 0.0, 0.0, 1.0, 0.2, -0.1, 0.0]
    w0 = np.full(4, veh.hover_omega)
    plant.reset(x0, omega=tuple(w0))
    rhs = reference_model(veh)

    def rhs_with_motors(t, y, cmd):
        x, w = y[:12], y[12:]
        w_dot = (cmd - w) / time_constant if time_constant > 0 else np.zeros(4)
        return np.concatenate([rhs(t, x, w if time_constant > 0 else cmd), w_dot])

    y = np.concatenate([x0, w0])
    for cmd in commands:
        for _ in range(segment_steps):
            plant.step(tuple(cmd))
        sol = solve_ivp(
            rhs_with_motors,
            (0.0, segment_steps * DT),
            y,
            args=(cmd,),
            method="DOP853",
            rtol=1e-11,
            atol=1e-12,
        )
        y = sol.y[:, -1]
    assert abs(y[8] - 1.0) > 0.05  # the sequence really moved the vehicle
    np.testing.assert_allclose(plant.x, y[:12], rtol=0, atol=2e-7)


def test_allocation_matrix_is_eq5_for_the_plus_layout(vehicle):
    b, k, arm = vehicle.thrust_coefficient, vehicle.drag_coefficient, vehicle.arm_length
    expected = np.array(
        [
            [b, b, b, b],
            [0, -arm * b, 0, arm * b],
            [-arm * b, 0, arm * b, 0],
            [-k, k, -k, k],
        ]
    )
    np.testing.assert_allclose(allocation_matrix(vehicle), expected, rtol=1e-12, atol=1e-20)


def test_mixer_round_trips_eq5(vehicle):
    mixer = Mixer(vehicle)
    alloc = allocation_matrix(vehicle)
    rng = np.random.default_rng(0)
    for _ in range(200):
        w = rng.uniform(200.0, 1000.0, 4)
        wrench = alloc @ (w * w)
        omega = mixer.mix(*wrench)
        assert not mixer.saturated
        np.testing.assert_allclose(omega, w, rtol=1e-9)


def test_mixer_saturation_keeps_roll_pitch_priority(vehicle):
    mixer = Mixer(vehicle)
    alloc = allocation_matrix(vehicle)
    thrust = vehicle.max_thrust * 0.95
    roll, yaw = 0.4, 0.05
    omega = np.array(mixer.mix(thrust, roll, 0.0, yaw))
    assert mixer.saturated
    assert omega.max() <= vehicle.motors.omega_max + 1e-9 and omega.min() >= 0.0
    achieved = alloc @ omega**2
    assert achieved[1] == pytest.approx(roll, rel=1e-9)  # roll kept in full
    assert achieved[0] < thrust  # thrust gave way
    # at low thrust the collective is not raised above the demand: torque gives way instead
    omega = np.array(mixer.mix(0.2, 0.4, 0.0, 0.0))
    achieved = alloc @ omega**2
    assert mixer.saturated and achieved[0] <= 0.2 + 1e-9 and 0 < achieved[1] < 0.4


def test_motor_limits_are_enforced_by_the_plant(vehicle):
    plant = Quadrotor(vehicle, DT)
    plant.step((5000.0, -3.0, 700.0, 700.0))
    assert plant.omega == [1100.0, 0.0, 700.0, 700.0]


@pytest.mark.parametrize("scenario,bound_i,bound_o", [(2, 1.0, 1.0), (3, 1.0, 2.0)])
def test_disturbances_are_bounded_and_seeded(scenario, bound_i, bound_o):
    a = for_scenario(scenario, DT, seed=7)
    samples = np.array([np.concatenate(a.sample()) for _ in range(20000)])
    assert np.abs(samples[:, :3]).max() <= bound_i
    assert np.abs(samples[:, 3:]).max() <= bound_o
    assert np.abs(samples[:, 3:]).max() > 0.7 * bound_o  # scaled to the bound, not far below
    again = for_scenario(scenario, DT, seed=7)
    np.testing.assert_array_equal(
        samples[:100], [np.concatenate(again.sample()) for _ in range(100)]
    )
    other = for_scenario(scenario, DT, seed=8)
    assert not np.allclose(samples[:100], [np.concatenate(other.sample()) for _ in range(100)])


def test_gust_is_low_frequency_and_noise_is_white():
    def lag1_correlation(gen):
        x = np.array([gen.sample()[1][0] for _ in range(20000)])
        return np.corrcoef(x[:-1], x[1:])[0, 1]

    assert lag1_correlation(DrydenGust(1.0, 2.0, seed=1, dt=DT)) > 0.99
    assert abs(lag1_correlation(WhiteNoise(1.0, 1.0, seed=1))) < 0.05


def test_mixer_with_a_motor_floor_never_reverses_a_torque(vehicle):
    floored = replace(vehicle, motors=MotorParams(300.0, 1100.0, 0.0))
    mixer = Mixer(floored)
    alloc = allocation_matrix(floored)
    weight_floor = 4 * floored.thrust_coefficient * 300.0**2
    for thrust, roll in ((0.46, 0.01), (0.46, -0.3), (weight_floor * 0.5, 0.2)):
        omega = np.array(mixer.mix(thrust, roll, 0.0, 0.0))
        assert omega.min() >= 300.0 - 1e-9 and omega.max() <= 1100.0 + 1e-9
        achieved = alloc @ omega**2
        assert np.sign(achieved[1]) == np.sign(roll) or abs(achieved[1]) < 1e-12
        assert abs(achieved[1]) <= abs(roll) + 1e-12


def test_mirrored_rotor_commands_give_mirrored_flights(vehicle):
    """Swapping motors 2 (−y) and 4 (+y) mirrors the flight in the x-z plane: y, roll and
    yaw change sign, x, z and pitch stay. A mirror image also reverses every rotor's spin,
    so the check needs no yaw reaction torque and no rotor gyroscopic torque (J_r = 0)."""
    veh = replace(vehicle, rotor_inertia=0.0)
    w = veh.hover_omega
    w2, w4 = 0.99 * w, 1.01 * w
    w1, w3 = w, w * math.sqrt((w2**2 + w4**2) / w**2 - 1.0)  # ω1² + ω3² = ω2² + ω4²
    runs = []
    for cmd in ((w1, w2, w3, w4), (w1, w4, w3, w2)):
        plant = Quadrotor(veh, DT)
        plant.reset(omega=(w,) * 4)
        for _ in range(250):
            plant.step(cmd)
        runs.append(np.array(plant.x))
    a, b = runs
    mirror = np.array([-1, 1, -1, -1, 1, -1, 1, -1, 1, 1, -1, 1])  # φ θ ψ p q r x y z vx vy vz
    assert abs(a[7]) > 0.01 and abs(a[6]) > 1e-4  # it moved sideways and forwards
    np.testing.assert_allclose(b, mirror * a, rtol=1e-9, atol=1e-12)


# --- the ground ---------------------------------------------------------------------------------


def test_resting_on_the_ground_is_a_quiet_equilibrium(vehicle):
    """Motors off or idle on the ground: every step returns the same state, and the
    accelerometer reads +g up (the ground carries the weight)."""

    plant = Quadrotor(vehicle, DT)
    for omega in ((0.0,) * 4, (vehicle.motors.idle_speed,) * 4):
        plant.reset()
        for _ in range(2500):  # 5 s
            plant.step(omega)
        assert plant.x == [0.0] * 12
        assert plant.specific_force() == pytest.approx((0.0, 0.0, vehicle.gravity), abs=1e-6)


def test_a_drop_lands_without_bouncing_or_sliding(vehicle):
    """Motors off from 1 m, moving sideways at 1 m/s and tilted: it lands, never goes
    below the ground nor up again, stops within μg of sliding and settles level."""
    plant = Quadrotor(vehicle, DT)
    plant.reset([0.1, -0.08, 0.3, 0.5, 0.0, 0.2, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0])
    zs, vzs, speeds = [], [], []
    for _ in range(1500):  # 3 s
        plant.step((0.0,) * 4)
        zs.append(plant.x[8])
        vzs.append(plant.x[11])
        speeds.append(math.hypot(plant.x[9], plant.x[10]))
    touchdown = next(i for i, z in enumerate(zs) if z <= 0.0)
    assert min(zs) == 0.0  # no penetration
    assert max(vzs[touchdown:]) == 0.0  # no bounce
    fall = math.sqrt(2.0 / vehicle.gravity)
    assert touchdown * DT == pytest.approx(fall, abs=0.01)
    slide = 1.0 / (vehicle.ground.friction * vehicle.gravity)  # μg decelerates 1 m/s
    stopped = next(i for i, v in enumerate(speeds) if i > touchdown and v == 0.0)
    assert (stopped - touchdown) * DT == pytest.approx(slide, abs=0.01)
    assert abs(plant.x[0]) < 1e-6 and abs(plant.x[1]) < 1e-6  # level on its legs
    assert max(abs(v) for v in plant.x[3:6]) < 1e-6
    assert plant.x[6] == pytest.approx(
        1.0 * fall + 0.5 / (vehicle.ground.friction * vehicle.gravity), abs=0.02
    )


def test_thrust_above_the_weight_lifts_off_and_the_ground_can_be_switched_off(vehicle):
    from quadctl.params import GroundParams

    plant = Quadrotor(vehicle, DT)
    plant.step((1.05 * vehicle.hover_omega,) * 4)
    assert plant.x[8] > 0.0 and plant.x[11] > 0.0  # off the ground at once
    air = Quadrotor(replace(vehicle, ground=GroundParams(enabled=False)), DT)
    air.step((0.0,) * 4)
    assert air.x[8] < 0.0  # nothing under it
