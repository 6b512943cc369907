"""What the controller sends besides its commands (SPEC §4, §5).

`Outbox` sends everything but the commands: the controller's lines on stderr (`say`), the
zenoh state (at `STATE_HZ` of wall-clock time), plan and status events, the GCS telemetry,
the flight's events and notices (STATUSTEXT) as they happen, and at 1 Hz of wall-clock time
the HEARTBEAT (to the plant and the GCS) and the plant link's health (SYS_STATUS and
NAMED_VALUE_FLOAT to the GCS; `link_degraded` / `link_recovered` when it crosses the
limits). The flight computer is passed to each call: a restarted plant replaces it.

Each periodic message keeps to a fixed grid of wall-clock times, shifted by the outbox's
`phase`: a fleet flown by one process gives each vehicle its own phase, so their zenoh
states (≈ 0.1 ms of work each) fall in different control periods instead of all in one,
where they delayed the other vehicles' commands past their periods.
"""

from __future__ import annotations

import math
import sys

from bridge import mavlink as wire
from bridge import schemas
from bridge.link import Link, TlogWriter
from bridge.zenoh_link import ControllerLink
from quadctl.commands import Event
from quadctl.fleet.separation import PlanSamples, SeparationMonitor
from quadctl.flight.computer import FlightComputer
from quadctl.flight.gcs import GcsServer, telemetry
from quadctl.flight.link_clock import LinkClock, LinkHealth
from quadctl.state import ControlOutput, Reference, VehicleState

HEARTBEAT_S = 1.0
LINK_STATUS_S = 1.0
DEGRADED_LOSS = 0.1  # a second with this fraction of the states lost: link degraded
DEGRADED_AGE_MS = 50.0  # or with states this old on arrival (p99)
STATE_HZ = 50.0  # zenoh state publications per wall-clock second
STATE_HZ_LEAST = 20.0  # the SPEC's least (§5)
#: A fleet's, each vehicle: the SPEC's 20 with room. One publication costs ≈ 0.2 ms of the
#: core that serves every vehicle: at 50 Hz they took ≈ 15 % of a 20-vehicle controller.
FLEET_STATE_HZ = 25.0
HEALTH_S = 0.1  # the zenoh state's link health is taken again this often (wall clock)
PLAN_S = 1.0  # the plan is published again this often (wall clock), and on every new one


def next_on_grid(now: float, period: float, phase: float) -> float:
    """The first time after `now` of the schedule (phase + k)·period, k whole."""
    return (math.floor(now / period - phase) + 1.0 + phase) * period


