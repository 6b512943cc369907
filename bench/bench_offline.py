"""Offline speed: real-time factor of scenario I at 500 Hz, and per-step cost of the
control law and of the plant (p50/p99, µs).

    python bench/bench_offline.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from quadctl.control import CascadedController
from quadctl.model.dynamics import Quadrotor
from quadctl.offline.simulate import RunSettings, fly_offline
from quadctl.params import load_gains, load_vehicle
from quadctl.trajectory import Helix


def per_step_times(repeat: int) -> tuple[np.ndarray, np.ndarray]:
    """Time each controller step and each plant step of a scenario I flight."""
    vehicle, gains = load_vehicle(), load_gains("tuned", 1)
    ctrl_ns, plant_ns = [], []
    clock = time.perf_counter_ns
    for _ in range(repeat):
        ctrl = CascadedController(vehicle, gains)
        plant = Quadrotor(vehicle, ctrl.dt)
        path = Helix()
        ctrl.reset(plant.state(), path.sample(0.0))
        for _ in range(round(30.0 / ctrl.dt)):
            state = plant.state()
            ref = path.sample(state.t)
            t0 = clock()
            out = ctrl.step(state, ref)
            t1 = clock()
            plant.step(out.omega)
            t2 = clock()
            ctrl_ns.append(t1 - t0)
            plant_ns.append(t2 - t1)
    return np.array(ctrl_ns) / 1e3, np.array(plant_ns) / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    vehicle, gains = load_vehicle(), load_gains("tuned", 1)
    factors = [
        fly_offline(vehicle, gains, RunSettings(scenario=1)).metrics["realtime_factor"]
        for _ in range(args.repeat)
    ]
    ctrl_us, plant_us = per_step_times(max(1, args.repeat // 2))
    print(
        f"python {platform.python_version()} on {platform.machine()}, "
        f"control rate {gains.control_rate:g} Hz, 1 RK4 substep"
    )
    print(
        f"offline scenario I (30 s, with recording): real-time factor "
        f"median {np.median(factors):.1f}x (min {min(factors):.1f}x, {args.repeat} runs)"
    )
    for name, us in (("controller step", ctrl_us), ("plant step", plant_us)):
        p50, p99 = np.percentile(us, [50, 99])
        print(
            f"{name:>15}: p50 {p50:5.1f} us   p99 {p99:5.1f} us   mean {us.mean():5.1f} us"
            f"   ({len(us)} steps)"
        )


if __name__ == "__main__":
    main()
