"""`quadctl controller`: the control law of SPEC §2 behind MAVLink links (SPEC §4, §7).

The controller starts the exchange with a HEARTBEAT to the plant and answers with
HIL_ACTUATOR_CONTROLS. The GCS link is served by `quadctl.flight.gcs.GcsServer` (commands,
missions, parameters, offboard setpoints in; ACKs and telemetry out, at the message
intervals of simulated time it keeps), polled between the plant's messages; HEARTBEAT (the
commander's mode and armed flag) and the link's health (SYS_STATUS, NAMED_VALUE_FLOAT) go
out at 1 Hz of wall-clock time, flight events (a mission item reached) and notices
(STATUSTEXT) as they happen.

- Lockstep: every new state is answered at once with the command for its own time
  (time_usec echoed). A repeated state (the plant did not get the answer) is answered
  again with the command already computed: the control law steps once per state.
- Real time: the controller runs its own clock at the control rate (SPEC §7). Each tick
  takes the newest estimate, predicts it to the plant time its command will act
  (`LinkClock`: the plant's clock from arrivals and TIMESYNC round trips), computes the
  command for that time and sends it stamped with it, timed to reach the plant in the
  middle of that period. A lost state is a longer prediction, not a missing step. Until
  the clock has `MIN_ARRIVALS` states (the plant's clock starts with the first command)
  every state is answered at once, as in lockstep.
- Late (reordered) and duplicated states are counted and ignored; the link's health
  (states per second, loss, reordering, duplicates, age on arrival) goes to the summary,
  the zenoh state and the GCS. A restarted plant — two states in a row stamped
  `RESTART_JUMP_US` before the newest, or one earlier stamp sent `RESTART_REPEATS` times
  in a row (a plant restarted early, resending its first state) — begins a new flight.
- No new state for `FAILSAFE_S`: failsafe. Commands stop, it is reported on stderr and
  counted; the heartbeat shows disarmed, MAV_STATE_CRITICAL. When states come back the
  estimate and the control law are re-initialised there and the flight resumes.
- Bad input (garbage, bad CRC, non-finite values) is counted and ignored, on both links.
- Zenoh (SPEC §5), when a session is given: commands are decoded and validated on zenoh's
  threads and flown through the FlightComputer's ReferenceManager; the state is published
  at `STATE_HZ` of wall-clock time, status events as they happen, and the liveliness token
  is held while the daemon runs.
"""

from __future__ import annotations

import collections
import selectors
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridge import mavlink as wire
from bridge import schemas
from bridge.frames import DEFAULT_HOME, Home, LocalTangentPlane
from bridge.link import Link, TlogWriter
from bridge.zenoh_link import ControllerLink, FleetWatch
from quadctl.commands import DEFAULT_VOLUME, Event, FlightVolume
from quadctl.fleet.separation import DEFAULT_THRESHOLD_M, SeparationMonitor, sample_plan
from quadctl.flight.computer import EstimatorSettings, FlightComputer
from quadctl.flight.gcs import GcsServer, ParameterStore, telemetry
from quadctl.flight.link_clock import LinkClock, LinkHealth, SpeedMeter
from quadctl.flight_log import LiveChannels
from quadctl.metrics import flight_metrics
from quadctl.params import Gains, VehicleParams
from quadctl.record import Recorder
from quadctl.state import ControlOutput, VehicleState

FAILSAFE_S = 0.1  # wall-clock seconds without a new state
RECV_TIMEOUT_S = 0.01  # bounds failsafe detection and the reaction to a stop signal
HEARTBEAT_S = 1.0
LINK_STATUS_S = 1.0
DEGRADED_LOSS = 0.1  # a second with this fraction of the states lost: link degraded
DEGRADED_AGE_MS = 50.0  # or with states this old on arrival (p99)
TIMESYNC_S = 0.05  # real time: a TIMESYNC request to the plant this often
GCS_POLL_S = 0.002  # the GCS link is read this often (wall clock)
GCS_READS = 32  # datagrams taken from it per read, at most
DRAIN_READS = 256  # datagrams of the plant link read before the next command, at most
STATE_HZ = 50.0  # zenoh state publications per wall-clock second
PLAN_S = 1.0  # the plan is published again this often (wall clock), and on every new one
RESTART_JUMP_US = 500_000  # two states this much older than the newest: the plant restarted
RESTART_REPEATS = 3  # or one older stamp this many times in a row
WAITING_NOTICE_S = 2.0  # no state at all this long after the start: say so, once
LINGER_S = 0.1  # lockstep: after the last step, until the plant is this long quiet
LINGER_MAX_S = 2.0  # and no longer
MAX_HORIZON_S = 0.25  # real time: never predict further than this (plant seconds)
COMPONENT = wire.mavlink2.MAV_COMP_ID_AUTOPILOT1
GCS_PORT = 14550
_OUTSTANDING_SYNCS = 64  # TIMESYNC requests whose answers are still taken
DEFAULT_ESTIMATOR = EstimatorSettings()


