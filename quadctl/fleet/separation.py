"""The separation monitor (SPEC §7): the other vehicles' positions and plans, as their
controllers publish them, against this vehicle's.

- `observe(name, position)`: another vehicle's newest position (from its zenoh state);
  `nearest(own)` → (name, distance) of the closest; `crossings(own)` → the vehicles that
  have just come within `threshold` (each said once until it is 1.5 × threshold away).
- `plan(name, samples)`: another vehicle's plan, [(t, x, y, z), ...] in the plant's
  simulated time (a fleet shares one clock); `conflict(samples)` → (name, t, distance) of
  the first moment a candidate plan comes within `threshold` of one, or None.

Pure and thread-safe: zenoh's threads feed it, the control and planning threads ask it.
"""

from __future__ import annotations

import bisect
import math
import threading
from collections.abc import Sequence

from quadctl.state import Vec3

DEFAULT_THRESHOLD_M = 1.0
PLAN_STEP_S = 0.25  # plans are sampled this often
PLAN_HORIZON_S = 20.0  # and this far ahead
CLEAR_FACTOR = 1.5  # a crossing is said again only after the other got this much farther

Sample = tuple[float, float, float, float]  # t, x, y, z


def sample_plan(trajectory, t0: float, step: float = PLAN_STEP_S) -> list[Sample]:
    """`trajectory` (anything with sample(t) → Reference) from t0 for `PLAN_HORIZON_S` or
    to its end, every `step` s."""
    return PlanSamples(trajectory, t0, step).window(t0)


class PlanSamples:
    """One trajectory's plan on the grid t_start + k·step, each sample computed once:
    `window(t0)` is the plan from the sample at or before t0 for `PLAN_HORIZON_S` or to
    the trajectory's end. A controller republishes its plan every second: the samples it
    took the second before are not taken again."""

    def __init__(self, trajectory, t_start: float, step: float = PLAN_STEP_S):
        self.trajectory, self.start, self.step = trajectory, t_start, step
        self._samples: list[Sample] = []

    def window(self, t0: float) -> list[Sample]:
        start, step, samples = self.start, self.step, self._samples
        end = getattr(self.trajectory, "end_time", None)
        stop = t0 + PLAN_HORIZON_S if end is None else min(end, t0 + PLAN_HORIZON_S)
        first = max(0, math.floor((t0 - start) / step + 1e-9))
        last = max(first, math.floor((stop - start) / step + 1e-9))
        while len(samples) <= last:
            t = start + len(samples) * step
            p = self.trajectory.sample(t).position
            samples.append((t, p[0], p[1], p[2]))
        return samples[first : last + 1]


def _at(samples: list[Sample], times: list[float], t: float) -> Vec3:
    """The plan's position at t: the sample at or before it (the last one after its end,
    the first before its start)."""
    i = max(0, bisect.bisect_right(times, t) - 1)
    _, x, y, z = samples[i]
    return (x, y, z)


class Positions:
    """The fleet's newest positions by vehicle, thread-safe. A process flying several
    vehicles keeps one for all its monitors (`FleetWatch`): each state is stored once,
    not once per monitor."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._by_name: dict[str, Vec3] = {}

    def observe(self, name: str, position: Sequence[float]) -> None:
        if len(position) != 3 or not all(map(math.isfinite, position)):
            return
        with self._lock:
            self._by_name[name] = (float(position[0]), float(position[1]), float(position[2]))

    def others(self, own: str) -> list[tuple[str, Vec3]]:
        with self._lock:
            return [(n, p) for n, p in self._by_name.items() if n != own]

    def forget(self, name: str) -> None:
        with self._lock:
            self._by_name.pop(name, None)


class SeparationMonitor:
    """One vehicle's view of the fleet; `positions` is the table it reads (its own, or
    one shared by the monitors of a process)."""

    def __init__(self, own: str, threshold: float = DEFAULT_THRESHOLD_M):
        if not (math.isfinite(threshold) and threshold > 0):
            raise ValueError("the separation threshold must be > 0")
        self.own, self.threshold = own, threshold
        self.positions = Positions()
        self._lock = threading.Lock()
        self._plans: dict[str, tuple[list[Sample], list[float]]] = {}
        self._close: set[str] = set()

    def observe(self, name: str, position: Sequence[float]) -> None:
        if name != self.own:
            self.positions.observe(name, position)

    def own_position(self, position: Sequence[float]) -> None:
        """The own vehicle's position as published: for the other monitors of a process
        flying several vehicles, which share its table."""
        self.positions.observe(self.own, position)

    def plan(self, name: str, samples: list[Sample]) -> None:
        if name == self.own or not samples:
            return
        ordered = sorted(samples)
        with self._lock:
            self._plans[name] = (ordered, [s[0] for s in ordered])

    def forget(self, name: str) -> None:
        """A vehicle that left (its liveliness token went)."""
        self.positions.forget(name)
        with self._lock:
            self._plans.pop(name, None)
            self._close.discard(name)

    def nearest(self, own: Sequence[float]) -> tuple[str, float] | None:
        others = self.positions.others(self.own)
        if not others:
            return None
        return min(((n, math.dist(own, p)) for n, p in others), key=lambda item: item[1])

    def crossings(self, own: Sequence[float]) -> list[tuple[str, float]]:
        """(name, distance) of each vehicle that has just come within the threshold."""
        out = []
        others = self.positions.others(self.own)
        with self._lock:
            for name, p in others:
                d = math.dist(own, p)
                if d < self.threshold and name not in self._close:
                    self._close.add(name)
                    out.append((name, d))
                elif d > CLEAR_FACTOR * self.threshold:
                    self._close.discard(name)
        return out

    def conflict(self, samples: list[Sample]) -> tuple[str, float, float] | None:
        """The first (name, t, distance) at which the candidate plan `samples` comes within
        the threshold of another vehicle's published plan, or None."""
        with self._lock:
            plans = list(self._plans.items())
        for t, x, y, z in samples:
            for name, (theirs, times) in plans:
                d = math.dist((x, y, z), _at(theirs, times, t))
                if d < self.threshold:
                    return name, t, d
        return None

    def conflict_error(self, trajectory, t0: float) -> str | None:
        """The refusal of a plan that conflicts, naming the vehicle and the time; None."""
        found = self.conflict(sample_plan(trajectory, t0))
        if found is None:
            return None
        name, t, d = found
        return (
            f"the plan comes within {d:.2f} m of {name}'s at t = {t:.2f} s "
            f"(separation {self.threshold:g} m)"
        )
