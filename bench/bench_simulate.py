"""The compiled offline loop (issue 22): `fly_offline` of scenario III, 30 s, for every law,
warm (kernels compiled or loaded from the cache before the first timed run): the median
of N runs of its `realtime_factor` (the wall time of the flight loop itself, what
`quadctl simulate --json` reports), the whole call's wall time (with the metrics) and the
vehicle steps per second.

    python bench/bench_simulate.py [--repeat 7] [--scenario 3] [--duration 30] [--laws bsmc,pid,se3]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from quadctl.control.laws import law_names, make_law
from quadctl.offline.simulate import RunSettings, fly_offline
from quadctl.params import load_vehicle


def bench(law_name: str, settings: RunSettings, repeat: int) -> dict:
    """`repeat` warm runs of one law: per run its realtime_factor, loop and call times."""
    vehicle = load_vehicle()
    fly_offline(vehicle, None, settings, law=make_law(law_name, vehicle, None, settings.scenario))
    factors, loops, calls, steps = [], [], [], 0
    for _ in range(repeat):
        law = make_law(law_name, vehicle, None, settings.scenario)
        start = time.perf_counter()
        result = fly_offline(vehicle, None, settings, law=law)
        calls.append(time.perf_counter() - start)
        factors.append(result.metrics["realtime_factor"])
        loops.append(result.wall_time_s)
        steps = len(result.recorder)
    loop = float(np.median(loops))
    return {
        "law": law_name,
        "steps": steps,
        "realtime_factor": float(np.median(factors)),
        "realtime_factor_min": float(min(factors)),
        "realtime_factor_max": float(max(factors)),
        "loop_ms": 1e3 * loop,
        "call_ms": 1e3 * float(np.median(calls)),
        "steps_per_s": steps / loop,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--scenario", type=int, default=3)
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--laws", default=",".join(law_names()))
    args = parser.parse_args()
    settings = RunSettings(scenario=args.scenario, seed=0, duration=args.duration)
    print(
        f"python {platform.python_version()} on {platform.machine()}; scenario "
        f"{args.scenario}, {args.duration:g} s, median of {args.repeat} warm runs"
    )
    for name in args.laws.split(","):
        r = bench(name, settings, args.repeat)
        print(
            f"{r['law']:>5}: realtime_factor {r['realtime_factor']:7.0f}x "
            f"(min {r['realtime_factor_min']:.0f}x, max {r['realtime_factor_max']:.0f}x)  "
            f"loop {r['loop_ms']:6.2f} ms  call {r['call_ms']:6.2f} ms  "
            f"{r['steps_per_s'] / 1e6:5.2f} M vehicle-steps/s ({r['steps']} steps)",
            flush=True,
        )


if __name__ == "__main__":
    main()