@dataclass(frozen=True)
class ControllerSettings:
    trajectory: str = "hover"
    duration: float | None = None  # stop after this many simulated seconds
    lockstep: bool = True  # answer each state (else: real time, the controller's clock)
    speed_factor: float = 1.0  # real time: the plant's simulated seconds per wall second
    home: Home = DEFAULT_HOME
    system: int = 1
    estimator: EstimatorSettings = DEFAULT_ESTIMATOR
    vehicle_name: str = schemas.DEFAULT_VEHICLE
    volume: FlightVolume = DEFAULT_VOLUME
    on_ground: bool = False  # start disarmed on the ground, waiting for a GCS or zenoh
    separation: float = DEFAULT_THRESHOLD_M  # a fleet: closer than this to another is said
    law: str = "bsmc"  # the control law (`quadctl.control.laws`); the gains are its


class ControllerDaemon:
    """The controller's event loop; `run()` returns the process exit status."""

    def __init__(
        self,
        vehicle: VehicleParams,
        gains: Gains,
        settings: ControllerSettings,
        plant: Link,
        gcs: Link | None = None,
        tlog: TlogWriter | None = None,
        progress: Callable[[float, float], None] | None = None,
        zenoh_session=None,
        params: ParameterStore | None = None,
        tag: str = "controller",
        record_to: Path | None = None,
        record_meta: dict | None = None,
    ):
        self.cfg, self.plant, self.gcs, self.tlog = settings, plant, gcs, tlog
        self._record_to, self._record_meta = record_to, record_meta or {}
        self.tag = tag  # what its lines on stderr begin with
        self.realtime = not settings.lockstep
        self.params = params or ParameterStore()
        self.monitor = (  # with zenoh: the fleet around (fed by a FleetWatch)
            SeparationMonitor(settings.vehicle_name, settings.separation)
            if zenoh_session is not None
            else None
        )
        self.fc = self._new_flight(vehicle, gains)
        self.zenoh_session = zenoh_session
        self.zenoh: ControllerLink | None = None
        self._next_state_pub = 0.0
        self.dt = self.fc.dt
        self.omega_max = vehicle.motors.omega_max
        self.ltp = LocalTangentPlane(settings.home)
        self.mav = wire.new_mavlink(settings.system, COMPONENT)
        self.decoder = wire.Decoder(wire.new_mavlink(settings.system, COMPONENT), plant.datagram)
        self.station: GcsServer | None = None  # the GCS link's services
        self.live: LiveChannels | None = None  # --foxglove: the vehicle's live channels
        if gcs is not None:
            gcs.timeout = 0.0  # polled: the plant link is the one waited on
            self.gcs_mav = wire.new_mavlink(settings.system, COMPONENT)
            self.gcs_decoder = wire.Decoder(
                wire.new_mavlink(settings.system, COMPONENT), gcs.datagram
            )
            self.station = GcsServer(
                self.gcs_mav, settings.system, self.ltp, settings.volume, self.params
            )
        self.recorder = self._new_recorder()
        self.progress = progress
        self.clock = LinkClock(self.dt, settings.speed_factor)
        self.health = LinkHealth(self.dt)
        self._dt_us = wire.sim_time_usec(self.dt)
        self._rate_warned = False
        self._per_second = max(1, round(gains.control_rate))
        self.stop_requested = False  # a signal: stop now
        self.finished = False  # the flight has flown its duration
        self.failsafe = False
        self.steps = 0
        self.invalid = 0  # states with non-finite or impossible values
        self.failsafes = 0
        self.restarts = 0
        self.ignored = 0
        self.beyond_horizon = 0  # real-time ticks with a state too old to predict from
        self.horizons: collections.deque[float] = collections.deque(maxlen=30_000)
        self._old: tuple[int, int] = (-1, 0)  # (stamp, count) of old states in a row
        self._answered_us = -1  # lockstep: the state the cached command answers
        self._last_frame = b""
        self._last_state_wall = 0.0
        self._last_state = 0.0  # wall time of the last valid state, repeats included
        self._finished_at: float | None = None
        self._first_wall: float | None = None
        self._t_first: float | None = None  # the flight's first state time
        self._next_heartbeat = 0.0
        self._next_link_status = 0.0
        self._next_gcs_poll = 0.0
        self._next_plan_pub = 0.0
        self._link_degraded = False
        self._next_timesync = 0.0
        self._syncs: collections.deque[int] = collections.deque(maxlen=_OUTSTANDING_SYNCS)
        self._speed = SpeedMeter()
        self._next_tick: float | None = None  # real time: when the next command leaves
        self.due = 0.0  # wall time: call service() again by then
        self._compute_s = 2e-4  # real time: a tick's work, measured (EWMA)
        self._to_state = {
            wire.HIL_STATE: wire.state_from_hil_state,
            wire.HIL_STATE_QUATERNION: wire.state_from_hil_state_quaternion,
        }

    def _new_recorder(self) -> Recorder:
        """The flight's record, streamed to `record_to` (if given) as it flies."""
        recorder = Recorder()
        if self._record_to is not None:
            target = self._record_to
            recorder.stream_to(target.parent, target.name, **self._record_meta, dt=self.dt)
        return recorder

    def _new_flight(self, vehicle: VehicleParams, gains: Gains) -> FlightComputer:
        cfg = self.cfg
        fc = FlightComputer(
            vehicle, gains, cfg.trajectory, cfg.volume, cfg.lockstep, cfg.estimator, cfg.on_ground,
            cfg.law,
        )  # fmt: skip
        self.params.apply(fc)
        monitor = self.monitor
        fc.plan_check = monitor.conflict_error if monitor is not None else None
        return fc

    @property
    def flown(self) -> float:
        """Simulated seconds flown: from the first state to the last command's period end."""
        return 0.0 if self.fc.t is None else self.fc.t - self._t_first + self.dt

    def _on_command(self, kind: str, cmd, done) -> None:
        """A zenoh thread's decoded command (the flight may be replaced meanwhile)."""
        if self.failsafe:
            done(False, "failsafe: no state from the plant; not taking commands")
            return
        self.fc.submit(kind, cmd, done)

    def _publish(self, state: VehicleState, out: ControlOutput, now: float) -> None:
        link = self.zenoh
        if now < self._next_state_pub:
            return
        self._next_state_pub = now + 1.0 / STATE_HZ
        ref = self.fc.reference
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
                self.fc.mode,
                out.omega,
                self.link_health(),
                monitor.nearest(p),
                self.fc.law.sliding(out) if self.fc.law_running else None,
            )
        )
        for other, distance in monitor.crossings(p):
            text = f"within {distance:.2f} m of {other} (separation {monitor.threshold:g} m)"
            print(f"{self.tag}: separation: {text}", file=sys.stderr, flush=True)
            link.publish_status(Event.SEPARATION, vehicle=other, distance_m=round(distance, 3))
        if now >= self._next_plan_pub and self.fc.references is not None:
            self._publish_plan(now)

    def _publish_plan(self, now: float) -> None:
        """The reference from now on, sampled, for the fleet's separation check; again
        every `PLAN_S` (a vehicle that joins later hears it too)."""
        self._next_plan_pub = now + PLAN_S
        fc = self.fc
        self.zenoh.publish_plan(sample_plan(fc.references.active, fc.t))

    def link_health(self) -> dict:
        """The plant link now: the last second's states, loss, reordering, duplicates and
        ages, and in real time the prediction horizon and the clock's delays."""
        out = self.health.snapshot()
        if self.realtime and self.clock.ready:
            out["uplink_ms"] = round(self.clock.uplink * 1e3, 2)  # wall clock
            out["horizon_ms"] = round(self.fc.horizon() * 1e3, 2)  # simulated
        return out

    # --- messages -----------------------------------------------------------------------------

    def _handle(self, data: bytes, now: float) -> None:
        for kind, value, frame in self.decoder.feed(data):
            convert = self._to_state.get(kind)
            if convert is not None:
                self._on_state(value, convert, frame, now)
            elif kind is wire.TIMESYNC:
                self._on_timesync(value, now)
            else:
                self.ignored += 1  # heartbeats of the plant among them

    def _on_timesync(self, m, now: float) -> None:
        """An answer to one of our requests (matched by its echo) feeds the clock."""
        if m.tc1 != 0 and m.ts1 in self._syncs:
            self._syncs.remove(m.ts1)
            self.clock.on_timesync(m.ts1 * 1e-9, m.tc1 * 1e-9, now)
            if self._speed is not None:
                speed = self._speed.add_sync(m.ts1 * 1e-9, m.tc1 * 1e-9, now)
                newest = self.health.newest_us
                if newest is not None:  # restarted the estimates from the newest state
                    self._adopt_speed(speed, newest * 1e-6, self._last_state_wall)
        else:
            self.ignored += 1

    def _on_state(self, v: tuple, convert, frame: bytes, now: float) -> None:
        t_us = v[0]
        if not wire.state_values_finite(v):
            self.invalid += 1
            return
        try:
            state: VehicleState = convert(v, self.ltp)
        except (ValueError, ZeroDivisionError, OverflowError):  # e.g. a zero quaternion
            self.invalid += 1
            return
        self._last_state = now
        if self.plant.is_server and self.plant.last_address != self.plant.peer:
            self.plant.reply_to(self.plant.last_address)
        newest = self.health.newest_us
        if (self._old[1] or (newest is not None and t_us < newest)) and self._restarted(t_us):
            self._restart(state)
            newest = None
        kind = self.health.on_state(t_us, now)
        if kind != "new":
            if kind == "duplicate" and t_us == self._answered_us and self._next_tick is None:
                # Lockstep, or a real-time plant whose clock waits for its first command:
                # it did not get our answer.
                self._last_state_wall = now
                self.plant.send(self._last_frame)
            return
        if self.finished:
            return  # nothing new is flown after the duration
        if newest is not None and (t_us - newest) % self._dt_us:
            self._warn_spacing(t_us - newest)
        fresh = not self.fc.started
        if fresh:
            self._first_wall, self._t_first = now, state.t
        if self.realtime and not fresh:
            self.clock.on_state(state.t, now)
            if self.clock.ready:
                self.health.add_age(max(0.0, self.clock.age(state.t, now)))
            if self._speed is not None:
                self._check_speed(state.t, now)
        if self.failsafe:
            self._leave_failsafe(state, now)
        self._last_state_wall = now
        self.fc.measure(state, wire.specific_force_from(v))
        if self.fc.notices:
            self._say_notices()
        if self.cfg.lockstep or not self.clock.ready:
            self._answer(state.t, t_us, frame, now)
        elif self._next_tick is None:
            self._next_tick = now  # the clock is ready: ticking from now on

    def _restarted(self, t_us: int) -> bool:
        """A restarted plant: two states in a row from far before the newest (one alone may
        be a datagram held up on the link), or one earlier stamp again and again."""
        newest = self.health.newest_us
        if not self.fc.started or newest is None or t_us >= newest:
            self._old = (-1, 0)
            return False
        stamp, count = self._old
        far = t_us < newest - RESTART_JUMP_US
        count = count + 1 if far or t_us == stamp else 1
        self._old = (t_us, count)
        return (far and count >= 2) or count >= RESTART_REPEATS

    def _check_speed(self, t: float, now: float) -> None:
        self._adopt_speed(self._speed.add(t, now), t, now)

    def _adopt_speed(self, speed: float | None, t: float, now: float) -> None:
        """Once, half a second into a real-time flight (`SpeedMeter`): does the plant run
        at the --speed-factor given? If not, say so and fly at its speed (the clock's
        estimates start again from the state stamped t, read at `now`)."""
        if speed is None:
            return
        self._speed = None
        expected = self.cfg.speed_factor
        if abs(speed - expected) > 0.05 * expected:
            adopted = float(f"{speed:.3g}")
            print(
                f"{self.tag}: warning: the plant runs at {adopted:g} simulated seconds per "
                f"second, not --speed-factor {expected:g}; flying at its speed from now on "
                f"(give both the same --speed-factor: until now every prediction was off)",
                file=sys.stderr,
                flush=True,
            )
            self.clock.adopt_speed(adopted, t, now)

    def _warn_spacing(self, gap: int) -> None:
        if not self._rate_warned:
            self._rate_warned = True
            print(
                f"{self.tag}: warning: states are {gap / 1000:g} ms of simulated time apart, "
                f"the control period is {self._dt_us / 1000:g} ms: --rate must equal the "
                "plant's",
                file=sys.stderr,
                flush=True,
            )

    def _answer(self, t: float, t_us: int, received: bytes, now: float) -> None:
        """Lockstep, and real time until the clock is ready: the command for the state's
        own time, echoing its stamp."""
        self._send(t, t_us, received, now)

    def _tick(self, now: float) -> None:
        """Real time: the command for the period it will act in, predicted to it."""
        fc, clock = self.fc, self.clock
        newest = fc.estimate.t
        t = clock.acting_time(now + self._compute_s, newest)
        if fc.t is not None and t < fc.t + 0.5 * self.dt:
            t = fc.t + self.dt  # one command per period, in order
        self._next_tick = clock.send_time(t + self.dt) - self._compute_s
        if t - newest > MAX_HORIZON_S:
            self.beyond_horizon += 1
            return
        self._send(t, wire.sim_time_usec(t), None, now)
        self._compute_s += 0.05 * ((time.perf_counter() - now) - self._compute_s)
        self.horizons.append(t - newest)

    def _send(self, t: float, t_us: int, received: bytes | None, now: float) -> None:
        """The command acting from plant time t, stamped t_us; then the record, the
        telemetry and the zenoh state, while the plant integrates."""
        fc = self.fc
        out = fc.command(t)
        command = wire.encode_actuator_controls(
            self.mav, t_us, out.omega, self.omega_max, fc.commander.armed, self.cfg.lockstep
        )
        sent = self.plant.send(command)
        self._answered_us, self._last_frame = t_us, command
        self._after_step(received, out, sent, now)

    def _after_step(
        self, received: bytes | None, out: ControlOutput, sent: bytes, now: float
    ) -> None:
        state = self.fc.seen
        tlog = self.tlog
        if tlog is not None:
            if received is not None:
                tlog.write(received)
            tlog.write(sent)
        self.recorder.append(state, self.fc.reference, out)  # type: ignore[arg-type]
        self.steps += 1
        k = self.steps
        fc = self.fc
        station = self.station
        if station is not None and state.t >= station.next_due:
            self._to_gcs(station.tick(fc, state.t, state))
        if fc.events:
            self._take_events()
        if fc.notices:
            self._say_notices()
        flown = self.flown
        duration = self.cfg.duration
        if self.progress is not None and duration is not None and k % self._per_second == 0:
            self.progress(min(flown, duration), duration)
        if duration is not None and flown >= duration - 0.5 * self.dt:
            self.finished = True
        if self.zenoh is not None:
            self._publish(state, out, now)
        live = self.live
        if live is not None and live.due(now):
            live.publish(now, state, self.fc.reference, out)

    def _take_events(self) -> None:
        """The flight's events (a command switched in, a trajectory finished, a mission
        item reached) to zenoh as status events and to the GCS."""
        events, station, link = self.fc.events, self.station, self.zenoh
        while events:
            event = events.popleft()
            if station is not None:
                self._to_gcs(station.on_event(self.fc, event))
            if link is not None:
                if event["event"] == Event.ACCEPTED:
                    self._next_plan_pub = 0.0  # a new plan: tell the fleet at once
                link.publish_status(event.pop("event"), **event)

    def _say_notices(self) -> None:
        notices = self.fc.notices
        while notices:
            what, text = notices.popleft()
            print(f"{self.tag}: {what}: {text}", file=sys.stderr, flush=True)
            if self.station is not None:
                self._to_gcs(self.station.statustext(f"{what}: {text}"))
            if self.zenoh is not None:
                self.zenoh.publish_status(what, reason=text)

    # --- the ground station -----------------------------------------------------------

    def _serve_gcs(self, now: float) -> None:
        """What the GCS sent since the last loop (at most `GCS_READS` datagrams), each
        message answered at once; then an upload's re-requests that are due."""
        gcs, station = self.gcs, self.station
        tlog = self.tlog
        for _ in range(GCS_READS):
            data = gcs.recv()
            if data is None:
                break
            if gcs.is_server and gcs.last_address != gcs.peer:
                gcs.reply_to(gcs.last_address)
            if tlog is not None:
                tlog.write(data)
            t = self.fc.t if self.fc.t is not None else 0.0
            for _kind, msg, _frame in self.gcs_decoder.feed(data):
                if isinstance(msg, tuple):  # a control-loop message: not the GCS's to send
                    station.ignored += 1
                    continue
                self._to_gcs(station.handle(self.fc, msg, t, now))
        self._to_gcs(station.missions.poll(now))
        if self.fc.notices:
            self._say_notices()

    def _to_gcs(self, frames: list[bytes]) -> None:
        gcs, tlog = self.gcs, self.tlog
        for frame in frames:
            sent = gcs.send(frame)
            if tlog is not None:
                tlog.write(sent)

    def _restart(self, state: VehicleState) -> None:
        self.restarts += 1
        print(
            f"{self.tag}: the plant's time went back to t = {state.t:.3f} s: a new flight "
            f"(the record of the previous {self.steps} steps is dropped)",
            file=sys.stderr,
            flush=True,
        )
        old, self.fc = self.fc, self._new_flight(self.fc.vehicle, self.fc.gains)
        old.close()
        self.failsafe = False  # the new flight starts with this state
        self.recorder.close()
        self.recorder = self._new_recorder()
        self.steps = 0
        self.clock.reset()
        self.health.restart()
        self._next_tick = None
        self._answered_us = -1
        self._old = (-1, 0)
        self._syncs.clear()
        self._speed = SpeedMeter()

    def _enter_failsafe(self, now: float) -> None:
        self.failsafe = True
        self.fc.commander.set_failsafe(True)
        self.failsafes += 1
        self._next_tick = None
        print(
            f"{self.tag}: failsafe: no state for {FAILSAFE_S * 1000:.0f} ms (last at "
            f"t = {self._newest_t():.3f} s); not commanding",
            file=sys.stderr,
            flush=True,
        )
        self._heartbeat(now, force=True)
        if self.zenoh is not None:
            self.zenoh.publish_status(
                Event.FAILSAFE, reason="no state from the plant", t=self._newest_t()
            )

    def _newest_t(self) -> float:
        return (self.health.newest_us or 0) * 1e-6

    def _leave_failsafe(self, state: VehicleState, now: float) -> None:
        self.failsafe = False
        self.fc.commander.set_failsafe(False)
        self.fc.resume(state)
        print(
            f"{self.tag}: states are back at t = {state.t:.3f} s after "
            f"{now - self._last_state_wall:.2f} s; commanding again",
            file=sys.stderr,
            flush=True,
        )

    # --- periodic messages ----------------------------------------------------------------

    def _heartbeat(self, now: float, force: bool = False) -> None:
        """HEARTBEAT to the plant (armed, HIL) and to the GCS (the commander's mode in
        PX4's encoding, armed, MAV_STATE: standby on the ground, active in the air,
        critical in failsafe)."""
        if not force and now < self._next_heartbeat:
            return
        self._next_heartbeat = now + HEARTBEAT_S
        m2 = wire.mavlink2
        commander = self.fc.commander
        armed = commander.armed and not self.failsafe
        if self.failsafe:
            status = m2.MAV_STATE_CRITICAL
        elif self.fc.started and commander.in_air:
            status = m2.MAV_STATE_ACTIVE
        else:
            status = m2.MAV_STATE_STANDBY
        mode = wire.HIL_ENABLED | (wire.ARMED if armed else 0)
        sent = self.plant.send(wire.encode_heartbeat(self.mav, m2.MAV_TYPE_QUADROTOR, mode, status))
        if self.tlog is not None:
            self.tlog.write(sent)
        if self.station is not None:
            custom = commander.mode.custom_mode
            self._to_gcs([telemetry.heartbeat(self.gcs_mav, custom, armed, status)])
        for link in (self.plant, self.gcs):
            for notice in link.signing_notices() if link is not None else ():
                print(f"{self.tag}: {notice}", file=sys.stderr, flush=True)

    def _link_status(self, now: float) -> None:
        """Once a second: the link's health to the GCS, and `link_degraded` /
        `link_recovered` status events (and a line on stderr) when it crosses the limits."""
        if now < self._next_link_status or self.fc.estimate is None:
            return
        self._next_link_status = now + LINK_STATUS_S
        h = self.health.snapshot()
        age = h.get("age_p99_ms", 0.0)
        if self.station is not None:
            armable = not self.failsafe
            self._to_gcs(
                wire.encode_link_status(
                    self.gcs_mav, self.fc.estimate, h["loss"], self.health.lost, age, armable
                )
            )
        degraded = h["loss"] >= DEGRADED_LOSS or age >= DEGRADED_AGE_MS
        recovered = h["loss"] < 0.5 * DEGRADED_LOSS and age < 0.5 * DEGRADED_AGE_MS
        if degraded == self._link_degraded or (not degraded and not recovered):
            return
        self._link_degraded = degraded
        event = Event.LINK_DEGRADED if degraded else Event.LINK_RECOVERED
        print(
            f"{self.tag}: {event.replace('_', ' ')}: {h['loss']:.1%} of the states lost, "
            f"{h['reordered']} reordered, {h['duplicates']} duplicated in the last second, "
            f"age p99 {age:g} ms",
            file=sys.stderr,
            flush=True,
        )
        if self.zenoh is not None:
            self.zenoh.publish_status(event, **h)

    def _timesync(self, now: float) -> None:
        """Real time, once the plant's clock runs: ask the plant for its clock."""
        if now < self._next_timesync or self.clock.arrivals == 0:
            return
        self._next_timesync = now + TIMESYNC_S
        stamp = time.perf_counter_ns()
        self._syncs.append(stamp)
        self.plant.send(wire.encode_timesync(self.mav, 0, stamp))

    # --- loop -----------------------------------------------------------------------------------

    def run(self) -> int:
        """One vehicle: its loop, waiting on its plant link, until the flight's end or a
        signal."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._request_stop)
        clock = time.perf_counter
        plant = self.plant
        watch = None
        try:
            self.start()
            if self.zenoh is not None:
                watch = FleetWatch(self.zenoh_session, [self.monitor])
            while self.running(clock()):
                plant.timeout = min(RECV_TIMEOUT_S, max(0.0, self.due - clock()))
                data = plant.recv()
                now = clock()
                if data is not None:
                    self.receive(data, now)
                    now = clock()
                self.service(now)
        finally:
            if watch is not None:
                watch.close()
            self.close()
        return 0

    def start(self) -> None:
        """Say what runs; with zenoh, declare the vehicle's keys (commands may come at once)."""
        mode = "lockstep" if self.cfg.lockstep else f"real time x{self.cfg.speed_factor:g}"
        print(
            f"{self.tag}: plant {self.plant.url}, GCS {self.gcs.url if self.gcs else 'none'}, "
            f"{1.0 / self.dt:g} Hz, {mode}, trajectory {self.cfg.trajectory}, law {self.cfg.law}",
            file=sys.stderr,
            flush=True,
        )
        self._waiting_notice = time.perf_counter() + WAITING_NOTICE_S
        if self.zenoh_session is not None:
            self.zenoh = ControllerLink(
                self.zenoh_session,
                schemas.keys(self.cfg.vehicle_name),
                self.cfg.volume,
                self._on_command,
            )

    def running(self, now: float) -> bool:
        """Not signalled, and not past the flight's end (lockstep: and its linger)."""
        return not self.stop_requested and not (self.finished and self._lingered(now))

    def receive(self, data: bytes, now: float) -> None:
        """A datagram of the plant link, then the rest of its backlog."""
        self._handle(data, now)
        self._drain(now)

    def service(self, now: float) -> None:
        """Everything due at `now`: failsafe, the real-time tick, the GCS, the periodic
        messages; `due` is then the wall time this must be called again (at the latest)."""
        fc = self.fc
        if (
            fc.started
            and not self.failsafe
            and not self.finished
            and now - self._last_state_wall > FAILSAFE_S
        ):
            self._enter_failsafe(now)
        tick = self._next_tick
        if tick is not None and now >= tick and not self.finished:
            self._tick(now)
        if self.station is not None and now >= self._next_gcs_poll:
            self._next_gcs_poll = now + GCS_POLL_S
            self._serve_gcs(now)
        self._heartbeat(now)
        self._link_status(now)
        if not fc.started and now >= self._waiting_notice:
            self._waiting_notice = float("inf")
            print(
                f"{self.tag}: no state from the plant on {self.plant.url} after "
                f"{WAITING_NOTICE_S:g} s: is it running, and do both sides have the "
                "same --signing-key (or none)?",
                file=sys.stderr,
                flush=True,
            )
        if self.realtime:
            self._timesync(now)
        due = min(now + RECV_TIMEOUT_S, self._next_heartbeat)
        if self._next_tick is not None and not self.finished:
            due = min(due, self._next_tick)
        if self.station is not None:
            due = min(due, self._next_gcs_poll)
        self.due = due

    def close(self) -> None:
        """Answer the commands not taken (while zenoh can still carry them), undeclare the
        vehicle's keys, close its links, tlog and record."""
        self.fc.close()
        self.recorder.close()
        if self.zenoh is not None:
            self.zenoh.close()
        for link in (self.plant, self.gcs):
            if link is not None:
                link.close()
        if self.tlog is not None:
            self.tlog.close()

    def _drain(self, now: float) -> None:
        """Everything else the plant link holds (at most `DRAIN_READS` datagrams), before
        the next command: after a stall (the machine busy, the process descheduled) the
        backlog is read at once, so the command is computed from the newest state, not
        one per queued state from ever older ones (which would predict ever further ahead,
        each command costlier than the period, and never catch up)."""
        plant = self.plant
        plant.timeout = 0.0
        for _ in range(DRAIN_READS):
            data = plant.recv()
            if data is None:
                return
            self._handle(data, now)

    def _lingered(self, now: float) -> bool:
        """After the last step: in lockstep, stay until the plant has sent no state for
        `LINGER_S` (at most `LINGER_MAX_S`), answering repeats of the last state (its answer
        may have been lost; the plant would wait for it for ever); in real time, stop."""
        if self.realtime:
            return True
        if self._finished_at is None:
            self._finished_at = now
        return now - self._last_state > LINGER_S or now - self._finished_at > LINGER_MAX_S

    def _request_stop(self, signum, frame) -> None:
        self.stop_requested = True

    def metrics(self) -> dict | None:
        """SPEC §3 metrics of the flight so far (None before two steps)."""
        if len(self.recorder) < 2:
            return None
        m = flight_metrics(self.recorder.arrays(), self.dt)
        wall = self._last_state_wall - (self._first_wall or self._last_state_wall)
        span = self.flown
        m["wall_time_s"] = wall
        m["realtime_factor"] = span / wall if wall > 0 else None
        return m

    def summary(self) -> str:
        """The final line: `controller: summary key=value ...` (tests parse it)."""
        fields = {
            "steps": self.steps,
            "sim_s": f"{self.flown:.3f}",
            **self.health.totals(),
            "invalid": self.invalid,
            "failsafes": self.failsafes,
            "restarts": self.restarts,
            **self.decoder.counters(),
            "ignored": self.ignored,
        }
        if self.plant.verifier is not None:
            fields.update(self.plant.verifier.counters())
        if self.realtime:
            fields["beyond_horizon"] = self.beyond_horizon
            if self.horizons:
                p50, p99 = np.percentile(np.array(self.horizons) * 1e3, [50, 99])
                fields["horizon_p50_ms"] = f"{p50:.2f}"
                fields["horizon_p99_ms"] = f"{p99:.2f}"
            if self.clock.ready:
                fields["uplink_ms"] = f"{self.clock.uplink * 1e3:.2f}"
                fields["clock"] = "timesync" if self.clock.synchronised else "arrivals"
        fields["estimator"] = self.fc.estimator_source if self.fc.estimator else "none"
        if self.tlog is not None:
            fields["tlog_frames"] = self.tlog.frames
        if self.zenoh is not None:
            fields["commands_accepted"] = self.zenoh.accepted
            fields["commands_rejected"] = self.zenoh.rejected
            refs = self.fc.references
            if refs is not None and refs.latencies:
                p50, p99 = np.percentile(np.array(refs.latencies) * 1e6, [50, 99])
                fields["command_latency_p50_us"] = f"{p50:.0f}"
                fields["command_latency_p99_us"] = f"{p99:.0f}"
        return f"{self.tag}: summary " + " ".join(f"{k}={v}" for k, v in fields.items())


