"""Offline runs: the paper's scenarios flown in one process, no network (section IV)."""

from __future__ import annotations

import collections
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from quadctl.control import CascadedController
from quadctl.metrics import flight_metrics
from quadctl.model.disturbances import for_scenario
from quadctl.model.dynamics import Quadrotor
from quadctl.params import Gains, VehicleParams
from quadctl.record import Recorder
from quadctl.state import VehicleState
from quadctl.trajectory import Helix

SCENARIOS = (1, 2, 3)
PAPER_DURATION_S = 30.0


#: A run whose position error grows past this, or whose state is no longer finite, has
#: diverged: it is stopped there.
DIVERGED_M = 10.0


@dataclass(frozen=True)
class RunSettings:
    scenario: int = 1
    seed: int = 0
    duration: float = PAPER_DURATION_S
    substeps: int = 1  # RK4 substeps per control period
    disturbance_amplitude: float = 1.0  # × the scenario's bounds
    disturbance_correlation: float = 1.0  # scenario III's gust correlation time, s


@dataclass(frozen=True)
class Sensing:
    """What the controller sees of the true state: Gaussian noise (σ per axis of
    position, velocity, attitude, rates; seeded) and a fixed delay of whole periods."""

    position_noise: float = 0.0
    velocity_noise: float = 0.0
    attitude_noise: float = 0.0
    rate_noise: float = 0.0
    delay_steps: int = 0
    seed: int = 0

    @property
    def noisy(self) -> bool:
        return any((self.position_noise, self.velocity_noise, self.attitude_noise,
                    self.rate_noise))  # fmt: skip


PERFECT = Sensing()


class _Sensor:
    """The state the controller is given: the true one `delay_steps` periods old (the
    first state until then), with noise added; the reference stays the flight's time."""

    def __init__(self, sensing: Sensing):
        self.sensing = sensing
        self._rng = np.random.default_rng(sensing.seed)
        self._sigma = np.repeat(
            [sensing.position_noise, sensing.velocity_noise, sensing.attitude_noise,
             sensing.rate_noise], 3,
        )  # fmt: skip
        self._past: collections.deque[VehicleState] = collections.deque()

    def __call__(self, state: VehicleState) -> VehicleState:
        past = self._past  # the last delay_steps + 1 states: the oldest is seen
        past.append(state)
        if len(past) > self.sensing.delay_steps + 1:
            past.popleft()
        seen = past[0]
        if not self.sensing.noisy:
            return seen
        n = (self._rng.standard_normal(12) * self._sigma).tolist()
        p, v, a, r = seen.position, seen.velocity, seen.attitude, seen.rates
        return VehicleState(
            seen.t,
            (p[0] + n[0], p[1] + n[1], p[2] + n[2]),
            (v[0] + n[3], v[1] + n[4], v[2] + n[5]),
            (a[0] + n[6], a[1] + n[7], a[2] + n[8]),
            (r[0] + n[9], r[1] + n[10], r[2] + n[11]),
        )


@dataclass
class RunResult:
    metrics: dict
    recorder: Recorder
    wall_time_s: float
    diverged: bool = False


def fly_offline(
    vehicle: VehicleParams,
    gains: Gains,
    settings: RunSettings,
    progress: Callable[[float, float], None] | None = None,
    plant_vehicle: VehicleParams | None = None,
    sensing: Sensing = PERFECT,
    observe: bool = True,
    law=None,
) -> RunResult:
    """Fly the helix of section IV from rest at the origin; `progress(t, duration)` is
    called once per simulated second. The controller is built for `vehicle`; the plant
    flies `plant_vehicle` (default the same: a campaign's dispersed vehicle otherwise) and
    the controller sees its state through `sensing`. A run that diverges (position error
    beyond `DIVERGED_M`, or a state no longer finite) stops there, `diverged` set.
    `observe` False skips the disturbance observer (passive: the flight is the same).
    `law`: another control law to fly (`quadctl.control.laws.make_law`) instead of the
    paper's with `gains`."""
    controller = law if law is not None else CascadedController(vehicle, gains, observe)
    dt = controller.dt
    plant = Quadrotor(plant_vehicle or vehicle, dt, settings.substeps)
    disturbance = for_scenario(
        settings.scenario, dt, settings.seed, settings.disturbance_amplitude,
        settings.disturbance_correlation,
    )  # fmt: skip
    sense = None if sensing == PERFECT else _Sensor(sensing)
    path = Helix()
    recorder = Recorder()
    steps = round(settings.duration / dt)
    state = plant.state()
    controller.reset(state, path.sample(state.t))
    per_second = max(1, round(1.0 / dt))
    diverged = False
    limit = DIVERGED_M * DIVERGED_M
    start = time.perf_counter()
    for k in range(1, steps + 1):
        state = plant.state()
        ref = path.sample(state.t)
        out = controller.step(state if sense is None else sense(state), ref)
        recorder.append(state, ref, out)
        p, pd = state.position, ref.position
        e2 = (pd[0] - p[0]) ** 2 + (pd[1] - p[1]) ** 2 + (pd[2] - p[2]) ** 2
        if not e2 < limit:  # also NaN
            diverged = True
            break
        plant.step(out.omega, *disturbance.sample())
        if progress is not None and k % per_second == 0:
            progress(plant.t, settings.duration)
    wall = time.perf_counter() - start
    metrics = flight_metrics(recorder.arrays(), dt)
    metrics["wall_time_s"] = wall
    metrics["realtime_factor"] = settings.duration / wall if wall > 0 else None
    return RunResult(metrics, recorder, wall, diverged)