class Outbox:
    """The controller's messages out but its commands; `zenoh` is set once declared."""

    def __init__(
        self,
        tag: str,
        mav,
        plant: Link,
        gcs: Link | None,
        tlog: TlogWriter | None,
        station: GcsServer | None,
        monitor: SeparationMonitor | None,
        health: LinkHealth,
        clock: LinkClock,
        realtime: bool,
    ):
        self.tag = tag  # what its lines on stderr begin with
        self.mav, self.plant, self.gcs, self.tlog = mav, plant, gcs, tlog
        self.station, self.monitor = station, monitor
        self.health, self.clock, self.realtime = health, clock, realtime
        self.zenoh: ControllerLink | None = None
        self.next_heartbeat = 0.0  # wall time
        self._next_link_status = 0.0
        self._next_state_pub = 0.0
        self.state_period = 1.0 / STATE_HZ  # wall-clock seconds between zenoh states
        self._next_plan_pub = 0.0
        self._link_degraded = False
        self._health: dict = {}
        self._next_health = 0.0
        self._held: tuple | None = None  # (state, reference, output, since)
        self._plan: PlanSamples | None = None  # the active trajectory's, as published
        self.phase = 0.0  # where in each period its periodic messages fall, in [0, 1)

    def say(self, text: str) -> None:
        """A line on stderr, after the tag."""
        print(f"{self.tag}: {text}", file=sys.stderr, flush=True)

    def status(self, event: str, **fields) -> None:
        """A status event on zenoh (if declared)."""
        if self.zenoh is not None:
            self.zenoh.publish_status(event, **fields)

    def to_gcs(self, frames: list[bytes]) -> None:
        """Frames to the GCS, and to the tlog as sent."""
        gcs, tlog = self.gcs, self.tlog
        for frame in frames:
            sent = gcs.send(frame)
            if tlog is not None:
                tlog.write(sent)

    def telemetry(self, fc: FlightComputer, state: VehicleState) -> None:
        """The GCS's periodic messages due at the state's (simulated) time."""
        station = self.station
        if station is not None and state.t >= station.next_due:
            self.to_gcs(station.tick(fc, state.t, state))

    def events(self, fc: FlightComputer) -> None:
        """The flight's events (a command switched in, a trajectory finished, a mission
        item reached) to zenoh as status events and to the GCS."""
        events, station, link = fc.events, self.station, self.zenoh
        while events:
            event = events.popleft()
            if station is not None:
                self.to_gcs(station.on_event(fc, event))
            if link is not None:
                if event["event"] == Event.ACCEPTED:
                    self._next_plan_pub = 0.0  # a new plan: tell the fleet at once
                link.publish_status(event.pop("event"), **event)

    def notices(self, fc: FlightComputer) -> None:
        """The flight's notices: on stderr, as STATUSTEXT to the GCS and status on zenoh."""
        notices = fc.notices
        while notices:
            what, text = notices.popleft()
            self.say(f"{what}: {text}")
            if self.station is not None:
                self.to_gcs(self.station.statustext(f"{what}: {text}"))
            self.status(what, reason=text)

    def offer_state(
        self, state: VehicleState, ref: Reference, out: ControlOutput, now: float
    ) -> None:
        """A step's state: held for `publish_held` when a zenoh state is due (`state_period`).
        A newer one replaces it; its wait counts from the first held."""
        if self.zenoh is None or now < self._next_state_pub:
            return
        since = now if self._held is None else self._held[3]
        self._held = (state, ref, out, since)

    @property
    def next_link_status(self) -> float:
        """When `link_status` sends next (wall time)."""
        return self._next_link_status

    @property
    def held_since(self) -> float | None:
        """Since when a state has waited to be published; None if none waits."""
        return None if self._held is None else self._held[3]

    def plan_due(self, now: float) -> bool:
        """The next publication carries the plan too (≈ 1 ms instead of ≈ 0.2)."""
        return now >= self._next_plan_pub

    def publish_held(self, fc: FlightComputer, now: float) -> None:
        """The held state, if any, published now (`publish_state`)."""
        held, self._held = self._held, None
        if held is not None:
            self.publish_state(fc, held[0], held[1], held[2], now)

    def restart(self) -> None:
        """A new flight (the plant restarted): no state held, the link health taken anew."""
        self._held = None
        self._plan = None
        self._next_health = 0.0

    def publish_state(
        self, fc: FlightComputer, state: VehicleState, ref: Reference, out: ControlOutput,
        now: float,
    ) -> None:  # fmt: skip
        """The state (with its reference, the link's health and the nearest vehicle), the
        separations crossed, and the plan when due."""
        link = self.zenoh
        self._next_state_pub = next_on_grid(now, self.state_period, self.phase)
        p, pd = state.position, ref.position
        monitor = self.monitor
        link.publish_state(
            schemas.encode_state(
                state.t,
                p,
                state.velocity,
                state.attitude,
                pd,
                (pd[0] - p[0], pd[1] - p[1], pd[2] - p[2]),
                fc.mode,
                out.omega,
                self.link_health(fc, now),
                monitor.nearest(p),
                fc.law.sliding(out) if fc.law_running else None,
            )
        )
        monitor.own_position(p)
        for other, distance in monitor.crossings(p):
            text = f"within {distance:.2f} m of {other} (separation {monitor.threshold:g} m)"
            self.say(f"separation: {text}")
            link.publish_status(Event.SEPARATION, vehicle=other, distance_m=round(distance, 3))
        if now >= self._next_plan_pub and fc.references is not None:
            self._publish_plan(fc, now)

    def _publish_plan(self, fc: FlightComputer, now: float) -> None:
        """The reference from now on, sampled, for the fleet's separation check; again
        every `PLAN_S` (a vehicle that joins later hears it too)."""
        self._next_plan_pub = now + PLAN_S
        active = fc.references.active
        if self._plan is None or self._plan.trajectory is not active:
            self._plan = PlanSamples(active, fc.t)
        self.zenoh.publish_plan(self._plan.window(fc.t))

    def link_health(self, fc: FlightComputer, now: float) -> dict:
        """The plant link now: the last second's states, loss, reordering, duplicates and
        ages, and in real time the prediction horizon and the clock's delays. Taken again
        every `HEALTH_S` (its percentiles cost ≈ 40 µs, and a second's figures move
        little in a tenth)."""
        if now >= self._next_health:
            self._next_health = now + HEALTH_S
            self._health = self.health.snapshot()
        out = dict(self._health)
        if self.realtime and self.clock.ready:
            out["uplink_ms"] = round(self.clock.uplink * 1e3, 2)  # wall clock
            out["horizon_ms"] = round(fc.horizon() * 1e3, 2)  # simulated
        return out

    def heartbeat(
        self, fc: FlightComputer, failsafe: bool, now: float, force: bool = False
    ) -> None:
        """HEARTBEAT to the plant (armed, HIL) and to the GCS (the commander's mode in
        PX4's encoding, armed, MAV_STATE: standby on the ground, active in the air,
        critical in failsafe); then what the links' signing has to say."""
        if not force and now < self.next_heartbeat:
            return
        self.next_heartbeat = next_on_grid(now, HEARTBEAT_S, self.phase)
        m2 = wire.mavlink2
        commander = fc.commander
        armed = commander.armed and not failsafe
        if failsafe:
            status = m2.MAV_STATE_CRITICAL
        elif fc.started and commander.in_air:
            status = m2.MAV_STATE_ACTIVE
        else:
            status = m2.MAV_STATE_STANDBY
        mode = wire.HIL_ENABLED | (wire.ARMED if armed else 0)
        sent = self.plant.send(wire.encode_heartbeat(self.mav, m2.MAV_TYPE_QUADROTOR, mode, status))
        if self.tlog is not None:
            self.tlog.write(sent)
        if self.station is not None:
            custom = commander.mode.custom_mode
            self.to_gcs([telemetry.heartbeat(self.station.mav, custom, armed, status)])
        for link in (self.plant, self.gcs):
            for notice in link.signing_notices() if link is not None else ():
                self.say(notice)

    def link_status(self, fc: FlightComputer, failsafe: bool, now: float) -> None:
        """Once a second: the link's health to the GCS, and `link_degraded` /
        `link_recovered` status events (and a line on stderr) when it crosses the limits."""
        if now < self._next_link_status or fc.estimate is None:
            return
        self._next_link_status = next_on_grid(now, LINK_STATUS_S, self.phase)
        h = self.health.snapshot()
        age = h.get("age_p99_ms", 0.0)
        if self.station is not None:
            self.to_gcs(
                wire.encode_link_status(
                    self.station.mav, fc.estimate, h["loss"], self.health.lost, age, not failsafe
                )
            )
        degraded = h["loss"] >= DEGRADED_LOSS or age >= DEGRADED_AGE_MS
        recovered = h["loss"] < 0.5 * DEGRADED_LOSS and age < 0.5 * DEGRADED_AGE_MS
        if degraded == self._link_degraded or (not degraded and not recovered):
            return
        self._link_degraded = degraded
        event = Event.LINK_DEGRADED if degraded else Event.LINK_RECOVERED
        self.say(
            f"{event.replace('_', ' ')}: {h['loss']:.1%} of the states lost, "
            f"{h['reordered']} reordered, {h['duplicates']} duplicated in the last second, "
            f"age p99 {age:g} ms"
        )
        self.status(event, **h)
