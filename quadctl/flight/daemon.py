"""`quadctl controller`: the control law of SPEC §2 behind MAVLink links (SPEC §4, §7).

The controller starts the exchange with a HEARTBEAT to the plant and answers with
HIL_ACTUATOR_CONTROLS. This module is the loop; its parts are `PlantIntake`
(`quadctl.flight.intake`: the plant's datagrams judged, one verdict a message, which the
loop acts on) and `Outbox` (`quadctl.flight.outbox`: everything sent but the commands). The
GCS link is served by `quadctl.flight.gcs.GcsServer` (commands, missions, parameters,
offboard setpoints in; ACKs and telemetry out, at the message intervals of simulated time
it keeps), polled between the plant's messages; HEARTBEAT (the commander's mode and armed
flag) and the link's health (SYS_STATUS, NAMED_VALUE_FLOAT) go out at 1 Hz of wall-clock
time, flight events (a mission item reached) and notices (STATUSTEXT) as they happen.

- Lockstep: every new state is answered at once with the command for its own time
  (time_usec echoed). A repeated state (the plant did not get the answer) is answered
  again with the command already computed: the control law steps once per state.
- Real time: the controller runs its own clock at the control rate (SPEC §7). Each tick
  takes the newest estimate, predicts it to the plant time its command will act
  (`LinkClock`: the plant's clock from arrivals and TIMESYNC round trips), computes the
  command for that time and sends it stamped with it, timed to reach the plant at
  `link_clock.ARRIVAL_PHASE` (0.3) of that period. A lost state is a longer prediction,
  not a missing step. Until the clock has `MIN_ARRIVALS` states (the plant's clock starts
  with the first command) every state is answered at once, as in lockstep.
- Late (reordered) and duplicated states are counted and ignored; the link's health
  (states per second, loss, reordering, duplicates, age on arrival) goes to the summary,
  the zenoh state and the GCS. A restarted plant — two states in a row stamped
  `intake.RESTART_JUMP_US` before the newest, or one earlier stamp sent
  `intake.RESTART_REPEATS` times in a row (a plant restarted early, resending its first
  state) — begins a new flight.
- No new state for `FAILSAFE_S`: failsafe. Commands stop, it is reported on stderr and
  counted; the heartbeat shows disarmed, MAV_STATE_CRITICAL. When states come back the
  estimate and the control law are re-initialised there and the flight resumes.
- Bad input (garbage, bad CRC, non-finite values) is counted and ignored, on both links.
- Zenoh (SPEC §5), when a session is given: commands are decoded and validated on zenoh's
  threads and flown through the FlightComputer's ReferenceManager; the state is published
  at `outbox.STATE_HZ` of wall-clock time (a fleet's vehicles at `FLEET_STATE_HZ`), status
  events as they happen, and the liveliness token is held while the daemon runs.
"""

from __future__ import annotations

import math
import selectors
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridge import mavlink as wire
from bridge import schemas
from bridge.frames import DEFAULT_HOME, Home, LocalTangentPlane
from bridge.link import Link, TlogWriter
from bridge.wire_kernels import CommandEncoder
from bridge.zenoh_link import ControllerLink, FleetWatch
from quadctl.commands import DEFAULT_VOLUME, Event, FlightVolume
from quadctl.fleet.separation import DEFAULT_THRESHOLD_M, SeparationMonitor
from quadctl.flight.computer import EstimatorSettings, FlightComputer
from quadctl.flight.gcs import GcsServer, ParameterStore
from quadctl.flight.intake import Kind, PlantIntake, Verdict
from quadctl.flight.link_clock import LinkClock, LinkHealth, RecentSamples
from quadctl.flight.outbox import FLEET_STATE_HZ, STATE_HZ_LEAST, Outbox, next_on_grid
from quadctl.flight_log import LiveChannels
from quadctl.metrics import MetricsStream
from quadctl.params import Gains, VehicleParams
from quadctl.processes import QuietHeap, settle_heap
from quadctl.record import Recorder, columns_of
from quadctl.state import ControlOutput, VehicleState

