"""Fleets (issue 10): how many vehicles this machine flies, real time and lockstep.

    python bench/bench_fleet.py [--realtime 2,3,4,5] [--lockstep 1,3,5] [--seconds 10]

Each run is `quadctl up --vehicles N --json` (one plant for the fleet, a controller
process per vehicle, the helix from each vehicle's grid point). Real time: the plant's
missed deadlines and period jitter p99, and every vehicle's RMS error after 5 s by the
plant's truth (the worst vehicle, worst axis). Lockstep: the fleet's simulated seconds per
wall-clock second.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from quadctl.record import load

CLI = [sys.executable, "-m", "quadctl"]


def fly(n: int, seconds: float, realtime: bool) -> tuple[dict, float]:
    """The report of one fleet flight and its worst RMS after 5 s (m)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "fleet"
        mode = ["--realtime"] if realtime else []
        done = subprocess.run(
            [*CLI, "up", "--vehicles", str(n), *mode, "--duration", repr(seconds), "--gcs",
             "none", "--json", "--out", str(out)],
            capture_output=True, text=True, timeout=600,
        )  # fmt: skip
        if done.returncode != 0:
            raise SystemExit(f"bench_fleet: up --vehicles {n} failed:\n{done.stderr[-2000:]}")
        report = json.loads(done.stdout)
        if n == 1:  # today's plant: the metrics of one flight
            report = {"vehicles": [report], "plant": {"wall_s": report["wall_time_s"]}}
        worst = 0.0
        for k in range(n):
            rec = load(out / f"uav{k + 1}" if n > 1 else out)
            err = rec["position_d"] - rec["position"]
            judged = err[rec["t"] >= 5.0]
            worst = max(worst, float(np.sqrt(np.mean(judged**2, axis=0)).max()))
        return report, worst


def counts(text: str) -> list[int]:
    return [int(v) for v in text.split(",") if v]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--realtime", type=counts, default=[2, 3, 4, 5])
    parser.add_argument("--lockstep", type=counts, default=[1, 3, 5])
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args()
    print(f"real time, {args.seconds:g} s helix per vehicle, 500 Hz")
    for n in args.realtime:
        report, worst = fly(n, args.seconds, True)
        plant = report["plant"]
        if n == 1:
            raise SystemExit("bench_fleet: real time from N = 2 (one vehicle: bench_sitl.py)")
        steps = int(plant["steps"])
        missed = int(plant.get("missed_deadlines", 0))
        print(
            f"  N = {n:2d}: missed {missed}/{steps} ({100 * missed / steps:.2f} %), "
            f"jitter p99 {float(plant.get('jitter_p99_us', 0)) / 1e3:.2f} ms, "
            f"worst RMS after 5 s {worst * 1e3:.2f} mm"
        )
    print("lockstep")
    for n in args.lockstep:
        report, worst = fly(n, args.seconds, False)
        wall = float(report["plant"]["wall_s"])
        print(
            f"  N = {n:2d}: {args.seconds / wall:.2f} simulated s per wall s "
            f"({wall:.1f} s for {args.seconds:g} s), worst RMS after 5 s {worst * 1e3:.2f} mm"
        )


if __name__ == "__main__":
    main()
