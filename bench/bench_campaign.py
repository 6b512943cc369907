"""Campaign speed (issues 11, 23): runs and vehicle-steps per second, flown in blocks, on
one core, on all local cores and on a local Ray instance.

    python bench/bench_campaign.py [--runs 1000] [--ray-runs 400] [--no-ray] [--blocks]
    python bench/bench_campaign.py --batches [--batch-seconds 10]   # and crazyflow's

1. One 30 s scenario III run in this process (fly_offline, tuned gains): its real-time
   factor, median of 3.
2. `--blocks`: the engine in this process (one core), 256 runs of the shipped robustness
   dispersions (a 10 ms motor lag) in blocks of 1, 4, 16, 64 and 256 runs: runs/s and
   vehicle-steps/s per block size (how `quadctl.campaign.batch.BLOCK` was picked).
   `--batches`: the same engine at batches of 1, 64, 1,000 and 10,000 runs a kernel call
   (runs of `--batch-seconds`, 10 by default: 10,000 of them in about two minutes), and,
   when the `bench` extra is installed (`pip install -e '.[bench]'`), crazyflow's own `Sim`
   stepped at the same numbers of worlds (its state controller, RK4, 500 Hz, JAX on the
   CPU; its first two calls, which compile, left out), both in vehicle-steps/s. Only
   this, then exit.
3. `quadctl campaign` of `--runs` 30 s scenario III runs under those dispersions (one gain
   set), on the local pool over all cores: wall time (start-up, summary and plots
   included, as a user sees it), runs/s, vehicle-steps/s, the aggregate real-time factor.
4. The same campaign of `--ray-runs` runs on a local Ray instance (`--ray local`) with 1
   and 2 CPUs: vehicle-steps/s a Ray worker gives, and the scaling with CPUs (Ray's
   start-up included).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("SCIPY_ARRAY_API", "1")  # crazyflow's requirement, before scipy loads
from quadctl.offline.simulate import RunSettings, fly_offline
from quadctl.params import load_gains, load_vehicle

CLI = [sys.executable, "-m", "quadctl"]
ROBUSTNESS = Path(__file__).resolve().parent.parent / "campaigns" / "robustness.toml"
SECONDS = 30.0
STEPS = 15_000  # a 30 s run at 500 Hz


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


def block_sizes() -> None:
    """The batch engine in this process, on one core, by block size."""
    from quadctl.campaign import runner

    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "spec.toml"
        spec.write_text(spec_text(256))
        runner.fly_runs(str(spec), [("tuned", 0)])  # the kernels loaded
        for size in (1, 4, 16, 64, 256):
            runner.BLOCK = size
            start = time.perf_counter()
            runner.fly_runs(str(spec), [("tuned", i) for i in range(256)])
            rate = 256 / (time.perf_counter() - start)
            print(f"one core, blocks of {size:3d}: {rate:5.1f} runs/s, "
                  f"{rate * STEPS / 1e6:.2f} M vehicle-steps/s")  # fmt: skip


BATCHES = (1, 64, 1_000, 10_000)


def batches(seconds: float) -> None:
    """Our engine and crazyflow's at the same batch sizes, one process each way."""
    from quadctl.campaign import runner

    steps = round(seconds * 500)
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "spec.toml"
        spec.write_text(spec_text(max(BATCHES)).replace("duration = 30.0", f"duration = {seconds}"))
        runner.fly_runs(str(spec), [("tuned", 0)])  # the kernels loaded
        for size in BATCHES:
            runs = max(size, 64)  # a batch of 1 flown 64 times: a rate, not a sample
            runner.BLOCK = size
            start = time.perf_counter()
            runner.fly_runs(str(spec), [("tuned", i) for i in range(runs)])
            rate = runs * steps / (time.perf_counter() - start)
            print(f"quadctl, one core, batches of {size:6,d}: {rate / 1e6:.2f} M vehicle-steps/s "
                  f"(the paper's cascade with its observer, scenario III, {runs} runs of "
                  f"{seconds:g} s)", flush=True)  # fmt: skip
    try:
        import crazyflow  # noqa: F401
    except ImportError:
        print("crazyflow is not installed (pip install -e '.[bench]'): its figures left out")
        return
    for size in BATCHES:
        rate = crazyflow_rate(size, steps)
        print(f"crazyflow, batches of {size:6,d} worlds: {rate / 1e6:.2f} M vehicle-steps/s",
              flush=True)  # fmt: skip


def crazyflow_rate(worlds: int, steps: int) -> float:
    """Vehicle-steps/s of crazyflow's Sim (state control, RK4, 500 Hz) over `steps` steps
    of `worlds` worlds, after two calls of the same steps, which compile it."""
    import numpy as np
    from crazyflow.control import Control
    from crazyflow.sim import Sim
    from crazyflow.sim.integration import Integrator

    sim = Sim(n_worlds=worlds, control=Control.state, integrator=Integrator.rk4, freq=500,
              device="cpu")  # fmt: skip
    sim.reset()
    cmd = np.zeros(sim.data.controls.state.staged_cmd.shape)  # [x, y, z, ...] per drone
    cmd[..., 2] = 1.0  # hover at 1 m
    sim.state_control(cmd)
    for _ in range(2):  # the first call compiles, the second once more (measured here)
        sim.step(steps)
        np.asarray(sim.data.states.pos)
    start = time.perf_counter()
    sim.step(steps)
    np.asarray(sim.data.states.pos)  # wait for JAX's asynchronous dispatch to finish
    rate = worlds * steps / (time.perf_counter() - start)
    sim.close()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--ray-runs", type=int, default=400)
    parser.add_argument("--no-ray", action="store_true")
    parser.add_argument("--blocks", action="store_true", help="time block sizes on one core")
    parser.add_argument(
        "--batches",
        action="store_true",
        help="batches of 1 to 10,000 runs, ours and crazyflow's, then exit",
    )
    parser.add_argument(
        "--batch-seconds",
        type=float,
        default=10.0,
        metavar="S",
        help="the simulated length of a run with --batches (default 10)",
    )
    args = parser.parse_args()
    if args.batches:
        batches(args.batch_seconds)
        return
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
    if args.blocks:
        block_sizes()
    wall = timed_campaign(args.runs, [])
    rate = args.runs / wall
    print(
        f"campaign, local pool, all cores: {args.runs} runs in {wall:.1f} s = {rate:.1f} runs/s, "
        f"{rate * STEPS / 1e6:.2f} M vehicle-steps/s, {rate * SECONDS:.0f}x real time aggregate"
    )
    if args.no_ray:
        return
    base = None
    for cpus in (1, 2):
        wall = timed_campaign(args.ray_runs, ["--ray", "local", "--workers", str(cpus)])
        rate = args.ray_runs / wall
        base = base or rate
        print(f"campaign on a local Ray instance, {cpus} CPU(s): {args.ray_runs} runs in "
              f"{wall:.1f} s = {rate:.1f} runs/s, {rate * STEPS / 1e6:.2f} M vehicle-steps/s "
              f"({rate / base:.2f}x one CPU)")  # fmt: skip


if __name__ == "__main__":
    main()
