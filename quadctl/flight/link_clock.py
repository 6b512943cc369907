"""The plant's clock seen through the link, and the link's health (SPEC §7).

The plant's simulated clock runs at `speed` simulated seconds per wall-clock second:
P(w) = s (w − W0) in this process's clock w. The controller never sees W0; it estimates it:

- Arrivals. A state stamped t_s that arrives at w gives w − t_s/s = W0 + d↓, its downlink
  delay on top of W0. The minimum over a sliding window is W0 plus the shortest delay.
- TIMESYNC (MAVLink's time synchronisation: a request sent at w₁ is answered with the
  plant's clock P and received at w₂). The round trip is w₂ − w₁; the sample with the
  shortest round trip in the window splits it evenly, W0 = (w₁ + w₂)/2 − P/s, as NTP and
  PX4's timesync do. Without answers (a plant that does not serve TIMESYNC) W0 is taken
  at the arrival minimum, i.e. the shortest downlink delay is taken as zero.
- Delays. Each state's age on arrival is d↓ = w − t_s/s − W0. The way back is
  d↑ = median round trip − median d↓ (without TIMESYNC: the median d↓, a symmetric link).

A command that leaves at w reaches the plant at P = s (w + d↑ − W0); the plant integrates
each period [T, T + dt] with the newest command that arrived during it, so that command
acts from T, the last period start before its arrival (`acting_time`). The controller
aims its commands at `ARRIVAL_PHASE` of a period (`send_time`).
"""

from __future__ import annotations

import collections
import math
import statistics

import numpy as np

MIN_ARRIVALS = 5  # advancing states before the clock is trusted
#: Aim commands at this fraction of the plant's period: early enough that a fleet's
#: controller, serving its vehicles one after another, still reaches the last before the
#: period ends (at 20 vehicles 0.3 left fewer periods uncommanded than the middle, 0.5).
ARRIVAL_PHASE = 0.3
_WINDOW_S = 1.0  # the arrival minimum looks back this far
_SYNC_WINDOW_S = 2.0  # and the TIMESYNC samples (20 Hz: 40 round trips)
_UPDATE_S = 0.1  # the median arrival offset is taken again this often (500 values)
_DELAYS = 500  # arrivals kept for the medians (1 s at 500 Hz)


class LinkClock:
    """Estimates of W0, the delays each way and the plant's time, from arrivals and
    TIMESYNC answers; `ready` once `MIN_ARRIVALS` advancing states have arrived."""

    def __init__(self, period: float, speed: float = 1.0):
        self.period, self.speed = period, speed
        self.reset()

    def reset(self) -> None:
        """Forget everything (a new flight: the plant restarted)."""
        self.arrivals = 0
        self._forget()

    def adopt_speed(self, speed: float, t: float, wall: float) -> None:
        """The plant runs at `speed` after all: start the estimates again with it, from
        the state stamped t that arrived at `wall`."""
        self.speed = speed
        self._forget()
        self._arrival(t, wall)

    def _forget(self) -> None:
        self._offsets: collections.deque[float] = collections.deque(maxlen=_DELAYS)
        self._block_min = math.inf  # the windowed minimum in two half-window blocks
        self._previous_min = math.inf
        self._block_start: float | None = None
        self._syncs: collections.deque[tuple[float, float, float]] = collections.deque()
        self._next_update = -math.inf
        self._offset_median = math.nan  # of the arrival offsets, as last taken (`_update`)
        self.w0 = math.nan
        self.uplink = 0.0  # d↑, s
        self.downlink = 0.0  # median d↓, s
        self.round_trip: float | None = None  # median TIMESYNC round trip, s

    @property
    def ready(self) -> bool:
        return self.arrivals >= MIN_ARRIVALS

    @property
    def synchronised(self) -> bool:
        """True while TIMESYNC answers fix W0 (else it rests on the arrival minimum)."""
        return bool(self._syncs)

    def on_state(self, t: float, wall: float) -> None:
        """A new state (stamped later than any before) arrived at `wall`."""
        self.arrivals += 1
        self._arrival(t, wall)

    def _arrival(self, t: float, wall: float) -> None:
        offset = wall - t / self.speed
        self._offsets.append(offset)
        half = 0.5 * _WINDOW_S
        if self._block_start is None or wall - self._block_start >= half:
            # the block just ended becomes the previous one, unless it ended a window ago
            late = self._block_start is None or wall - self._block_start >= _WINDOW_S
            self._previous_min = math.inf if late else self._block_min
            self._block_min = offset
            self._block_start = wall
        elif offset < self._block_min:
            self._block_min = offset
        if wall >= self._next_update:
            self._update(wall)

    def on_timesync(self, sent: float, plant_time: float, received: float) -> None:
        """A TIMESYNC answer: request sent at `sent`, the plant's clock in it, received."""
        rtt = received - sent
        if rtt < 0:
            return
        self._syncs.append((received, rtt, 0.5 * (sent + received) - plant_time / self.speed))
        self._settle(received)

    def age(self, t: float, wall: float) -> float:
        """How long ago (wall-clock seconds) the plant sent the state stamped `t`."""
        return (self.plant_time(wall) - t) / self.speed

    def _update(self, wall: float) -> None:
        """The median arrival offset taken again (≈ 20 µs for 500), then `_settle`."""
        self._next_update = wall + _UPDATE_S
        if self._offsets:
            self._offset_median = statistics.median(self._offsets)
        self._settle(wall)

    def _settle(self, wall: float) -> None:
        """W0 and the delays from the TIMESYNC window (or the arrival minimum) and the
        median arrival offset as last taken: at each answer, and with each `_update`."""
        syncs = self._syncs
        while syncs and wall - syncs[0][0] > _SYNC_WINDOW_S:
            syncs.popleft()
        arrival_min = min(self._block_min, self._previous_min)
        if syncs:
            self.w0 = min(syncs, key=lambda s: s[1])[2]
            self.round_trip = statistics.median(s[1] for s in syncs)
        elif math.isfinite(arrival_min):
            self.w0 = arrival_min
        if math.isfinite(self._offset_median) and math.isfinite(self.w0):
            self.downlink = max(0.0, self._offset_median - self.w0)
            if syncs:
                self.uplink = max(0.0, self.round_trip - self.downlink)
            else:
                self.uplink = self.downlink

    def plant_time(self, wall: float) -> float:
        """The plant's simulated clock now, P(wall)."""
        return self.speed * (wall - self.w0)

    def acting_time(self, wall: float, newest: float) -> float:
        """The period start (on the grid of the state stamped `newest`) from which a
        command leaving at `wall` acts; never before `newest`."""
        arrival = self.speed * (wall + self.uplink - self.w0)
        n = math.floor((arrival - newest) / self.period + 1e-9)
        return newest + max(0, n) * self.period

    def send_time(self, t: float) -> float:
        """When a command for the period starting at `t` should leave, to reach the plant
        at `ARRIVAL_PHASE` of that period."""
        return self.w0 + (t + ARRIVAL_PHASE * self.period) / self.speed - self.uplink


