"""Offline runs: the paper's scenarios flown in one process, no network (section IV)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from plant.disturbances import for_scenario
from plant.dynamics import Quadrotor
from quadctl.control import CascadedController
from quadctl.offline.metrics import flight_metrics
from quadctl.params import Gains, VehicleParams
from quadctl.record import Recorder
from quadctl.trajectory import Helix

SCENARIOS = (1, 2, 3)
PAPER_DURATION_S = 30.0


@dataclass(frozen=True)
class RunSettings:
    scenario: int = 1
    seed: int = 0
    duration: float = PAPER_DURATION_S
    substeps: int = 1  # RK4 substeps per control period


@dataclass
class RunResult:
    metrics: dict
    recorder: Recorder
    wall_time_s: float


def fly_offline(
    vehicle: VehicleParams,
    gains: Gains,
    settings: RunSettings,
    progress: Callable[[float, float], None] | None = None,
) -> RunResult:
    """Fly the helix of section IV from rest at the origin; `progress(t, duration)` is
    called once per simulated second."""
    controller = CascadedController(vehicle, gains)
    dt = controller.dt
    plant = Quadrotor(vehicle, dt, settings.substeps)
    disturbance = for_scenario(settings.scenario, dt, settings.seed)
    path = Helix()
    recorder = Recorder()
    steps = round(settings.duration / dt)
    state = plant.state()
    controller.reset(state, path.sample(state.t))
    per_second = max(1, round(1.0 / dt))
    start = time.perf_counter()
    for k in range(1, steps + 1):
        state = plant.state()
        ref = path.sample(state.t)
        out = controller.step(state, ref)
        recorder.append(state, ref, out)
        plant.step(out.omega, *disturbance.sample())
        if progress is not None and k % per_second == 0:
            progress(plant.t, settings.duration)
    wall = time.perf_counter() - start
    metrics = flight_metrics(recorder.arrays(), dt)
    metrics["wall_time_s"] = wall
    metrics["realtime_factor"] = settings.duration / wall if wall > 0 else None
    return RunResult(metrics, recorder, wall)
