"""Tests for the controller daemon's pure core (quadctl.flight) and the plant's accelerometer."""

from __future__ import annotations

import itertools
import math
import threading

import numpy as np
import pytest

from bridge.schemas import SetpointCommand
from quadctl.flight.computer import FlightComputer
from quadctl.model.dynamics import Quadrotor
from quadctl.offline.simulate import RunSettings, fly_offline
from quadctl.params import load_gains, load_vehicle
from quadctl.state import VehicleState, rotation

VEHICLE = load_vehicle()
GAINS = load_gains()


def step(fc, state):
    """Lockstep: measure the state and answer it at its own time."""
    fc.measure(state)
    return fc.command(state.t)


def at(t, position=(0.0, 0.0, 0.0), yaw=0.0):
    return VehicleState(t, position, (0.0, 0.0, 0.0), (0.0, 0.0, yaw), (0.0, 0.0, 0.0))


def test_hover_holds_the_first_state():
    fc = FlightComputer(VEHICLE, GAINS, "hover")
    step(fc, at(3.0, (1.0, 2.0, 3.0), yaw=0.4))
    assert fc.references.active.position == (1.0, 2.0, 3.0)
    assert fc.reference.yaw == pytest.approx(0.4)
    assert fc.t == 3.0


def test_helix_starts_at_the_first_state_time():
    fc = FlightComputer(VEHICLE, GAINS, "helix")
    step(fc, at(7.5))
    assert fc.references.active.first.t0 == 7.5
    assert fc.reference.position == pytest.approx((1.0, 0.0, 1.0))


def test_flight_computer_reproduces_the_offline_loop():
    """Same law, same trajectory, same plant: FlightComputer is fly_offline's loop body."""
    offline = fly_offline(VEHICLE, GAINS, RunSettings(duration=1.0)).recorder.arrays()
    fc = FlightComputer(VEHICLE, GAINS, "helix")
    plant = Quadrotor(VEHICLE, fc.dt)
    omegas = []
    for _ in range(len(offline["t"])):
        out = step(fc, plant.state())
        omegas.append(out.omega)
        plant.step(out.omega)
    assert omegas == [tuple(row) for row in offline["omega"].tolist()]


def test_an_open_ended_helix_stops_smoothly_after_the_papers_30_s():
    fc = FlightComputer(VEHICLE, GAINS, "helix")
    step(fc, at(0.0))
    refs = fc.references
    samples = [refs.active.sample(k * 0.01) for k in range(2500, 6000)]  # 25 s to 60 s
    speeds = [math.dist(r.velocity, (0.0, 0.0, 0.0)) for r in samples]
    assert speeds[0] > 3.0 and speeds[-1] == 0.0  # flying at 25 s, at rest by 60 s
    steps = [math.dist(a.position, b.position) for a, b in itertools.pairwise(samples)]
    assert max(steps) < 0.2  # 0.01 s apart: under 20 m/s, no jump at the switch to braking
    assert abs(samples[-1].position[0]) < 100 and abs(samples[-1].position[1]) < 100
    fc.close()


def test_commands_before_the_first_state_are_refused():
    fc = FlightComputer(VEHICLE, GAINS, "helix")
    results = []
    worker = threading.Thread(
        target=fc.submit,
        args=("setpoint", SetpointCommand((0.0, 0.0, 5.0)), lambda *r: results.append(r)),
    )
    worker.start()
    worker.join()
    assert results == [(False, "not flying yet: no state from the plant")]
    step(fc, at(0.0))
    assert fc.mode == "helix"
    fc.close()


