"""Waypoint paths against their polylines (issue 26): random sets of 3–10 waypoints 1–10 m
apart in random directions, flown from rest at 0.5–5 m/s with the vehicle's limits
(`[limits]`: 4 m/s², acceptance radius 0.2 m).

    python bench/bench_waypoints.py [--sets 1000] [--seed 0] [--against REV]

Reports the largest distance of the reference from the polyline over all sets (and the
median of each set's 95th percentile), the farthest a waypoint is passed, the peak speed
and acceleration against the limits, the end state and the planning time. `--against REV`
plans the same sets with quadctl/trajectory.py of git revision REV too (e.g. the bisector
planner before issue 26) and reports its deviation, the end-to-end time ratio and its
planning time of 1,000 points.
"""

from __future__ import annotations

import argparse
import importlib.util
import itertools
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from quadctl.params import load_vehicle
from quadctl.state import Reference
from quadctl.trajectory import waypoint_trajectory

ROOT = Path(__file__).parents[1]
START = (0.0, 0.0, 2.0)


def waypoint_sets(count: int, seed: int, sizes: tuple[int, int] = (3, 10)):
    """(points, speed) per set: the issue's goal (`sizes`: how many points, inclusive)."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        p, points = np.array(START), []
        for _ in range(rng.integers(sizes[0], sizes[1] + 1)):
            d = rng.normal(size=3)
            p = p + rng.uniform(1.0, 10.0) * d / np.linalg.norm(d)
            points.append(tuple(float(c) for c in p))
        yield points, float(rng.uniform(0.5, 5.0))


def polyline_distance(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Each point's distance from the polyline through `vertices`."""
    best = np.full(len(points), np.inf)
    for a, b in itertools.pairwise(vertices):
        ab = b - a
        u = np.clip((points - a) @ ab / (ab @ ab), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(points - (a + u[:, None] * ab), axis=1))
    return best


def measure(traj, points) -> dict:
    """Deviation, passes, peaks and end of one planned set, sampled every 2 ms."""
    ts = np.union1d(np.arange(0.0, traj.end_time, 0.002), traj.waypoint_times)
    refs = [traj.sample(float(t)) for t in ts]
    p = np.array([r.position for r in refs])
    dev = polyline_distance(p, np.array([START, *points]))
    passed = [np.linalg.norm(np.subtract(traj.sample(t).position, w)) for w, t in
              zip(points, traj.waypoint_times, strict=True)]  # fmt: skip
    end = traj.sample(traj.end_time)
    return {
        "deviation": float(dev.max()),
        "p95": float(np.percentile(dev, 95)),
        "passed": max(passed[:-1]),
        "last": float(np.linalg.norm(np.subtract(end.position, points[-1]))),
        "end_speed": float(np.linalg.norm(end.velocity)),
        "speed": float(np.linalg.norm([r.velocity for r in refs], axis=1).max()),
        "accel": float(np.linalg.norm([r.acceleration for r in refs], axis=1).max()),
        "duration": traj.end_time,
    }


def planner_at(rev: str):
    """`waypoint_trajectory` of quadctl/trajectory.py at git revision `rev`."""
    source = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{rev}:quadctl/trajectory.py"],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    path = Path(tempfile.mkdtemp()) / "trajectory_at_rev.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("trajectory_at_rev", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.waypoint_trajectory


def plan_time(planner, points, speed, accel, **radius) -> float:
    """Best of three wall times of planning `points`, s."""
    wps = [(p, 0.0) for p in points]
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        planner(Reference(START), 0.0, wps, speed, accel, **radius)
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--against", metavar="REV", help="compare with this git revision")
    args = parser.parse_args()
    limits = load_vehicle().limits
    old = planner_at(args.against) if args.against else None
    rows, theirs, plan_s = [], [], 0.0
    for points, speed in waypoint_sets(args.sets, args.seed):
        wps = [(p, 0.0) for p in points]
        t0 = time.perf_counter()
        traj = waypoint_trajectory(Reference(START), 0.0, wps, speed, limits.max_accel,
                                   acceptance_radius=limits.acceptance_radius)  # fmt: skip
        plan_s += time.perf_counter() - t0
        rows.append(measure(traj, points) | {"speed_limit": speed})
        if old is not None:
            theirs.append(measure(old(Reference(START), 0.0, wps, speed, limits.max_accel), points))
    col = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    r = limits.acceptance_radius
    print(f"{args.sets} sets (seed {args.seed}), 3–10 waypoints 1–10 m apart, 0.5–5 m/s, "
          f"{limits.max_accel:g} m/s², acceptance radius {r:g} m")  # fmt: skip
    print(f"largest distance from the polyline: {col['deviation'].max():.3f} m "
          f"(median of the sets' p95 {np.median(col['p95']):.3f} m)")  # fmt: skip
    print(f"farthest waypoint pass: {col['passed'].max():.3f} m; last waypoint missed by "
          f"{col['last'].max():.1e} m, at {col['end_speed'].max():.1e} m/s")  # fmt: skip
    print(f"peak speed / limit {(col['speed'] / col['speed_limit']).max():.6f}, "
          f"peak acceleration / limit {col['accel'].max() / limits.max_accel:.6f}")  # fmt: skip
    ((long, speed),) = waypoint_sets(1, args.seed, (1000, 1000))
    big = plan_time(waypoint_trajectory, long, speed, limits.max_accel,
                    acceptance_radius=limits.acceptance_radius)  # fmt: skip
    then = (
        f" ({args.against}: {plan_time(old, long, speed, limits.max_accel):.2f} s)" if old else ""
    )
    print(f"planning: {1e3 * plan_s / args.sets:.2f} ms a set, {big:.2f} s for 1,000 points{then}")
    if old is not None:
        dev = np.array([t["deviation"] for t in theirs])
        ratio = col["duration"] / np.array([t["duration"] for t in theirs])
        print(f"{args.against}: largest distance {dev.max():.3f} m (median {np.median(dev):.3f}"
              f" m); end-to-end time now / then: median {np.median(ratio):.3f}, "
              f"worst {ratio.max():.3f}, {(ratio > 1.1).sum()} sets over 1.1")  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
