"""Campaign speed (issue 11): runs per second on all local cores and on a local Ray
instance, beside the single-run `simulate` speed measured in the same bench run.

    python bench/bench_campaign.py [--runs 200] [--ray-runs 40] [--no-ray]

1. One 30 s scenario III run in this process (fly_offline, tuned gains): its real-time
   factor, median of 3.
2. `quadctl campaign` of `--runs` 30 s scenario III runs under the shipped robustness
   dispersions (one gain set), on the local pool over all cores: wall time, runs per
   second, the aggregate real-time factor (simulated seconds / wall second) and the time
   1,000 runs would take at that rate (the aim: ≤ 60 s, ≥ 500×).
3. The same campaign of `--ray-runs` runs on a local Ray instance (`--ray local`) with 1
   and 2 CPUs: the scaling with cores (Ray's start-up included, as a user sees it).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from quadctl.offline.simulate import RunSettings, fly_offline
from quadctl.params import load_gains, load_vehicle

CLI = [sys.executable, "-m", "quadctl"]
ROBUSTNESS = Path(__file__).resolve().parent.parent / "campaigns" / "robustness.toml"
SECONDS = 30.0


def spec_text(runs: int) -> str:
    """The shipped robustness spec, one gain set, `runs` runs."""
    text = ROBUSTNESS.read_text()
    text = text.replace("runs = 1000", f"runs = {runs}")
    return text.replace('gains = ["gains_paper_boundary.toml", "tuned"]', 'gains = ["tuned"]')


def timed_campaign(runs: int, extra: list[str]) -> float:
    """Wall seconds of a fresh campaign of `runs` runs."""
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "spec.toml"
        spec.write_text(spec_text(runs))
        start = time.perf_counter()
        done = subprocess.run([*CLI, "campaign", str(spec), "--out", str(Path(tmp) / "out"),
                               *extra], capture_output=True, text=True, timeout=7200)  # fmt: skip
        wall = time.perf_counter() - start
        if done.returncode != 0:
            raise SystemExit(f"bench_campaign: campaign failed:\n{done.stderr[-2000:]}")
        return wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--ray-runs", type=int, default=40)
    parser.add_argument("--no-ray", action="store_true")
    args = parser.parse_args()
    vehicle, gains = load_vehicle(), load_gains("tuned", 3)
    factors = [
        fly_offline(vehicle, gains, RunSettings(scenario=3, duration=SECONDS)).metrics[
            "realtime_factor"
        ]
        for _ in range(3)
    ]
    single = statistics.median(factors)
    print(f"one run (30 s, scenario III, this process): {single:.1f}x real time "
          f"({SECONDS / single:.2f} s a run)")  # fmt: skip
    wall = timed_campaign(args.runs, [])
    rate = args.runs / wall
    print(
        f"campaign, local pool, all cores: {args.runs} runs in {wall:.1f} s = {rate:.2f} runs/s, "
        f"{rate * SECONDS:.0f}x real time aggregate; 1,000 runs would take {1000 / rate:.0f} s"
    )
    if args.no_ray:
        return
    base = None
    for cpus in (1, 2):
        wall = timed_campaign(args.ray_runs, ["--ray", "local", "--workers", str(cpus)])
        rate = args.ray_runs / wall
        base = base or rate
        print(f"campaign on a local Ray instance, {cpus} CPU(s): {args.ray_runs} runs in "
              f"{wall:.1f} s = {rate:.2f} runs/s ({rate / base:.2f}x one CPU)")  # fmt: skip


if __name__ == "__main__":
    main()
