"""The compiled vehicle model (issue 22): the kernels of quadctl.model against eqs. (1)–(5)
worked out here independently, the kernel `step` against the `Quadrotor` shell around it,
and the compiled kernels against the same source run by the interpreter
(NUMBA_DISABLE_JIT=1), which also catches a stale numba cache."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from quadctl.airframe import allocation_matrix
from quadctl.model.dynamics import (
    P_ALLOC,
    P_DPSI,
    P_DX,
    P_GRAVITY,
    P_JR,
    P_JX,
    P_MASS,
    P_OMEGA_MAX,
    P_SPIN,
    P_TIME_CONSTANT,
    STEP_WORK_SIZE,
    Quadrotor,
    derivative,
    pack_vehicle,
    step,
    wrench,
)
from quadctl.model.ground import G_FRICTION, G_HEIGHT, G_MASS, pack_ground
from quadctl.params import MotorParams, load_vehicle
from quadctl.state import rotation

ROOT = Path(__file__).parents[2]
DT = 0.002


def test_the_packed_parameters_follow_their_index_constants():
    veh = load_vehicle()
    P, G = pack_vehicle(veh), pack_ground(veh)
    assert P.dtype == G.dtype == np.float64
    assert P[P_MASS] == veh.mass and P[P_GRAVITY] == veh.gravity
    assert tuple(P[P_JX : P_JX + 3]) == veh.inertia and P[P_JR] == veh.rotor_inertia
    assert tuple(P[P_DX : P_DX + 3]) == veh.translational_drag
    assert P[P_DPSI] == veh.rotational_drag[2]
    assert P[P_OMEGA_MAX] == veh.motors.omega_max
    assert P[P_TIME_CONSTANT] == veh.motors.time_constant
    assert tuple(P[P_SPIN : P_SPIN + 4]) == veh.rotor_spin
    np.testing.assert_array_equal(P[P_ALLOC : P_ALLOC + 16].reshape(4, 4), allocation_matrix(veh))
    assert G[G_HEIGHT] == veh.ground.height and G[G_FRICTION] == veh.ground.friction
    assert G[G_MASS] == veh.mass


def specific_force_in_python(plant: Quadrotor) -> tuple[float, float, float]:
    """The plant's accelerometer as plant/daemon.py computed it before the kernel:
    Rᵀ(η)(Δf_o + support − d_p v/m) + (u_th/m) z₃, in Python."""
    x, veh = plant.x, plant.vehicle
    m = veh.mass
    dx, dy, dz = veh.translational_drag
    do, ground = plant.disturbance_outer, plant.ground.support
    ax = do[0] + ground[0] - dx * x[9] / m
    ay = do[1] + ground[1] - dy * x[10] / m
    az = do[2] + ground[2] - dz * x[11] / m
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation((x[0], x[1], x[2]))
    return (
        r00 * ax + r10 * ay + r20 * az,
        r01 * ax + r11 * ay + r21 * az,
        r02 * ax + r12 * ay + r22 * az + plant.wrench(plant.omega)[0] / m,
    )


def test_the_specific_force_kernel_is_the_python_formula_bit_for_bit(vehicle):
    """At random states, motor speeds, disturbances and ground support, and along a
    take-off, a hover in gusts and a drop onto the ground."""
    rng = np.random.default_rng(12)
    plant = Quadrotor(vehicle, 0.002)
    for _ in range(400):
        x = rng.uniform(-1.0, 1.0, 12) * [1.5, 1.5, 9.0, 5, 5, 5, 100, 100, 100, 20, 20, 20]
        plant.reset(x=list(x), omega=list(rng.uniform(0.0, 1100.0, 4)))
        plant.disturbance_outer = tuple(rng.uniform(-3, 3, 3))
        plant.ground.support = tuple(rng.uniform(-10, 10, 3))
        assert plant.specific_force() == specific_force_in_python(plant)
    plant.reset()
    for n in range(1500):
        w = 1.2 * vehicle.hover_omega if n < 250 else 0.0
        plant.step((w, w, w, w), (0.0, 0.0, 0.0), tuple(rng.uniform(-2, 2, 3)))
        assert plant.specific_force() == specific_force_in_python(plant)
    assert plant.x[8] == 0.0 and plant.ground.support != (0.0, 0.0, 0.0)  # it landed


def test_the_derivative_at_a_nonzero_state_is_eqs_1_to_5_worked_by_hand():
    """Every term of (1)–(5) non-zero (drags and inertias made large enough to matter),
    against the equations of the docstring in matrix form: η̇ = R_T(η)⁻¹ ξ (2),
    J ξ̇ = τ − ξ × J_r Ω z₃ − d_η η̇ − ξ × J ξ, v̇ = R(η) z₃ u_th/m − g z₃ − d_p v/m."""
    veh = replace(
        load_vehicle(),
        inertia=(4.9e-3, 5.6e-3, 8.8e-3),
        translational_drag=(0.05, 0.08, 0.11),
        rotational_drag=(2e-3, 3e-3, 4e-3),
        rotor_inertia=3.4e-4,
    )
    P = pack_vehicle(veh)
    phi, theta, psi = 0.3, -0.2, 0.5
    xi = np.array([0.4, -0.6, 0.2])  # p, q, r
    v = np.array([1.5, -0.7, 0.3])
    x = np.array([phi, theta, psi, *xi, 3.0, -2.0, 5.0, *v])
    omega = np.array([610.0, 590.0, 640.0, 575.0])
    d_inner, d_outer = (0.1, -0.2, 0.3), (-0.4, 0.5, -0.6)

    # (5) for the plus layout of Table 1 (rotors at 0°, −90°, 180°, 90°), and (4a)'s J_r Ω
    b, k, arm, m, g = (
        veh.thrust_coefficient,
        veh.drag_coefficient,
        veh.arm_length,
        veh.mass,
        veh.gravity,
    )
    w2 = omega**2
    u_th = b * w2.sum()
    tau = np.array(
        [arm * b * (w2[3] - w2[1]), arm * b * (w2[2] - w2[0]), k * (w2[1] + w2[3] - w2[0] - w2[2])]
    )
    rotors = veh.rotor_inertia * (omega[0] - omega[1] + omega[2] - omega[3])
    got_wrench = wrench(omega, P)
    np.testing.assert_allclose(got_wrench[:4], [u_th, *tau], rtol=1e-12)
    assert got_wrench[4] == pytest.approx(rotors, rel=1e-14)

    sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    r_t = np.array([[1.0, 0.0, -st], [0.0, cf, ct * sf], [0.0, -sf, ct * cf]])  # (2)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cf, -sf], [0.0, sf, cf]])
    ry = np.array([[ct, 0.0, st], [0.0, 1.0, 0.0], [-st, 0.0, ct]])
    rz = np.array([[cp, -sp, 0.0], [sp, cp, 0.0], [0.0, 0.0, 1.0]])
    z3 = np.array([0.0, 0.0, 1.0])
    J = np.diag(veh.inertia)
    eta_dot = np.linalg.solve(r_t, xi)  # (1a)
    f_g = np.cross(xi, rotors * z3)  # (4a)
    f_a = np.diag(veh.rotational_drag) @ eta_dot  # (4b)
    xi_dot = np.linalg.solve(J, tau - f_g - f_a - np.cross(xi, J @ xi)) + d_inner  # (1b), (3a)
    v_dot = (  # (1d), (3b)
        (rz @ ry @ rx) @ z3 * u_th / m - g * z3 - np.diag(veh.translational_drag) @ v / m + d_outer
    )
    expected = np.concatenate([eta_dot, xi_dot, v, v_dot])  # (1c): ṗ = v

    got = derivative(x, got_wrench, d_inner, d_outer, P)
    assert got.shape == (12,) and got.dtype == np.float64
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    assert np.all(np.abs(expected) > 1e-3)  # no term of the state derivative is trivially zero
    # the shell hands the same numbers back as a list
    shell = Quadrotor(veh, DT)
    assert shell.derivative(list(x), tuple(got_wrench), d_inner, d_outer) == got.tolist()


@pytest.mark.parametrize(("time_constant", "substeps"), [(0.0, 1), (0.03, 3)])
def test_the_kernel_step_is_the_shell_step(time_constant, substeps):
    """`step` on explicit arrays, the command as an array, flies bit for bit the flight of
    `Quadrotor.step` with tuples: airborne, against the motor limits, and down onto the
    ground."""
    veh = replace(load_vehicle(), motors=MotorParams(100.0, 1100.0, time_constant))
    shell = Quadrotor(veh, DT, substeps)
    x = np.array([0.1, -0.05, 0.4, 0.3, -0.2, 0.1, 1.0, 2.0, 0.3, 0.4, -0.2, 0.0])
    omega = np.full(4, 300.0)
    shell.reset(x.tolist(), omega.tolist())
    P, G = pack_vehicle(veh), pack_ground(veh)
    support, work = np.zeros(3), np.empty(STEP_WORK_SIZE)
    rng = np.random.default_rng(11)
    touched = False
    for n in range(600):
        cmd = veh.hover_omega * (1.02 + 0.05 * rng.standard_normal(4))
        if n % 97 == 0:
            cmd[0] = 2000.0  # above ω_max: clipped
        if n >= 400:
            cmd[:] = 0.0  # motors off: down onto the ground
        d_inner, d_outer = tuple(rng.uniform(-0.5, 0.5, 3)), tuple(rng.uniform(-1, 1, 3))
        step(x, omega, cmd, d_inner, d_outer, DT, substeps, P, G, support, work)
        shell.step(tuple(cmd.tolist()), d_inner, d_outer)
        assert shell.x == x.tolist()
        assert shell.omega == omega.tolist()
        assert shell.ground.support == tuple(support.tolist())
        touched |= support[2] != 0.0
    s = shell.state()
    assert s.t == pytest.approx(600 * DT)
    assert [*s.attitude, *s.rates, *s.position, *s.velocity] == x.tolist()
    assert touched and x[8] == 0.0  # it landed


def test_the_one_call_shortcuts_are_the_steps_they_stand_for():
    """`acceleration` is `derivative`'s v̇ under the clipped command, and `run_from` is
    `reset` then `run`, bit for bit (the predictor and the estimator use them)."""
    veh = load_vehicle()
    model, other = Quadrotor(veh, DT), Quadrotor(veh, DT)
    x = (0.1, -0.05, 0.4, 0.3, -0.2, 0.1, 1.0, 2.0, 0.3, 0.4, -0.2, 0.5)
    omega = (300.0, 2000.0, 310.0, 0.0)  # one above ω_max: clipped
    d = model.derivative(x, model.wrench_of(omega), (0.0,) * 3, (0.0,) * 3)
    assert model.acceleration(x, omega) == (d[9], d[10], d[11])
    commands = np.array([[420.0, 430.0, 410.0, 425.0], [1200.0, 0.0, 400.0, 400.0]])
    other.reset(x, omega)
    other.disturbance_outer = (0.5, 0.0, 0.0)  # left over: reset clears it
    other.reset(x, omega)
    other.run(commands, (0.0,) * 3, (0.3, -0.2, 0.1))
    assert model.run_from(x, omega, commands, (0.3, -0.2, 0.1)) == tuple(other.x)
    assert model.t == other.t and model.omega == other.omega


# Run twice: compiled in this process, and by the interpreter in a child with
# NUMBA_DISABLE_JIT=1. Flights A and B are compared bit for bit. In flight C the vehicle
# slides on the ground, where the friction takes |v_xy| = hypot(vx, vy): compiled, that is
# libm's hypot, interpreted CPython's own, which differ in the last bit now and then.
SCRIPT = """
from dataclasses import replace

