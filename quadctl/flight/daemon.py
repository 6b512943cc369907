"""`quadctl controller`: the control law of SPEC §2 behind MAVLink links (SPEC §4).

The controller starts the exchange with a HEARTBEAT to the plant, answers every
HIL_STATE / HIL_STATE_QUATERNION with HIL_ACTUATOR_CONTROLS (time_usec echoed), and sends
GCS telemetry: HEARTBEAT at 1 Hz, ATTITUDE, LOCAL_POSITION_NED and GLOBAL_POSITION_INT at
`TELEMETRY_HZ` of simulated time. The command goes out first; logging, recording and
telemetry follow, while the plant integrates.

- A repeated state (same time_usec, the plant did not get the answer) is answered again
  with the command already computed: the control law steps once per state.
- No state for `FAILSAFE_S`: failsafe. Commands stop (they only ever answer states), it is
  reported on stderr and counted; the heartbeat shows disarmed, MAV_STATE_CRITICAL. When
  states come back the flight resumes; if simulated time moved on meanwhile, the control
  law is re-initialised at the new state.
- States stamped earlier than the last one mean a restarted plant: a new flight begins.
- Bad input (garbage, bad CRC, non-finite values) is counted and ignored.
- Position and velocity go through `StateEstimator` (quantised over MAVLink); the control
  law, the record and the telemetry see the estimate.
- Zenoh (SPEC §5), when a session is given: commands are decoded and validated on zenoh's
  threads and flown through the FlightComputer's ReferenceManager; the state is published
  at `STATE_HZ` of wall-clock time, status events as they happen, and the liveliness token
  is held while the daemon runs.
"""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from bridge import mavlink as wire
from bridge import schemas
from bridge.frames import DEFAULT_HOME, Home, LocalTangentPlane
from bridge.link import Link, TlogWriter
from bridge.zenoh_link import ControllerLink
from quadctl.control import ControlOutput
from quadctl.flight.computer import FlightComputer
from quadctl.flight.estimator import StateEstimator
from quadctl.offline.metrics import flight_metrics
from quadctl.params import Gains, VehicleParams
from quadctl.record import Recorder
from quadctl.state import VehicleState

FAILSAFE_S = 0.1  # wall-clock seconds without a state
RECV_TIMEOUT_S = 0.01  # bounds failsafe detection and the reaction to a stop signal
HEARTBEAT_S = 1.0
TELEMETRY_HZ = 25.0
STATE_HZ = 50.0  # zenoh state publications per wall-clock second
RESTART_JUMP_US = 500_000  # a state this much older than the last: the plant restarted
OPEN_ENDED_RECORD_S = 600.0  # an open-ended flight records its last 5 to 10 minutes
COMPONENT = wire.mavlink2.MAV_COMP_ID_AUTOPILOT1
GCS_PORT = 14550