FAILSAFE_S = 0.1  # wall-clock seconds without a new state
FAILSAFES_KEPT = 100  # the report names the first this many
RECV_TIMEOUT_S = 0.01  # bounds failsafe detection and the reaction to a stop signal
PUBLISH_SLACK_S = 4e-4  # a fleet's loop publishes held zenoh states with this much time free
PLAN_SLACK_S = 1.5e-3  # and one that carries the plan with this much
# or once they have waited HOLD_MAX_S: a busy fleet's states, due on a grid of
# 1 / FLEET_STATE_HZ, then still go out within that, HOLD_MAX_S and two control periods
# (5 ms kept for them) of each other, at STATE_HZ_LEAST or more (the SPEC's least)
HOLD_MAX_S = 1.0 / STATE_HZ_LEAST - 1.0 / FLEET_STATE_HZ - 0.005
TIMESYNC_S = 0.05  # real time: a TIMESYNC request to the plant this often
GCS_POLL_S = 0.002  # the GCS link is read this often (wall clock)
GCS_READS = 32  # datagrams taken from it per read, at most
WAITING_NOTICE_S = 2.0  # no state at all this long after the start: say so, once
LINGER_S = 0.1  # lockstep: after the last step, until the plant is this long quiet
LINGER_MAX_S = 2.0  # and no longer
MAX_HORIZON_S = 0.25  # real time: never predict further than this (plant seconds)
COMPONENT = wire.mavlink2.MAV_COMP_ID_AUTOPILOT1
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
        self.progress, self.zenoh_session = progress, zenoh_session
        self._record_to, self._record_meta = record_to, record_meta or {}
        self.realtime = not settings.lockstep
        self.params = params or ParameterStore()
        self.monitor = (  # with zenoh: the fleet around (fed by a FleetWatch)
            SeparationMonitor(settings.vehicle_name, settings.separation)
            if zenoh_session is not None
            else None
        )
        self.fc = self._new_flight(vehicle, gains)
        self.dt = self.fc.dt
        self.omega_max = vehicle.motors.omega_max
        self._per_second = max(1, round(gains.control_rate))
        self.ltp = LocalTangentPlane(settings.home)
        self.mav = wire.new_mavlink(settings.system, COMPONENT)
        self._commands = CommandEncoder()
        self.station, self.gcs_decoder = self._gcs_services()
        self.live: LiveChannels | None = None  # --foxglove: the vehicle's live channels
        self.recorder = self._new_recorder()
        self.clock = LinkClock(self.dt, settings.speed_factor)
        self.health = LinkHealth(self.dt)
        self.outbox = Outbox(
            tag, self.mav, plant, gcs, tlog, self.station, self.monitor, self.health, self.clock,
            self.realtime,
        )  # fmt: skip
        decoder = wire.Decoder(wire.new_mavlink(settings.system, COMPONENT), plant.datagram)
        self.intake = PlantIntake(
            decoder, self.ltp, self.clock, self.health, self, self.outbox.say, self.realtime
        )
        self._init_loop_state()

    def _init_loop_state(self) -> None:
        """The loop's own state, before the first datagram: flags, counters, timers."""
        self.stop_requested = False  # a signal: stop now
        self.finished = False  # the flight has flown its duration
        self.failsafe = False
        self.steps = 0
        self.failsafes = 0
        self.failsafe_log: list[dict] = []  # the report's: when each began and ended
        self.beyond_horizon = 0  # real-time ticks with a state too old to predict from
        self.horizons = RecentSamples(30_000)  # a minute at 500 Hz
        self.last_state_wall = 0.0  # wall time of the last state flown or answered again
        self._last_state = 0.0  # wall time of the last valid state, repeats included
        self._last_frame = b""  # the last command sent (a repeated state gets it again)
        self._finished_at: float | None = None
        self._first_wall: float | None = None
        self._t_first: float | None = None  # the flight's first state time
        self._next_gcs_poll = 0.0
        self._next_timesync = 0.0
        self._periodic_at = 0.0  # when `_periodic` has something due again
        self._next_tick: float | None = None  # real time: when the next command leaves
        self.due = 0.0  # wall time: call service() again by then
        self._compute_s = 2e-4  # real time: a tick's work, measured (EWMA)
        # a fleet's loop publishes the zenoh states when nothing is due (`publish_held`)
        self.hold_publications = False

    def _gcs_services(self) -> tuple[GcsServer | None, wire.Decoder | None]:
        """The GCS link's services and decoder (None, None without a GCS link); the link is
        polled: the plant link is the one waited on."""
        gcs, cfg = self.gcs, self.cfg
        if gcs is None:
            return None, None
        gcs.timeout = 0.0
        station = GcsServer(
            wire.new_mavlink(cfg.system, COMPONENT), cfg.system, self.ltp, cfg.volume, self.params
        )
        return station, wire.Decoder(wire.new_mavlink(cfg.system, COMPONENT), gcs.datagram)

    def _new_recorder(self) -> Recorder:
        """The flight's record, streamed to `record_to` (if given) as it flies, its metrics
        kept block by block; no row stays in memory beyond its block."""
        self._metrics = MetricsStream(self.dt)
        recorder = Recorder(keep=False, on_block=self._add_block)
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
    def tag(self) -> str:
        """What its lines on stderr begin with."""
        return self.outbox.tag

    @property
    def zenoh(self) -> ControllerLink | None:
        """The vehicle's zenoh keys, once declared (`start`)."""
        return self.outbox.zenoh

    @property
    def started(self) -> bool:
        """A state has been flown (the flight computer started)."""
        return self.fc.started

    @property
    def invalid(self) -> int:
        """States with non-finite or impossible values."""
        return self.intake.invalid

    @property
    def ignored(self) -> int:
        """Plant messages neither a state nor an answer to our TIMESYNC."""
        return self.intake.ignored

    @property
    def restarts(self) -> int:
        """Plant restarts seen, each the start of a new flight."""
        return self.intake.restarts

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

    # --- messages -----------------------------------------------------------------------------

    def _handle(self, data: bytes, now: float) -> None:
        """A datagram of the plant link: its states acted on as the intake judges them."""
        for verdict in self.intake.feed(data, now):
            if verdict.state is not None:
                self._on_state(verdict, now)

    def _on_state(self, verdict: Verdict, now: float) -> None:
        """A valid state: its sender kept as the plant (a UDP server's peer), then a new
        flight begun, the state flown, or the answer to it sent again."""
        self._last_state = now
        plant = self.plant
        if plant.is_server and plant.last_address != plant.peer:
            plant.reply_to(plant.last_address)
        kind = verdict.kind
        if kind is Kind.NEW:
            self._fly(verdict, now)
        elif kind is Kind.RESTARTED:
            self._restart(verdict.state)
            if not self.finished:  # nothing new is flown after the duration
                self._fly(verdict, now)
        elif kind is Kind.REPEAT_OF_ANSWERED and self._next_tick is None:
            # Lockstep, or a real-time plant whose clock waits for its first command:
            # it did not get our answer.
            self.last_state_wall = now
            plant.send(self._last_frame)

    def _fly(self, verdict: Verdict, now: float) -> None:
        """A new state: measured, then answered at once (lockstep, and real time until the
        clock is ready: the command for the state's own time, its stamp echoed), or from
        now on by the ticks."""
        state, fc = verdict.state, self.fc
        if not fc.started:
            self._first_wall, self._t_first = now, state.t
        if self.failsafe:
            self._leave_failsafe(state, now)
        self.last_state_wall = now
        fc.measure(state, verdict.specific_force)
        self.outbox.notices(fc)
        if self.cfg.lockstep or not self.clock.ready:
            self._send(state.t, verdict.t_us, verdict.frame, now)
        elif self._next_tick is None:
            self._next_tick = self.due = now  # the clock is ready: ticking from now on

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
        command = self._commands.encode(
            self.mav, t_us, out.omega, self.omega_max, fc.commander.armed, self.cfg.lockstep
        )
        sent = self.plant.send(command)
        self.intake.answered_us, self._last_frame = t_us, command
        self._after_step(received, out, sent, now)

    def _after_step(
        self, received: bytes | None, out: ControlOutput, sent: bytes, now: float
    ) -> None:
        """The step's tlog, record, GCS telemetry, events and notices; the progress and the
        flight's end; the zenoh state and the live view."""
        fc, outbox, tlog = self.fc, self.outbox, self.tlog
        state = fc.seen
        if tlog is not None:
            if received is not None:
                tlog.write(received)
            tlog.write(sent)
        row = fc.record_row()
        if row is None:
            self.recorder.append(state, fc.reference, out)  # type: ignore[arg-type]
        else:
            self.recorder.add_row(row)
        self.steps += 1
        outbox.telemetry(fc, state)
        outbox.events(fc)
        outbox.notices(fc)
        k, flown = self.steps, self.flown
        duration = self.cfg.duration
        if self.progress is not None and duration is not None and k % self._per_second == 0:
            self.progress(min(flown, duration), duration)
        if duration is not None and flown >= duration - 0.5 * self.dt:
            self.finished = True
        outbox.offer_state(state, fc.reference, out, now)  # a fleet's loop may hold it
        if not self.hold_publications:
            outbox.publish_held(fc, now)
        live = self.live
        if live is not None and live.due(now):
            live.publish(now, state, fc.reference, out)

    @property
    def held_since(self) -> float | None:
        """Since when a zenoh state has waited to be published (`hold_publications`)."""
        return self.outbox.held_since

    def slack_needed(self, now: float) -> float:
        """The free time its held state's publication needs (`publish_held`)."""
        return PLAN_SLACK_S if self.outbox.plan_due(now) else PUBLISH_SLACK_S

    def publish(self, now: float) -> None:
        """The zenoh state held, if any, published now."""
        self.outbox.publish_held(self.fc, now)

    # --- the ground station -----------------------------------------------------------

    def _serve_gcs(self, now: float) -> None:
        """What the GCS sent since the last loop (at most `GCS_READS` datagrams), each
        message answered at once; then an upload's re-requests that are due."""
        gcs, station, outbox = self.gcs, self.station, self.outbox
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
                outbox.to_gcs(station.handle(self.fc, msg, t, now))
        outbox.to_gcs(station.missions.poll(now))
        outbox.notices(self.fc)

    # --- the flight's breaks ------------------------------------------------------------

    def _restart(self, state: VehicleState) -> None:
        """The plant restarted (the intake learns its clock and stamps anew): a new flight
        from `state`, the previous one's record dropped."""
        self.outbox.say(
            f"the plant's time went back to t = {state.t:.3f} s: a new flight "
            f"(the record of the previous {self.steps} steps is dropped)"
        )
        old, self.fc = self.fc, self._new_flight(self.fc.vehicle, self.fc.gains)
        old.close()
        self.outbox.restart()
        self.failsafe = False  # the new flight starts with this state
        self.recorder.close()
        self.recorder = self._new_recorder()
        self.steps = 0
        self._next_tick = None

    def _enter_failsafe(self, now: float) -> None:
        self.failsafe = True
        self.fc.commander.set_failsafe(True)
        self.failsafes += 1
        if len(self.failsafe_log) < FAILSAFES_KEPT:
            self.failsafe_log.append({"t_s": self._newest_t(), "duration_s": None})
        self._next_tick = None
        self.outbox.say(
            f"failsafe: no state for {FAILSAFE_S * 1000:.0f} ms (last at "
            f"t = {self._newest_t():.3f} s); not commanding"
        )
        self.outbox.heartbeat(self.fc, self.failsafe, now, force=True)
        self.outbox.status(Event.FAILSAFE, reason="no state from the plant", t=self._newest_t())

    def _newest_t(self) -> float:
        return (self.health.newest_us or 0) * 1e-6

    def _leave_failsafe(self, state: VehicleState, now: float) -> None:
        """States again: command again; the law and the estimate start over at this state
        if simulated time was lost meanwhile (in lockstep a silent plant waits for us, its
        time frozen: the flight goes on as if nothing happened, as it must to stay
        deterministic)."""
        self.failsafe = False
        self.fc.commander.set_failsafe(False)
        if self.failsafe_log and self.failsafe_log[-1]["duration_s"] is None:
            entry = self.failsafe_log[-1]
            entry["duration_s"], entry["t_resumed_s"] = now - self.last_state_wall, state.t
        seen = self.fc.seen
        if seen is None or state.t - seen.t > 1.5 * self.dt:
            self.fc.resume(state)
        self.outbox.say(
            f"states are back at t = {state.t:.3f} s after "
            f"{now - self.last_state_wall:.2f} s; commanding again"
        )

    # --- periodic messages ----------------------------------------------------------------

    def _timesync(self, now: float) -> None:
        """Real time, once the plant's clock runs: ask the plant for its clock."""
        if now < self._next_timesync or self.clock.arrivals == 0:
            return
        self._next_timesync = next_on_grid(now, TIMESYNC_S, self.outbox.phase)
        stamp = time.perf_counter_ns()
        self.intake.expect_timesync(stamp)
        self.plant.send(wire.encode_timesync(self.mav, 0, stamp))

    def _waiting(self, now: float) -> None:
        """No state at all `WAITING_NOTICE_S` after the start: say so, once."""
        if not self.fc.started and now >= self._waiting_notice:
            self._waiting_notice = float("inf")
            self.outbox.say(
                f"no state from the plant on {self.plant.url} after {WAITING_NOTICE_S:g} s: "
                "is it running, and do both sides have the same --signing-key (or none)?"
            )

    # --- loop -----------------------------------------------------------------------------------

    def run(self) -> int:
        """One vehicle: its loop, waiting on its plant link, until the flight's end or a
        signal."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._request_stop)
        clock = time.perf_counter
        plant = self.plant
        watch = None
        heap = QuietHeap()
        settle_heap()  # before it says what runs: from then on it is ready
        try:
            self.start()
            if self.zenoh is not None:
                watch = FleetWatch(self.zenoh_session, [self.monitor])
            heap.begin()
            while self.running(clock()):
                plant.timeout = min(RECV_TIMEOUT_S, max(0.0, self.due - clock()))
                data = plant.recv()
                now = clock()
                if data is not None:
                    self.receive(data, now)
                    now = clock()
                self.service(now)
                heap.tend(now)
        finally:
            heap.end()
            if watch is not None:
                watch.close()
            self.close()
        return 0

    def start(self) -> None:
        """Say what runs; with zenoh, declare the vehicle's keys (commands may come at once)."""
        cfg = self.cfg
        mode = "lockstep" if cfg.lockstep else f"real time x{cfg.speed_factor:g}"
        self.outbox.say(
            f"plant {self.plant.url}, GCS {self.gcs.url if self.gcs else 'none'}, "
            f"{1.0 / self.dt:g} Hz, {mode}, trajectory {cfg.trajectory}, law {cfg.law}"
        )
        self._waiting_notice = time.perf_counter() + WAITING_NOTICE_S
        if self.zenoh_session is not None:
            self.outbox.zenoh = ControllerLink(
                self.zenoh_session, schemas.keys(cfg.vehicle_name), cfg.volume, self._on_command
            )

    def running(self, now: float) -> bool:
        """Not signalled, and not past the flight's end (lockstep: and its linger)."""
        return not self.stop_requested and not (self.finished and self._lingered(now))

    def receive(self, data: bytes, now: float) -> None:
        """A datagram of the plant link, then the rest of its backlog (`PlantIntake.backlog`)."""
        self._handle(data, now)
        for more in self.intake.backlog(self.plant):
            self._handle(more, now)

    def service(self, now: float) -> None:
        """Everything due at `now`: failsafe, the real-time tick, the GCS, the periodic
        messages; `due` is then the wall time this must be called again (at the latest)."""
        fc, outbox = self.fc, self.outbox
        if (
            fc.started
            and not self.failsafe
            and not self.finished
            and now - self.last_state_wall > FAILSAFE_S
        ):
            self._enter_failsafe(now)
        tick = self._next_tick
        if tick is not None and now >= tick and not self.finished:
            self._tick(now)
        if self.station is not None and now >= self._next_gcs_poll:
            self._next_gcs_poll = now + GCS_POLL_S
            self._serve_gcs(now)
        if now >= self._periodic_at:
            self._periodic(now)
        due = min(now + RECV_TIMEOUT_S, outbox.next_heartbeat)
        if self._next_tick is not None and not self.finished:
            due = min(due, self._next_tick)
        if self.station is not None:
            due = min(due, self._next_gcs_poll)
        self.due = due

    def _periodic(self, now: float) -> None:
        """The periodic messages due (HEARTBEAT, link status, the waiting notice, TIMESYNC),
        then when the soonest of them is due again (`service` looks no sooner)."""
        fc, outbox = self.fc, self.outbox
        outbox.heartbeat(fc, self.failsafe, now)
        outbox.link_status(fc, self.failsafe, now)
        self._waiting(now)
        soonest = min(outbox.next_heartbeat, outbox.next_link_status)
        if not fc.started:
            soonest = min(soonest, self._waiting_notice)
        if self.realtime:
            self._timesync(now)
            soonest = min(soonest, self._next_timesync)
        self._periodic_at = soonest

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

    def _add_block(self, block) -> None:
        self._metrics.add(columns_of(block))

    def metrics(self) -> dict | None:
        """SPEC §3 metrics of the flight so far (None before two steps), with what was
        flown under `commands` (the reference manager's `flown`)."""
        self.recorder.flush()
        if self._metrics.rows < 2:
            return None
        m = self._metrics.result()
        wall = self.last_state_wall - (self._first_wall or self.last_state_wall)
        span = self.flown
        m["wall_time_s"] = wall
        m["realtime_factor"] = span / wall if wall > 0 else None
        refs = self.fc.references
        m["commands"] = list(refs.flown) if refs is not None else []
        m["failsafes"] = [dict(entry) for entry in self.failsafe_log]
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
            **self.intake.decoder.counters(),
            "ignored": self.ignored,
        }
        if self.plant.verifier is not None:
            fields.update(self.plant.verifier.counters())
        if self.realtime:
            fields["beyond_horizon"] = self.beyond_horizon
            if self.horizons:
                p50, p99 = np.percentile(self.horizons.last() * 1e3, [50, 99])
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


