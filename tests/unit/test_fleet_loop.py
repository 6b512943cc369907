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

from bridge import schemas
from quadctl.fleet.separation import SeparationMonitor
from quadctl.flight.daemon import HOLD_MAX_S, PLAN_SLACK_S, PUBLISH_SLACK_S, publish_held
from quadctl.flight.link_clock import LinkClock, LinkHealth
from quadctl.flight.outbox import FLEET_STATE_HZ, HEALTH_S, Outbox, next_on_grid
from quadctl.state import ZERO3, ControlOutput, Reference, VehicleState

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
    plan: bool = False  # its next publication carries the plan

    def slack_needed(self, now: float) -> float:
        return PLAN_SLACK_S if self.plan else PUBLISH_SLACK_S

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
    with_plan = [HeldState(now + 2 * PUBLISH_SLACK_S, now - 0.001, plan=True)]
    publish_held(with_plan, clock)  # its plan (≈ 1 ms) would not fit: it waits
    assert with_plan[0].published_at is None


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


class ZenohLink:
    """What the outbox publishes to: the states' payloads, kept."""

    def __init__(self):
        self.states: list[dict] = []

    def publish_state(self, payload: bytes) -> None:
        self.states.append(schemas.decode_state(payload))

    def publish_status(self, event: str, **fields) -> None:
        pass


class Flight:
    """The flight computer as a state's publication reads it (no law running, no plan)."""

    mode, law_running, references = "hover", False, None


def fleet_outbox(phase: float = 0.0) -> Outbox:
    outbox = Outbox("t", None, None, None, None, None, SeparationMonitor("uav1"),
                    LinkHealth(DT), LinkClock(DT), False)  # fmt: skip
    outbox.zenoh, outbox.phase = ZenohLink(), phase
    outbox.state_period = 1.0 / FLEET_STATE_HZ  # as `run_fleet` sets it
    return outbox


def step_at(t: float) -> tuple[VehicleState, Reference, ControlOutput]:
    state = VehicleState(t, (t, 0.0, 1.0), ZERO3, ZERO3, ZERO3)
    return state, Reference((t, 0.0, 2.0)), ControlOutput((600.0,) * 4, 0.0, ZERO3, ZERO3, False)


def test_a_held_state_is_the_newest_and_waits_from_the_first_held():
    outbox = fleet_outbox()
    for k in range(5):  # five steps while a state is due and held
        outbox.offer_state(*step_at(k * DT), 1.0 + k * DT)
    assert outbox.held_since == 1.0
    outbox.publish_held(Flight(), 1.01)
    (sent,) = outbox.zenoh.states
    assert sent["t"] == pytest.approx(4 * DT) and sent["setpoint"][0] == pytest.approx(4 * DT)
    assert outbox.held_since is None
    outbox.offer_state(*step_at(0.02), 1.011)  # not due again before the next grid point
    assert outbox.held_since is None


def test_a_restarted_plant_drops_the_held_state():
    outbox = fleet_outbox()
    outbox.offer_state(*step_at(0.0), 1.0)
    outbox.restart()
    outbox.publish_held(Flight(), 1.001)
    assert outbox.held_since is None and outbox.zenoh.states == []


def test_a_fleet_too_busy_for_slack_still_publishes_each_state_at_20_hz_or_more():
    """Every period a command is due at once (no slack ever): each state goes out once
    held HOLD_MAX_S, the next is due on the grid after that (the SPEC: at least 20 Hz)."""
    outbox = fleet_outbox(phase=0.3)

    class Busy:  # a daemon of the fleet, as `publish_held` sees it
        due = 0.0
        held_since = property(lambda self: outbox.held_since)
        slack_needed = staticmethod(lambda now: PUBLISH_SLACK_S)
        publish = staticmethod(lambda now: outbox.publish_held(Flight(), now))

    vehicle = Busy()
    for k in range(5000):  # 10 s of 2 ms periods
        now = 100.0 + k * DT
        vehicle.due = now  # a command due at once: no slack
        outbox.offer_state(*step_at(k * DT), now)
        publish_held([vehicle], lambda now=now: now)
    sent = [s["t"] for s in outbox.zenoh.states]
    gaps = [b - a for a, b in itertools.pairwise(sent)]
    assert len(sent) > 200 and max(gaps) <= 1 / 20 + 1e-9