@dataclass(frozen=True)
class ControllerSettings:
    trajectory: str = "hover"
    duration: float | None = None  # stop after this many simulated seconds
    lockstep: bool = True  # the HIL_ACTUATOR_CONTROLS flag
    home: Home = DEFAULT_HOME
    system: int = 1
    estimator_time_constant: float = 0.05  # s; 0 = fly on the raw quantised measurements
    vehicle_name: str = schemas.DEFAULT_VEHICLE
    volume: schemas.FlightVolume = schemas.DEFAULT_VOLUME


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
    ):
        self.cfg, self.plant, self.gcs, self.tlog = settings, plant, gcs, tlog
        self.fc = self._new_flight(vehicle, gains)
        self.estimator = (
            None
            if settings.estimator_time_constant == 0
            else StateEstimator(
                1.0 / gains.control_rate, settings.estimator_time_constant, vehicle.gravity
            )
        )
        self.zenoh_session = zenoh_session
        self.zenoh: ControllerLink | None = None
        self._next_state_pub = 0.0
        self.dt = self.fc.dt
        self.omega_max = vehicle.motors.omega_max
        self.ltp = LocalTangentPlane(settings.home)
        self.mav = wire.new_mavlink(settings.system, COMPONENT)
        self.decoder = wire.Decoder(wire.new_mavlink(settings.system, COMPONENT), plant.datagram)
        self.recorder = self._new_recorder()
        self.progress = progress
        self._dt_us = wire.sim_time_usec(self.dt)
        self._telemetry_every = max(1, round(gains.control_rate / TELEMETRY_HZ))
        self._per_second = max(1, round(gains.control_rate))
        self._step_limit = (
            None if settings.duration is None else round(settings.duration * gains.control_rate)
        )
        self.stop_requested = False
        self.failsafe = False
        self.steps = 0
        self.states = 0
        self.repeats = 0  # repeated states answered with the cached command
        self.skipped = 0  # states missing from the sequence
        self.invalid = 0  # states with non-finite or impossible values
        self.stale = 0  # states older than the last one (reordered datagrams)
        self.failsafes = 0
        self.restarts = 0
        self.ignored = 0
        self._last_us = -1
        self._last_frame = b""
        self._last_state_wall = 0.0
        self._first_wall: float | None = None
        self._next_heartbeat = 0.0
        self._rate_warned = False
        self._to_state = {
            wire.HIL_STATE: wire.state_from_hil_state,
            wire.HIL_STATE_QUATERNION: wire.state_from_hil_state_quaternion,
        }

    def _new_recorder(self) -> Recorder:
        if self.cfg.duration is not None:
            return Recorder()
        return Recorder(max_rows=round(OPEN_ENDED_RECORD_S / self.dt))

    def _new_flight(self, vehicle: VehicleParams, gains: Gains) -> FlightComputer:
        cfg = self.cfg
        return FlightComputer(vehicle, gains, cfg.trajectory, cfg.volume, cfg.lockstep)

    def _on_command(self, kind: str, cmd, done) -> None:
        """A zenoh thread's decoded command (the flight may be replaced meanwhile)."""
        if self.failsafe:
            done(False, "failsafe: no state from the plant; not taking commands")
            return
        self.fc.submit(kind, cmd, done)

    def _publish(self, state: VehicleState, out: ControlOutput, now: float) -> None:
        link = self.zenoh
        events = self.fc.references.events if self.fc.references is not None else None
        while events:
            event = events.popleft()
            link.publish_status(event.pop("event"), **event)
        if now < self._next_state_pub:
            return
        self._next_state_pub = now + 1.0 / STATE_HZ
        ref = self.fc.reference
        p, pd = state.position, ref.position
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
            )
        )

    # --- messages -----------------------------------------------------------------------------

    def _handle(self, data: bytes, now: float) -> None:
        for kind, value, frame in self.decoder.feed(data):
            convert = self._to_state.get(kind)
            if convert is not None:
                self._on_state(value, convert, frame, now)
            else:
                self.ignored += 1  # heartbeats of the plant among them

    def _on_state(self, v: tuple, convert, frame: bytes, now: float) -> None:
        t_us = v[0]
        if t_us == self._last_us:
            self.repeats += 1
            self._last_state_wall = now
            self.plant.send(self._last_frame)
            return
        if not wire.state_values_finite(v):
            self.invalid += 1
            return
        try:
            state: VehicleState = convert(v, self.ltp)
        except (ValueError, ZeroDivisionError, OverflowError):  # e.g. a zero quaternion
            self.invalid += 1
            return
        self.states += 1
        fc = self.fc
        if self.plant.is_server and self.plant.last_address != self.plant.peer:
            self.plant.reply_to(self.plant.last_address)
        fresh = not fc.started
        if fresh:
            self._first_wall = now
        elif t_us < self._last_us - RESTART_JUMP_US:
            self._restart(state)
            fresh = True
        elif t_us < self._last_us:  # a late or duplicated datagram: not a new flight
            self.stale += 1
            return
        else:
            gap = t_us - self._last_us
            if gap != self._dt_us:
                fresh = self.failsafe  # the estimate cannot bridge lost time either
                self._gap(gap, state)
        if self.failsafe:
            self._leave_failsafe(state, now)
        if self.estimator is not None:
            if fresh:
                self.estimator.reset(state)
            state = self.estimator.step(state, wire.specific_force_from(v))
        fc = self.fc
        out = fc.step(state)
        command = wire.encode_actuator_controls(
            self.mav, t_us, out.omega, self.omega_max, True, self.cfg.lockstep
        )
        self.plant.send(command)
        # --- off the critical path: the plant is integrating now
        self._last_us, self._last_frame, self._last_state_wall = t_us, command, now
        self._after_step(frame, state, out, command)
        if self.zenoh is not None:
            self._publish(state, out, now)

    def _after_step(
        self, received: bytes, state: VehicleState, out: ControlOutput, sent: bytes
    ) -> None:
        tlog = self.tlog
        if tlog is not None:
            tlog.write(received)
            tlog.write(sent)
        self.recorder.append(state, self.fc.reference, out)  # type: ignore[arg-type]
        self.steps += 1
        k = self.steps
        if k % self._telemetry_every == 0 and self.gcs is not None:
            for f in wire.encode_telemetry(self.mav, self.ltp, state):
                self.gcs.send(f)
                if tlog is not None:
                    tlog.write(f)
        limit = self._step_limit
        if self.progress is not None and limit is not None and k % self._per_second == 0:
            self.progress(min(k, limit) * self.dt, limit * self.dt)
        if limit is not None and k >= limit:
            self.stop_requested = True

    def _gap(self, gap: int, state: VehicleState) -> None:
        if self.failsafe:
            self.fc.resume(state)
        if gap > 0 and gap % self._dt_us == 0:
            self.skipped += gap // self._dt_us - 1
        elif not self._rate_warned:
            self._rate_warned = True
            print(
                f"controller: warning: states are {gap / 1000:g} ms of simulated time apart, "
                f"the control period is {self._dt_us / 1000:g} ms: --rate must equal the "
                "plant's",
                file=sys.stderr,
                flush=True,
            )

    def _restart(self, state: VehicleState) -> None:
        self.restarts += 1
        print(
            f"controller: the plant's time went back to t = {state.t:.3f} s: a new flight "
            f"(the record of the previous {self.steps} steps is dropped)",
            file=sys.stderr,
            flush=True,
        )
        old, self.fc = self.fc, self._new_flight(self.fc.vehicle, self.fc.gains)
        old.close()
        self.recorder = self._new_recorder()
        self.steps = 0
        self._first_wall = time.perf_counter()

    def _enter_failsafe(self, now: float) -> None:
        self.failsafe = True
        self.failsafes += 1
        print(
            f"controller: failsafe: no state for {FAILSAFE_S * 1000:.0f} ms (last at "
            f"t = {self._last_us / 1e6:.3f} s); not commanding",
            file=sys.stderr,
            flush=True,
        )
        self._heartbeat(now, force=True)
        if self.zenoh is not None:
            self.zenoh.publish_status(
                "failsafe", reason="no state from the plant", t=self._last_us / 1e6
            )

    def _leave_failsafe(self, state: VehicleState, now: float) -> None:
        self.failsafe = False
        print(
            f"controller: states are back at t = {state.t:.3f} s after "
            f"{now - self._last_state_wall:.2f} s; commanding again",
            file=sys.stderr,
            flush=True,
        )

    def _heartbeat(self, now: float, force: bool = False) -> None:
        if not force and now < self._next_heartbeat:
            return
        self._next_heartbeat = now + HEARTBEAT_S
        m2 = wire.mavlink2
        if not self.fc.started:
            mode, status = wire.HIL_ENABLED, m2.MAV_STATE_STANDBY
        elif self.failsafe:
            mode, status = wire.HIL_ENABLED, m2.MAV_STATE_CRITICAL
        else:
            mode, status = wire.HIL_ENABLED | wire.ARMED, m2.MAV_STATE_ACTIVE
        frame = wire.encode_heartbeat(self.mav, m2.MAV_TYPE_QUADROTOR, mode, status)
        self.plant.send(frame)
        if self.gcs is not None:
            self.gcs.send(frame)
        if self.tlog is not None:
            self.tlog.write(frame)

    # --- loop -----------------------------------------------------------------------------------

    def run(self) -> int:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._request_stop)
        clock = time.perf_counter
        recv = self.plant.recv
        print(
            f"controller: plant {self.plant.url}, GCS {self.gcs.url if self.gcs else 'none'}, "
            f"{1.0 / self.dt:g} Hz, trajectory {self.cfg.trajectory}",
            file=sys.stderr,
            flush=True,
        )
        try:
            if self.zenoh_session is not None:
                self.zenoh = ControllerLink(
                    self.zenoh_session,
                    schemas.keys(self.cfg.vehicle_name),
                    self.cfg.volume,
                    self._on_command,
                )
            while not self.stop_requested:
                data = recv()
                now = clock()
                if data is not None:
                    self._handle(data, now)
                elif (
                    self.fc.started
                    and not self.failsafe
                    and now - self._last_state_wall > FAILSAFE_S
                ):
                    self._enter_failsafe(now)
                self._heartbeat(now)
        finally:
            self.fc.close()  # answers the commands not taken, while zenoh can still carry them
            if self.zenoh is not None:
                self.zenoh.close()
            for link in (self.plant, self.gcs):
                if link is not None:
                    link.close()
            if self.tlog is not None:
                self.tlog.close()
        return 0

    def _request_stop(self, signum, frame) -> None:
        self.stop_requested = True

    def metrics(self) -> dict | None:
        """SPEC §3 metrics of the flight so far (None before two steps)."""
        if len(self.recorder) < 2:
            return None
        m = flight_metrics(self.recorder.arrays(), self.dt)
        wall = self._last_state_wall - (self._first_wall or self._last_state_wall)
        span = self.steps * self.dt
        m["wall_time_s"] = wall
        m["realtime_factor"] = span / wall if wall > 0 else None
        return m

    def summary(self) -> str:
        """The final line: `controller: summary key=value ...` (tests parse it)."""
        fields = {
            "steps": self.steps,
            "sim_s": f"{self.steps * self.dt:.3f}",
            "states": self.states,
            "repeats": self.repeats,
            "skipped": self.skipped,
            "invalid": self.invalid,
            "stale": self.stale,
            "failsafes": self.failsafes,
            "restarts": self.restarts,
            **self.decoder.counters(),
            "ignored": self.ignored,
        }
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
        return "controller: summary " + " ".join(f"{k}={v}" for k, v in fields.items())