class SpeedMeter:
    """The plant's simulated seconds per wall-clock second, once `span` wall seconds have
    been seen, from the median of the slopes between pairs of points (Theil–Sen): a few
    points moved by a busy controller do not move the median.

    - TIMESYNC answers (preferred): a request sent at w₁, answered with the plant's clock
      P and read at w₂ puts P somewhere in [w₁, w₂]; the point is ((w₁ + w₂)/2, P), off by
      at most half the round trip, and only the answers whose round trip is at most the
      median are taken (an answer read late, by a controller busy with other vehicles,
      has a long one). Once an answer has come, arrivals are not used.
    - Arrivals (a plant that does not serve TIMESYNC): the least delayed arrival in each
      `bucket` of stamps (a delay only ever makes an arrival later: the lower envelope is
      the plant's clock)."""

    def __init__(self, span: float = 0.5, bucket: float = 0.05):
        self.span, self.bucket = span, bucket
        self._origin: tuple[float, float] | None = None
        self._least: dict[int, tuple[float, float]] = {}  # bucket → (t, w) least delayed
        self._syncs: list[tuple[float, float, float]] = []  # (round trip, t, w)

    def add(self, t: float, wall: float) -> float | None:
        """One arrival; the speed once `span` wall seconds have been seen, else None."""
        if self._syncs:
            return None
        if self._origin is None:
            self._origin = (t, wall)
        t, w = t - self._origin[0], wall - self._origin[1]
        k = int(t // self.bucket)
        best = self._least.get(k)
        if best is None or w - t < best[1] - best[0]:
            self._least[k] = (t, w)
        if w < self.span or len(self._least) < 3:
            return None
        return _theil_sen(list(self._least.values()))

    def add_sync(self, sent: float, plant_time: float, received: float) -> float | None:
        """One TIMESYNC answer (wall seconds, the plant's seconds); the speed once the
        answers span `span` wall seconds, else None."""
        if received < sent:
            return None
        syncs = self._syncs
        syncs.append((received - sent, plant_time, 0.5 * (sent + received)))
        if syncs[-1][2] - syncs[0][2] < self.span or len(syncs) < 6:
            return None
        bound = statistics.median(s[0] for s in syncs)
        return _theil_sen([(t, w) for rtt, t, w in syncs if rtt <= bound])


def _theil_sen(points: list[tuple[float, float]]) -> float:
    """Simulated seconds per wall second from (t, w) points: 1 / the median dw/dt."""
    points = sorted(points)
    slopes = sorted(
        (b[1] - a[1]) / (b[0] - a[0])  # wall seconds per t
        for i, a in enumerate(points)
        for b in points[i + 1 :]
        if b[0] > a[0]
    )
    return 1.0 / statistics.median(slopes)


_HEALTH_WINDOW_S = 1.0
_BUCKET_S = 0.1  # the window moves in steps of this
_SEEN = 4096  # periods whose stamps are remembered, to tell duplicates from late arrivals
_AGES = 30_000  # ages kept for the summary's percentiles (a minute at 500 Hz)


class RecentSamples:
    """The last `size` values added, in a ring allocated and written through at creation:
    a long flight's memory does not grow while it fills (issue 20)."""

    def __init__(self, size: int) -> None:
        self._ring = np.full(size, np.nan)  # every page written now: resident from the start
        self._added = 0

    def append(self, value: float) -> None:
        self._ring[self._added % len(self._ring)] = value
        self._added += 1

    def __len__(self) -> int:
        return min(self._added, len(self._ring))

    def last(self, n: int | None = None) -> np.ndarray:
        """The newest `n` (all kept, without), oldest first: a copy of only those."""
        n = len(self) if n is None else min(n, len(self))
        end = self._added % len(self._ring)
        if n <= end:
            return self._ring[end - n : end].copy()
        return np.concatenate((self._ring[len(self._ring) - (n - end) :], self._ring[:end]))


class LinkHealth:
    """What arrived and how old it was: the link quality shown in the summary, the zenoh
    state and the GCS telemetry. `on_state` classifies each valid state by its stamp."""

    def __init__(self, period: float):
        self.period_us = period * 1e6
        self.received = 0  # valid states, duplicates included
        self.duplicates = 0  # a stamp seen before (a resend or a duplicated datagram)
        self.reordered = 0  # older than the newest, not seen before: arrived late
        self.lost = 0  # stamps skipped over by the newest and not (yet) arrived
        self._newest_us: int | None = None
        self._seen = [-1] * _SEEN
        self._ages = RecentSamples(_AGES)
        # (wall, received, duplicates, reordered, lost) every _BUCKET_S, the last second
        self._marks: collections.deque[tuple[float, int, int, int, int]] = collections.deque(
            maxlen=round(_HEALTH_WINDOW_S / _BUCKET_S) + 1
        )
        self._next_mark = -math.inf
        self._last_wall = -math.inf

    @property
    def newest_us(self) -> int | None:
        """The newest stamp received."""
        return self._newest_us

    def on_state(self, t_us: int, wall: float) -> str:
        """'new', 'duplicate' or 'reordered' for a state stamped t_us arriving at `wall`."""
        self.received += 1
        self._last_wall = wall
        if wall >= self._next_mark:
            self._next_mark = wall + _BUCKET_S
            self._marks.append(
                (wall, self.received - 1, self.duplicates, self.reordered, self.lost)
            )
        # the stamps of the last _SEEN periods, each in its period's slot
        slot = round(t_us / self.period_us) % _SEEN
        seen = self._seen
        if seen[slot] == t_us:
            self.duplicates += 1
            return "duplicate"
        seen[slot] = t_us
        newest = self._newest_us
        if newest is None or t_us > newest:
            if newest is not None:
                gap = round((t_us - newest) / self.period_us) - 1
                if gap > 0:
                    self.lost += gap
            self._newest_us = t_us
            return "new"
        self.reordered += 1
        if self.lost:
            self.lost -= 1
        return "reordered"

    def add_age(self, age: float) -> None:
        """How long the newest state took to arrive (wall-clock seconds)."""
        self._ages.append(age)

    def restart(self) -> None:
        """The plant's time went back: a new stamp sequence."""
        self._newest_us = None
        self._seen = [-1] * _SEEN

    def snapshot(self) -> dict:
        """About the last second: states per second, loss, reordered and duplicated states;
        age on arrival p50/p99 (wall-clock ms) of the last 500 states."""
        marks = self._marks
        if not marks:
            return {"states_per_s": 0.0, "loss": 0.0, "reordered": 0, "duplicates": 0}
        w0, n0, d0, r0, l0 = marks[0]
        span = max(self._last_wall - w0, _BUCKET_S)
        n, lost = self.received - n0, self.lost - l0
        unique = n - (self.duplicates - d0)
        out = {
            "states_per_s": round(n / span, 1),
            "loss": round(max(0, lost) / max(1, unique + max(0, lost)), 4),
            "reordered": self.reordered - r0,
            "duplicates": self.duplicates - d0,
        }
        if self._ages:
            out.update(_age_percentiles(self._ages.last(500)))
        return out

    def totals(self) -> dict:
        """The whole flight, for the summary line."""
        unique = self.received - self.duplicates
        out = {
            "states": self.received,
            "lost": self.lost,
            "loss": f"{self.lost / max(1, unique + self.lost):.4f}",
            "reordered": self.reordered,
            "duplicates": self.duplicates,
        }
        if self._ages:
            out.update(_age_percentiles(self._ages.last()))
        return out


def _age_percentiles(ages: np.ndarray) -> dict:
    ordered = np.sort(ages)
    n = len(ordered)
    return {
        "age_p50_ms": round(float(ordered[n // 2]) * 1e3, 2),
        "age_p99_ms": round(float(ordered[min(n - 1, int(0.99 * n))]) * 1e3, 2),
    }
