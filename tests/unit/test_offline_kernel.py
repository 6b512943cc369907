"""The compiled offline loop (issue 22) against the loop it replaces: `fly_offline` flies
law, model, sensing and recording in one kernel a simulated second a call, and its record
must be, column for column and to the last bit, that of the step-by-step loop over the
shells written out below (`reference_flight`: the helix sampled by `Helix`, the law's
`step`, `Quadrotor.step` under `sample()`'s disturbances, the `Sensor`, `Recorder.append`)
— every law, scenarios I–III, a dispersed plant, noisy and delayed sensing, a diverging
run, and the progress it reports. Its parts likewise: the disturbances' `samples(n)`, the
sensor's `noise(n)` and the compiled helix against what they batch."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from quadctl.control.laws import law_names, make_law
from quadctl.control.vectors import entry_point
from quadctl.model.disturbances import DrydenGust, NoDisturbance, WhiteNoise, for_scenario
from quadctl.model.dynamics import Quadrotor
from quadctl.offline.simulate import (
    DIVERGED_M,
    LAW_KERNELS,
    PERFECT,
    RunSettings,
    Sensing,
    Sensor,
    fly_offline,
    law_kind,
)
from quadctl.params import load_vehicle
from quadctl.record import COLUMNS, Recorder
from quadctl.trajectory import Helix, helix_kernel

VEHICLE = load_vehicle()
# a campaign's dispersed vehicle: heavier, other inertia, a motor lag
DISPERSED = replace(
    VEHICLE,
    mass=VEHICLE.mass * 1.08,
    inertia=tuple(j * f for j, f in zip(VEHICLE.inertia, (0.9, 1.1, 1.05), strict=True)),
    motors=replace(VEHICLE.motors, time_constant=0.012),
)
SENSING = Sensing(position_noise=0.01, velocity_noise=0.02, attitude_noise=0.003,
                  rate_noise=0.01, delay_steps=3, seed=11)  # fmt: skip
DIVERGING = Sensing(position_noise=0.5, rate_noise=2.0, delay_steps=40, seed=3)


def reference_flight(law, settings, plant_vehicle=None, sensing=PERFECT, progress=None):
    """fly_offline as it was before it was compiled: one Python step at a time over the
    shells. (record's columns, diverged)"""
    dt = law.dt
    plant = Quadrotor(plant_vehicle or VEHICLE, dt, settings.substeps)
    disturbance = for_scenario(settings.scenario, dt, settings.seed,
                               settings.disturbance_amplitude,
                               settings.disturbance_correlation)  # fmt: skip
    sense = None if sensing == PERFECT else Sensor(sensing)
    path = Helix()
    recorder = Recorder()
    state = plant.state()
    law.reset(state, path.sample(state.t))
    per_second = round(1.0 / dt)
    diverged = False
    for k in range(1, round(settings.duration / dt) + 1):
        state = plant.state()
        ref = path.sample(state.t)
        out = law.step(state if sense is None else sense(state), ref)
        recorder.append(state, ref, out)
        p, pd = state.position, ref.position
        if not (pd[0] - p[0]) ** 2 + (pd[1] - p[1]) ** 2 + (pd[2] - p[2]) ** 2 < DIVERGED_M**2:
            diverged = True
            break
        plant.step(out.omega, *disturbance.sample())
        if progress is not None and k % per_second == 0:
            progress(plant.t, settings.duration)
    return recorder.arrays(), diverged


def bitwise_equal(a, b) -> bool:
    """The same values to the bit (−0.0 ≠ 0.0, a NaN equal to the same NaN)."""
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def assert_same_record(got: dict, want: dict) -> None:
    assert list(got) == list(want) == list(COLUMNS)
    for name in COLUMNS:
        assert bitwise_equal(got[name], want[name]), name


def test_every_law_flies_compiled():
    """Each law of the table is flown by the compiled loop, through the kernel its shell
    calls (a new law not in LAW_KERNELS would fly step by step: this test names it)."""
    for name in law_names():
        law = make_law(name, VEHICLE, None, 3)
        kind = law_kind(law)
        assert kind is not None, name
        assert law._kernel is entry_point(LAW_KERNELS[kind])


@pytest.mark.parametrize("name", law_names())
@pytest.mark.parametrize(("scenario", "seed"), [(1, 0), (2, 4), (3, 0), (3, 7)])
def test_the_compiled_loop_is_the_stepwise_loop(name, scenario, seed):
    """2.5 s: two whole chunks of a second and a part, bit for bit, and the law's state
    after them."""
    settings = RunSettings(scenario, seed, 2.5)
    law = make_law(name, VEHICLE, None, scenario)
    result = fly_offline(VEHICLE, None, settings, law=law)
    reference = make_law(name, VEHICLE, None, scenario)
    want, diverged = reference_flight(reference, settings)
    assert_same_record(result.recorder.arrays(), want)
    assert result.diverged is diverged is False
    assert len(result.recorder) == 1250
    assert bitwise_equal(law.frame.array, reference.frame.array)


@pytest.mark.parametrize("name", law_names())
def test_the_paper_flight_whole(name):
    """Scenario III's 30 s, 15,000 steps, bit for bit (the golden fixtures: within 1e-9)."""
    settings = RunSettings(3, 4, 30.0)
    result = fly_offline(VEHICLE, None, settings, law=make_law(name, VEHICLE, None, 3))
    want, diverged = reference_flight(make_law(name, VEHICLE, None, 3), settings)
    assert len(result.recorder) == 15_000 and not result.diverged and not diverged
    assert_same_record(result.recorder.arrays(), want)


@pytest.mark.parametrize("name", law_names())
def test_a_dispersed_plant_seen_through_noise_and_delay(name):
    """The campaign's case: a plant that is not the controller's vehicle, two RK4
    substeps, scaled and slower gusts, noisy sensing three periods late (the delay across
    the chunks' seams)."""
    settings = RunSettings(3, 5, 2.2, substeps=2, disturbance_amplitude=0.7,
                           disturbance_correlation=0.5)  # fmt: skip
    result = fly_offline(VEHICLE, None, settings, plant_vehicle=DISPERSED, sensing=SENSING,
                         law=make_law(name, VEHICLE, None, 3))  # fmt: skip
    want, diverged = reference_flight(make_law(name, VEHICLE, None, 3), settings, DISPERSED,
                                      SENSING)  # fmt: skip
    assert_same_record(result.recorder.arrays(), want)
    assert not result.diverged and not diverged


@pytest.mark.parametrize("name", law_names())
def test_a_diverging_run_stops_where_the_stepwise_loop_stops(name):
    settings = RunSettings(2, 0, 30.0)
    result = fly_offline(VEHICLE, None, settings, sensing=DIVERGING,
                         law=make_law(name, VEHICLE, None, 2))  # fmt: skip
    want, diverged = reference_flight(make_law(name, VEHICLE, None, 2), settings,
                                      sensing=DIVERGING)  # fmt: skip
    assert result.diverged and diverged
    rec = result.recorder.arrays()
    assert 500 < len(rec["t"]) < 15_000  # past the first chunk, well before the end
    assert_same_record(rec, want)
    error = np.linalg.norm(rec["position_d"][-1] - rec["position"][-1])
    assert not error < DIVERGED_M  # the last row is the one that diverged
    assert np.all(np.linalg.norm(rec["position_d"][:-1] - rec["position"][:-1], axis=1)
                  < DIVERGED_M)  # fmt: skip
    assert result.metrics["realtime_factor"] > 0


def test_the_paper_law_with_gains_and_without_the_observer():
    """fly_offline's own controller (gains, observe) rather than a `law`."""
    from quadctl.control import CascadedController
    from quadctl.params import load_gains

    gains = load_gains("tuned", 3)
    for observe in (True, False):
        settings = RunSettings(3, 2, 1.3)
        got = fly_offline(VEHICLE, gains, settings, observe=observe).recorder.arrays()
        want, _ = reference_flight(CascadedController(VEHICLE, gains, observe), settings)
        assert_same_record(got, want)


def test_progress_once_per_simulated_second():
    calls, want = [], []
    law = make_law("bsmc", VEHICLE, None, 3)
    fly_offline(VEHICLE, None, RunSettings(3, 0, 3.3), lambda t, d: calls.append((t, d)),
                law=law)  # fmt: skip
    reference_flight(make_law("bsmc", VEHICLE, None, 3), RunSettings(3, 0, 3.3),
                     progress=lambda t, d: want.append((t, d)))  # fmt: skip
    assert calls == want and [round(t, 9) for t, _ in calls] == [1.0, 2.0, 3.0]
    assert all(d == 3.3 for _, d in calls)


class _Wrapped:
    """A law that is no FramedLaw (its step in Python): flown step by step."""

    def __init__(self, law):
        self.law, self.dt = law, law.dt

    def reset(self, state, ref):
        self.law.reset(state, ref)

    def step(self, state, ref):
        return self.law.step(state, ref)


def test_a_law_of_another_kind_flies_step_by_step_to_the_same_record():
    settings = RunSettings(2, 1, 1.5)
    wrapped = _Wrapped(make_law("pid", VEHICLE, None, 2))
    assert law_kind(wrapped) is None
    slow = fly_offline(VEHICLE, None, settings, sensing=SENSING, law=wrapped)
    fast = fly_offline(VEHICLE, None, settings, sensing=SENSING,
                       law=make_law("pid", VEHICLE, None, 2))  # fmt: skip
    assert_same_record(slow.recorder.arrays(), fast.recorder.arrays())
    assert slow.metrics.keys() == fast.metrics.keys()


def test_a_flight_of_no_steps():
    result = fly_offline(
        VEHICLE, None, RunSettings(3, 0, 0.0), law=make_law("se3", VEHICLE, None, 3)
    )
    assert len(result.recorder) == 0 and not result.diverged


@pytest.mark.parametrize(
    "make",
    [
        lambda: NoDisturbance(),
        lambda: WhiteNoise(1.0, 1.0, seed=3),
        lambda: WhiteNoise(0.0, 0.4, seed=3),
        lambda: DrydenGust(1.0, 2.0, seed=3, dt=0.002),
        lambda: DrydenGust(0.5, 1.5, seed=9, dt=0.002, correlation_time=0.2),
    ],
)
def test_samples_are_the_samples_sample_gives(make):
    """Batched and one at a time, mixed, across the 1,024-row blocks of draws."""
    one, many = make(), make()
    want = np.array([np.concatenate(one.sample()) for _ in range(3000)])
    got = np.concatenate([
        many.samples(7),
        np.array([np.concatenate(many.sample()) for _ in range(5)]),
        many.samples(1500),
        many.samples(0),
        np.array([np.concatenate(many.sample()) for _ in range(600)]),
        many.samples(888),
    ])  # fmt: skip
    assert bitwise_equal(got, want)
    assert bitwise_equal(many.samples(3), [np.concatenate(one.sample()) for _ in range(3)])


def test_the_sensor_noise_is_the_noise_it_adds():
    states = [Quadrotor(VEHICLE, 0.002).state()] * 40
    one, batched = Sensor(SENSING), Sensor(SENSING)
    seen = [one(s) for s in states]
    noise = np.concatenate([batched.noise(15), batched.noise(25)])
    s = states[0]
    for k, n in enumerate(noise.tolist()):
        p = seen[k]
        assert p.position == tuple(a + b for a, b in zip(s.position, n[0:3], strict=True))
        assert p.velocity == tuple(a + b for a, b in zip(s.velocity, n[3:6], strict=True))
        assert p.attitude == tuple(a + b for a, b in zip(s.attitude, n[6:9], strict=True))
        assert p.rates == tuple(a + b for a, b in zip(s.rates, n[9:12], strict=True))
    assert Sensor(Sensing(delay_steps=2)).noise(10).shape == (0, 12)


def test_the_compiled_helix_is_the_helix():
    """At the flight's clock (dt added up, 30 s) and at random times, from two origins."""
    rng = np.random.default_rng(1)
    clock, t = [], 0.0
    for _ in range(15_000):  # 0.0, dt, dt + dt, ... as the plant's clock adds it up
        clock.append(t)
        t += 0.002
    times = clock + rng.uniform(-50.0, 200.0, 2000).tolist()
    for t0, origin in ((0.0, (0.0, 0.0, 0.0)), (1.25, (3.0, -2.5, 0.75))):
        path = Helix(t0, origin)
        want = [_flat(path.sample(t)) for t in times]
        got = [_flat(helix_kernel(t - t0, *origin)) for t in times]
        assert bitwise_equal(got, want)


def _flat(ref) -> list[float]:
    (p, v, a, yaw) = ref
    return [*p, *v, *a, yaw]