def publish_held(daemons: list[ControllerDaemon], clock: Callable[[], float]) -> None:
    """A fleet's held zenoh states, one after another while nothing is due within
    `PUBLISH_SLACK_S` (`PLAN_SLACK_S` for one with the plan), and any held `HOLD_MAX_S`
    regardless. Each costs ≈ 0.2 ms (with its plan, once a second, ≈ 1 ms): published at
    once, they held up the vehicles whose commands came next, past their periods."""
    soonest = min((d.due for d in daemons), default=math.inf)
    for daemon in daemons:
        since = daemon.held_since
        if since is None:
            continue
        now = clock()
        if soonest - now >= daemon.slack_needed(now) or now - since >= HOLD_MAX_S:
            daemon.publish(now)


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
    # select(2), not epoll: epoll's timeout is in whole milliseconds (Python rounds a
    # 0.1 ms wait up to 1 ms), and the ticks aim within a 2 ms period
    selector = selectors.SelectSelector()
    watch = None
    active: list[ControllerDaemon] = []
    heap = QuietHeap()
    settle_heap()  # before the daemons say what runs: from then on they are ready
    try:
        for i, daemon in enumerate(daemons):
            daemon.outbox.phase = i / len(daemons)  # their periodic work spread over time
            daemon.hold_publications = True
            daemon.outbox.state_period = 1.0 / FLEET_STATE_HZ
            daemon.start()
            daemon.plant.timeout = 0.0
            selector.register(daemon.plant.fileno(), selectors.EVENT_READ, daemon)
            active.append(daemon)
        if session is not None:
            watch = FleetWatch(session, [d.monitor for d in daemons])
        heap.begin()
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
                    after = clock()
                    if daemon.due <= after:  # what the datagram made due (its first tick)
                        daemon.service(after)
                        served.add(daemon)
            now = clock()
            for daemon in list(active):
                if daemon not in served and daemon.due <= now:
                    daemon.service(now)
                if (daemon.finished or daemon.stop_requested) and not daemon.running(now):
                    selector.unregister(daemon.plant.fileno())
                    active.remove(daemon)
                    daemon.publish(now)
                    daemon.close()
            publish_held(active, clock)
            heap.tend(now)
    finally:
        heap.end()
        if watch is not None:
            watch.close()
        for daemon in active:
            daemon.close()
        selector.close()
    return 0