import numpy as np
from numba.core import config

from quadctl.model.dynamics import STEP_WORK_SIZE, Quadrotor, derivative, pack_vehicle, step, wrench
from quadctl.model.ground import pack_ground
from quadctl.params import GroundParams, MotorParams, load_vehicle


def run():
    base = load_vehicle()
    rng = np.random.default_rng(5)
    out = {"disabled": config.DISABLE_JIT, "compiled": hasattr(step, "py_func")}
    # A: airborne, with the motor lag, 2 substeps and disturbances, the kernel itself
    veh = replace(base, motors=MotorParams(0.0, 1100.0, 0.02), ground=GroundParams(enabled=False))
    P, G = pack_vehicle(veh), pack_ground(veh)
    x = np.array([0.2, -0.1, 0.3, 0.5, -0.4, 0.3, 0.0, 0.0, 1.0, 0.3, 0.1, -0.2])
    omega, support, work = np.full(4, veh.hover_omega), np.zeros(3), np.empty(STEP_WORK_SIZE)
    flight = []
    for _ in range(100):
        cmd = tuple(veh.hover_omega * (1.0 + 0.1 * rng.standard_normal(4)))
        d_inner, d_outer = tuple(rng.uniform(-1, 1, 3)), tuple(rng.uniform(-2, 2, 3))
        step(x, omega, cmd, d_inner, d_outer, 0.002, 2, P, G, support, work)
        flight.append(x.tolist() + omega.tolist())
    flight.append(derivative(x, wrench(omega, P), (0.1, 0.2, 0.3), (0.0, 0.0, 0.0), P).tolist())
    out["A"] = flight
    # B: the shell on the ground: at rest at idle, a lift-off, then dropped tilted and
    # spinning onto its legs with the motors off (no horizontal motion: no sliding)
    plant = Quadrotor(base, 0.002)
    flight = []
    for n in range(300):
        if n == 150:
            plant.reset([0.3, -0.2, 0.1, 2.0, -1.0, 0.5, 0.0, 0.0, 0.05, 0.0, 0.0, -0.5])
        w = base.motors.idle_speed if n < 50 else 1.1 * base.hover_omega if n < 150 else 0.0
        plant.step((w, w, w, w))
        flight.append(plant.x + list(plant.ground.support))
    out["B"] = flight
    # C: a drop that lands sliding at 1 m/s and stops by friction
    plant.reset([0.1, -0.08, 0.3, 0.5, 0.0, 0.2, 0.0, 0.0, 0.2, 1.0, 0.5, 0.0])
    flight = []
    for _ in range(200):
        plant.step((0.0, 0.0, 0.0, 0.0))
        flight.append(plant.x + list(plant.ground.support))
    out["C"] = flight
    return out
"""


def _interpreted() -> dict:
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    code = SCRIPT + "\nimport json\nprint(json.dumps(run()))\n"
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_the_compiled_kernels_are_their_source_run_by_the_interpreter():
    namespace: dict = {}
    exec(SCRIPT, namespace)
    compiled = namespace["run"]()
    interpreted = _interpreted()
    assert compiled["compiled"] and not compiled["disabled"]
    assert interpreted["disabled"] and not interpreted["compiled"]
    for part in ("A", "B"):
        assert compiled[part] == interpreted[part], f"flight {part}"
    np.testing.assert_allclose(compiled["C"], interpreted["C"], rtol=1e-12, atol=1e-12)
    b = np.array(compiled["B"])
    assert np.all(b[:50, 8] == 0.0) and b[149, 8] > 0.02  # rested at idle, then lifted off
    assert b[-1, 8] == 0.0 and np.all(b[150:, 6:8] == 0.0)  # landed, without sliding
    assert np.abs(b[-1, [0, 1, 3, 4, 5]]).max() < 0.03  # settling level on its legs
    c = np.array(compiled["C"])
    assert c[-1, 8] == 0.0 and c[-1, 9] == c[-1, 10] == 0.0  # slid to a stop