def run_fleet(daemons: list[ControllerDaemon], session=None) -> int:
    """Several vehicles' controllers in one process (`quadctl controller --vehicles N`):
    one loop waits on all their plant links at once and serves each daemon what is due
    (its datagrams, its tick, its GCS, its periodic messages); one zenoh session carries
    every vehicle's keys and one FleetWatch feeds every separation monitor. Returns when
    every flight has ended, or on a signal."""

    def request_stop(signum, frame) -> None:
        for daemon in daemons:
            daemon.stop_requested = True

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, request_stop)
    clock = time.perf_counter
    selector = selectors.DefaultSelector()
    watch = None
    active: list[ControllerDaemon] = []
    try:
        for daemon in daemons:
            daemon.start()
            daemon.plant.timeout = 0.0
            selector.register(daemon.plant.fileno(), selectors.EVENT_READ, daemon)
            active.append(daemon)
        if session is not None:
            watch = FleetWatch(session, [d.monitor for d in daemons])
        while active:
            now = clock()
            wait = min(d.due for d in active) - now
            ready = selector.select(min(RECV_TIMEOUT_S, max(0.0, wait)))
            now = clock()
            served = set()
            for key, _ in ready:
                daemon = key.data
                data = daemon.plant.recv()
                if data is not None:
                    daemon.receive(data, now)
                    daemon.service(clock())
                    served.add(daemon)
            now = clock()
            for daemon in list(active):
                if daemon not in served and daemon.due <= now:
                    daemon.service(now)
                if not daemon.running(now):
                    selector.unregister(daemon.plant.fileno())
                    active.remove(daemon)
                    daemon.close()
    finally:
        if watch is not None:
            watch.close()
        for daemon in active:
            daemon.close()
        selector.close()
    return 0