def test_a_command_in_flight_never_jumps_the_reference():
    fc = FlightComputer(VEHICLE, GAINS, "hover")
    dt = fc.dt
    step(fc, at(0.0, (0.0, 0.0, 2.0)))
    refs = [fc.reference]
    done = threading.Event()
    fc.submit("setpoint", SetpointCommand((3.0, -4.0, 2.0), yaw=1.0), lambda ok, e: done.set())
    t = dt
    for _ in range(6000):
        step(fc, at(t, (0.0, 0.0, 2.0)))
        refs.append(fc.reference)
        t += dt
        if not done.is_set():
            done.wait(0.0005)
    assert fc.mode == "setpoint"
    for a, b in itertools.pairwise(refs):
        for i in range(3):
            assert abs(b.position[i] - a.position[i]) < 5.0 * dt  # the speed limit is 5 m/s
            assert abs(b.velocity[i] - a.velocity[i]) < 5.0 * dt  # accel under 5 m/s²
        assert abs(b.yaw - a.yaw) < 0.01
    assert refs[-1].position == pytest.approx((3.0, -4.0, 2.0))
    assert refs[-1].velocity == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert refs[-1].yaw == pytest.approx(1.0)
    fc.close()


def test_specific_force_is_the_models_acceleration_seen_from_the_body():
    """Against the whole derivative of (1)–(5): Rᵀ(η)(v̇ + g z₃), at random states, motor
    speeds and disturbances."""
    rng = np.random.default_rng(4)
    plant = Quadrotor(VEHICLE, 0.002)
    for _ in range(50):
        x = list(rng.uniform(-1.0, 1.0, 12) * [0.8, 0.8, 3.0, 3, 3, 3, 0, 0, 0, 2, 2, 2])
        plant.reset(x=x, omega=list(rng.uniform(0.0, 1100.0, 4)))
        plant.disturbance_inner = tuple(rng.uniform(-1, 1, 3))
        plant.disturbance_outer = tuple(rng.uniform(-2, 2, 3))
        d = plant.derivative(
            plant.x, plant.wrench(plant.omega), plant.disturbance_inner, plant.disturbance_outer
        )
        accel = np.add(d[9:12], (0.0, 0.0, VEHICLE.gravity))
        expected = np.array(rotation(tuple(x[:3]))).T @ accel
        assert plant.specific_force() == pytest.approx(expected, abs=1e-9)


def test_specific_force_at_hover_and_tilted():
    plant = Quadrotor(VEHICLE, 0.002)
    w = VEHICLE.hover_omega
    plant.reset(omega=[w] * 4)
    plant.step([w] * 4)
    assert plant.specific_force() == pytest.approx((0.0, 0.0, VEHICLE.gravity), abs=1e-6)
    # Free fall reads zero, whatever the attitude.
    x = [0.3, -0.2, 1.0] + [0.0] * 9
    plant.reset(x=x, omega=[0.0] * 4)
    assert plant.specific_force() == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    # Motors on, tilted: the thrust stays on the body z axis, drag aside.
    plant.reset(x=x, omega=[w] * 4)
    fx, fy, fz = plant.specific_force()
    assert (fx, fy) == pytest.approx((0.0, 0.0), abs=1e-6)
    assert fz == pytest.approx(VEHICLE.gravity, rel=1e-6)
    assert math.isfinite(fz)


@pytest.mark.parametrize("law", ["bsmc", "pid", "se3"])
def test_a_record_row_from_the_laws_frame_is_the_row_of_what_it_was_given(law):
    """`record_row` (the controller's record, read from the law's frame) gives the bytes
    `Recorder.append` writes of the state seen, the reference and the output, at every
    command the law computed, predicted ahead or not; and None when it computed none
    (disarmed on the ground)."""
    from quadctl.control.laws import load_law_gains_of
    from quadctl.record import Recorder

    gains = load_law_gains_of(law, None)
    fc = FlightComputer(VEHICLE, gains, "helix", lockstep=False, law=law)
    plant = Quadrotor(VEHICLE, fc.dt)
    by_values, by_frame = Recorder(), Recorder()
    for k in range(600):
        state = plant.state()
        fc.measure(state)
        out = fc.command(state.t + (fc.dt if k % 3 else 0.0))
        by_values.append(fc.seen, fc.reference, out)
        by_frame.add_row(fc.record_row())
        plant.step(out.omega)
    assert bytes(by_frame._data) == bytes(by_values._data)
    grounded = FlightComputer(VEHICLE, gains, "hover", on_ground=True, law=law)
    step(grounded, at(0.0))
    assert grounded.record_row() is None
