"""A campaign's runs flown as blocks (issue 23): one law, many vehicles, one compiled call.

`fly_block(spec, gains, indices)` sets up each run as `fly_offline` would (the nominal
vehicle's law with the gain set, reset at the start; the run's dispersed plant, its
disturbance stream and sensor), packs them into one row per run of each array, and steps
the whole block a simulated second a call through `quadctl.offline.simulate.fly_block`:
the same `fly_chunk` kernel, per run, with no record, the metrics accumulated as it flies
(`quadctl.metrics.metrics_row`). What the kernel cannot draw bit for bit comes from
Python a second at a time, from each run's own seeded streams in the same order as a
single flight (the disturbances' `samples(n)`, the sensor's `noise(n)`). So a run's
metrics in a block are, to the last bit, those of the same run flown alone. A run stops
where it diverges; the block goes on with the others. A law with no frame kernel flies
each run by `fly_offline`, step by step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadctl.campaign.spec import CampaignSpec, dispersed_vehicle
from quadctl.control.vectors import STATE_VEC_SIZE
from quadctl.metrics import M_SIZE, metrics_of, metrics_start
from quadctl.model.disturbances import for_scenario
from quadctl.model.dynamics import STEP_WORK_SIZE, Quadrotor
from quadctl.offline.simulate import (
    DIVERGED_M,
    RunSettings,
    Sensing,
    Sensor,
    entry_point,
    fly_offline,
    law_kind,
)
from quadctl.offline.simulate import fly_block as _fly_block_kernel
from quadctl.params import VehicleParams
from quadctl.trajectory import Helix

#: Runs stepped together in one call. Measured (`python bench/bench_campaign.py --blocks`,
#: one core, scenario III with a motor lag): 33 runs/s alone, 50–54 from 4 to 16 runs a
#: block, no gain beyond (a run's arrays are ≈ 1 kB; the law and the model's arithmetic,
#: not memory, set the pace); 16 leaves tasks small enough to balance over the cores.
BLOCK = 16

_fly_block = entry_point(_fly_block_kernel)


@dataclass(frozen=True)
class RunSetup:
    """What one run of a spec flies: its settings, sensing and plant vehicle."""

    settings: RunSettings
    sensing: Sensing
    vehicle: VehicleParams


def run_setup(spec: CampaignSpec, nominal: VehicleParams, drawn: dict, dt: float) -> RunSetup:
    """Run settings, sensing and the dispersed vehicle of a run's drawn values."""
    sensing = Sensing(
        position_noise=drawn.get("position_noise", 0.0),
        velocity_noise=drawn.get("velocity_noise", 0.0),
        attitude_noise=drawn.get("attitude_noise", 0.0),
        rate_noise=drawn.get("rate_noise", 0.0),
        delay_steps=max(0, round(drawn.get("state_delay", 0.0) / dt)),
        seed=int(drawn["sensor_seed"]),
    )
    settings = RunSettings(
        scenario=spec.scenario,
        seed=int(drawn["disturbance_seed"]),
        duration=spec.duration,
        substeps=spec.substeps,
        disturbance_amplitude=drawn.get("disturbance_amplitude", 1.0),
        disturbance_correlation=drawn.get("disturbance_correlation", 1.0),
    )
    return RunSetup(settings, sensing, dispersed_vehicle(nominal, drawn))


def fly_block(
    spec: CampaignSpec, gains: str, nominal: VehicleParams, setups: list[RunSetup]
) -> list[tuple[dict, bool]]:
    """Each run's (metrics, diverged), the runs flown together under gain set `gains`."""
    law = spec.law_of(gains, nominal)
    kind = law_kind(law)
    if kind is None:
        out = []
        for s in setups:
            result = fly_offline(nominal, None, s.settings, plant_vehicle=s.vehicle,
                                 sensing=s.sensing, law=spec.law_of(gains, nominal))  # fmt: skip
            out.append((result.metrics, result.diverged))
        return out
    block = _Block(law, kind, setups)
    block.fly(round(spec.duration / law.dt))
    return block.results()


class _Block:
    """The arrays of a block of runs, one row per run, and the Python side of its loop."""

    def __init__(self, law, kind: int, setups: list[RunSetup]):
        n = len(setups)
        self.law, self.kind, self.dt = law, kind, law.dt
        self.substeps = setups[0].settings.substeps
        path = Helix()
        self.origin = np.array((path.t0, *path.origin))
        plants = [Quadrotor(s.vehicle, self.dt, s.settings.substeps) for s in setups]
        self.frames = np.empty((n, law.frame.array.size))
        for r, plant in enumerate(plants):
            state = plant.state()
            law.reset(state, path.sample(state.t))
            self.frames[r] = law.frame.array
        self.xs = np.array([p.x for p in plants])
        self.omegas = np.array([p.omega for p in plants])
        self.supports = np.zeros((n, 3))
        self.works = np.zeros((n, STEP_WORK_SIZE))
        self.Ps = np.array([p.P for p in plants])
        self.Gs = np.array([p.ground.G for p in plants])
        self.disturbances = [
            for_scenario(s.settings.scenario, self.dt, s.settings.seed,
                         s.settings.disturbance_amplitude, s.settings.disturbance_correlation)
            for s in setups
        ]  # fmt: skip
        self.sensors = [Sensor(s.sensing) if s.sensing.noisy else None for s in setups]
        self.noisy = np.array([s is not None for s in self.sensors], dtype=bool)
        self.delays = np.array([s.sensing.delay_steps for s in setups], dtype=np.int64)
        self.pasts = np.zeros((n, int(self.delays.max()) + 1, STATE_VEC_SIZE))
        self.Ms = np.empty((n, M_SIZE))
        for M in self.Ms:
            metrics_start(M)
        self.done = np.zeros(n, dtype=np.int64)
        self.ts = np.array([p.t for p in plants])
        self.diverged = np.zeros(n, dtype=bool)

    def fly(self, steps: int) -> None:
        """All runs to `steps` (or to where each diverges), a simulated second a call."""
        per_second = max(1, round(1.0 / self.dt))
        n = len(self.frames)
        disturbance = np.zeros((n, per_second, 6))
        noise = np.zeros((n, per_second if self.noisy.any() else 0, 12))
        first = 0
        while first < steps and not self.diverged.all():
            end = min(steps, first + per_second)
            m = end - first
            for r in np.flatnonzero(~self.diverged):
                disturbance[r, :m] = self.disturbances[r].samples(m)
                if self.noisy[r]:
                    noise[r, :m] = self.sensors[r].noise(m)
            _fly_block(
                self.kind, self.frames, self.xs, self.omegas, self.supports, self.works,
                self.Ps, self.Gs, self.dt, self.substeps, self.origin, disturbance, noise,
                self.noisy, self.pasts, self.delays, self.Ms, self.done, self.ts,
                self.diverged, end, DIVERGED_M * DIVERGED_M,
            )  # fmt: skip
            first = end

    def results(self) -> list[tuple[dict, bool]]:
        return [
            (metrics_of(M, self.dt), bool(d)) for M, d in zip(self.Ms, self.diverged, strict=True)
        ]
