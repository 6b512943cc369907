"""The fleet loop's share-out of its periodic work (`quadctl.flight.daemon.publish_held`,
`quadctl.flight.outbox`): each vehicle's periodic messages on its own phase of a fixed
grid, the zenoh states held back until nothing is due, and the link health a state
carries taken again only every `HEALTH_S`."""

from __future__ import annotations

import itertools
import math
import random
from dataclasses import dataclass

import pytest

from quadctl.flight.daemon import HOLD_MAX_S, PUBLISH_SLACK_S, publish_held
from quadctl.flight.link_clock import LinkClock, LinkHealth
from quadctl.flight.outbox import HEALTH_S, STATE_HZ, Outbox, next_on_grid

DT = 0.002


def test_periodic_messages_keep_to_their_grid_shifted_by_the_phase():
    rnd = random.Random(3)
    for _ in range(1000):
        now, period, phase = rnd.uniform(0, 1e4), rnd.choice((0.02, 0.05, 1.0)), rnd.random()
        due = next_on_grid(now, period, phase)
        assert now < due <= now + period + 1e-9
        k = due / period - phase
        assert abs(k - round(k)) < 1e-6  # on the grid (phase + k) * period
    # ten vehicles of a fleet, phases i/10: their 50 Hz states fall 2 ms apart
    dues = sorted(next_on_grid(100.0, 0.02, i / 10) for i in range(10))
    assert [b - a for a, b in itertools.pairwise(dues)] == pytest.approx([0.002] * 9)


@dataclass
class HeldState:
    """A daemon as `publish_held` sees it: when it is due, and since when a state waits."""

    due: float
    held_since: float | None
    published_at: float | None = None

    def publish(self, now: float) -> None:
        self.published_at, self.held_since = now, None


def test_a_fleet_publishes_its_held_states_when_nothing_is_due_soon():
    now = 10.0
    clock = lambda: now  # noqa: E731
    busy = [HeldState(now + 0.5 * PUBLISH_SLACK_S, now - 0.001), HeldState(now + 1.0, None)]
    publish_held(busy, clock)  # a command is due within the slack: the state waits
    assert busy[0].published_at is None and busy[0].held_since is not None
    idle = [HeldState(now + 2 * PUBLISH_SLACK_S, now - 0.001), HeldState(now + 1.0, None)]
    publish_held(idle, clock)
    assert idle[0].published_at == now and idle[1].published_at is None


def test_a_held_state_goes_out_after_waiting_its_longest_even_when_busy():
    now = 10.0
    late = [HeldState(now, now - 1.01 * HOLD_MAX_S), HeldState(now, now - 0.5 * HOLD_MAX_S)]
    publish_held(late, lambda: now)
    assert late[0].published_at == now and late[1].published_at is None


def test_the_link_health_a_state_carries_is_taken_again_every_health_period():
    health = LinkHealth(DT)
    outbox = Outbox("t", None, None, None, None, None, None, health, LinkClock(DT), False)
    wall = 0.0
    for k in range(100):
        wall = k * DT
        health.on_state(k * 2000, wall)
    first = outbox.link_health(None, wall)
    for k in range(100, 150):  # 50 more states, then 20 lost
        health.on_state(k * 2000, k * DT)
    health.on_state(170 * 2000, 150 * DT)
    assert outbox.link_health(None, wall + 0.5 * HEALTH_S) == first  # as taken
    fresh = outbox.link_health(None, wall + HEALTH_S)
    assert fresh["loss"] > 0 and first["loss"] == 0
    assert math.isfinite(fresh["states_per_s"])


def test_a_fleet_too_busy_for_slack_still_publishes_each_state_at_20_hz_or_more():
    """Every period a command is due at once (no slack ever): the states go out when held
    HOLD_MAX_S, and the next is due on the grid after that (the SPEC: at least 20 Hz)."""
    now = 0.0
    vehicle = HeldState(due=0.0, held_since=None)
    next_state, sent = 0.0, []
    for k in range(5000):  # 10 s of 2 ms periods
        now = k * DT
        vehicle.due = now  # always busy
        if now >= next_state and vehicle.held_since is None:
            vehicle.held_since = now  # the step's state, due: held
        publish_held([vehicle], lambda now=now: now)
        if vehicle.published_at is not None:
            sent.append(vehicle.published_at)
            next_state = next_on_grid(vehicle.published_at, 1.0 / STATE_HZ, 0.3)
            vehicle.published_at = None
    gaps = [b - a for a, b in itertools.pairwise(sent)]
    assert len(sent) > 200 and max(gaps) <= 1 / 20 + 1e-9
