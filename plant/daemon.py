"""`quadctl plant`: the vehicle model of SPEC §1 behind a MAVLink link (SPEC §4), for one
vehicle or a fleet on one clock (SPEC §7, `--vehicles N`).

The plant listens (default udp 127.0.0.1:4560 + instance), learns its controller from the
first HEARTBEAT or HIL_ACTUATOR_CONTROLS it receives, streams HIL_STATE (or
HIL_STATE_QUATERNION) to it and applies the motor commands it answers with. A fleet is a
`SimulatedVehicle` per vehicle (its model, seeded disturbances, truth and link: port + i,
system id + i, seed + i) stepped together by `PlantDaemon`, the world: in lockstep once
every vehicle has been answered, in real time at one deadline for all.

- Lockstep (default): send state k, wait for the command whose time_usec echoes it, step one
  control period. A state left unanswered is sent again (a lost datagram must not stall the
  run; the controller answers a repeat with the command it already sent) after a timeout
  that follows the link: `RESEND_RTT_FACTOR` times the p90 of the last round trips, never
  below `RESEND_FLOOR_S` nor above `RESEND_S`, doubled for each further resend of the same
  state. A loss then costs about a millisecond, not 50. A resend that comes too early
  costs nothing but a duplicate (the controller answers it with the command it already
  computed), so the timeout follows the typical round trip, not its tail: on this VM the
  p99 is several times the p90 (scheduler wake-ups), and 3 × p99 made a loss cost 6 ms.
- Real time: step on the wall clock at absolute deadlines (`rate` × speed factor), sleeping
  in chunks of at most `SLEEP_CHUNK_S` (one vehicle on its socket, a fleet on the clock,
  reading its links as it wakes: `_rest`) and busy-waiting the last `spin`
  seconds (default `SPIN_S` = 2 ms, the whole period at 500 Hz: a VM can wake a sleeping
  process milliseconds late, so the plant spends a core on its timing, as a SITL
  simulator does; `--spin-ms 0.3` saves the core at 0.46 % missed deadlines). Each tick
  steps with the latest command, then sends the new state; a tick more than half a period
  late counts as a missed deadline. The simulated clock starts with the first command (the
  plant holds its initial state until a controller answers). A command stamped earlier
  than the one in force (reordered on the way) is ignored and counted (`old_commands`).
  A command that arrived more than `STALE_S` of simulated time ago is replaced by motors
  off, as PX4's Gazebo plugin does.
- TIMESYNC requests are answered with the plant's simulated clock (ns): in real time the
  time of the last state sent plus the time since, so a controller can tell how old
  every state is and when its commands will act (SPEC §7).

Garbage datagrams and bad-CRC frames are counted and ignored. SIGINT/SIGTERM stop the loop
within one receive timeout and print a final one-line summary on stderr.
"""

from __future__ import annotations

import collections
import math
import select
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridge import mavlink as wire
from bridge.frames import DEFAULT_HOME, Home, LocalTangentPlane
from bridge.link import Link
from bridge.wire_kernels import (
    COMMAND_SIZE,
    StateEncoder,
    command_values,
    read_actuator_controls,
)
from quadctl.model.disturbances import for_scenario
from quadctl.model.dynamics import Quadrotor
from quadctl.params import COMMAND_TIMEOUT_S, VehicleParams
from quadctl.processes import QuietHeap, settle_heap
from quadctl.record import TruthRecorder
from quadctl.state import ZERO3, Vec3

PLANT_PORT = 4560
COMPONENT = wire.mavlink2.MAV_COMP_ID_USER1  # the simulator, beside the autopilot (1)
RECV_TIMEOUT_S = 0.02  # bounds the reaction to a stop signal
RESEND_S = 0.05  # lockstep: the longest wait before repeating an unanswered state
RESEND_FLOOR_S = 0.0005  # lockstep: the shortest
RESEND_INITIAL_S = 0.01  # lockstep: the wait until round trips have been measured
RESEND_RTT_FACTOR = 4.0  # lockstep: wait this many p90 round trips
_RTT_SAMPLES = 64  # lockstep: round trips the resend timeout looks at
LATENCY_KEPT = 1 << 17  # lockstep latency percentiles are of the most recent 131,072 states
JITTER_BIN_S = 1e-7  # the jitter's percentiles are counted in 0.1 µs bins,
JITTER_BINS = 200_000  # up to 20 ms
STALE_S = COMMAND_TIMEOUT_S  # real time: an older command means motors off (sim. s)
SPIN_S = 0.002  # real time: busy-wait this close to a deadline instead of sleeping (default)
SLEEP_CHUNK_S = 0.0005  # real time: longest single sleep (longer ones oversleep more on a VM)
REANCHOR_PERIODS = 10  # real time: further behind than this, restart the clock
HEARTBEAT_S = 1.0
NOTICE_S = 1.0


def default_listen(instance: int) -> str:
    return f"udpin:127.0.0.1:{PLANT_PORT + instance}"


@dataclass(frozen=True)
class PlantSettings:
    listen: str
    rate: float = 500.0
    scenario: int = 1
    seed: int = 0
    duration: float | None = None  # simulated seconds, None = until signalled
    realtime: bool = False
    speed_factor: float = 1.0
    state_message: str = "euler"  # or "quaternion"
    substeps: int = 1
    home: Home = DEFAULT_HOME
    system: int = 1
    spin: float = SPIN_S  # real time: busy-wait before each deadline, s
    out: str | None = None  # stream the true state of every step here (plant.npy)
    accelerometer: bool = True  # False: xacc/yacc/zacc stay 0, as from a plant without one


def _percentile(values, q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


class Jitter:
    """The tick-to-tick jitter |lateness(k+1) − lateness(k)| of a real-time run, counted
    in `JITTER_BIN_S` bins (the last bin holds everything beyond): memory that does not grow
    with the flight, percentiles to the bin."""

    def __init__(self) -> None:
        self.counts = np.zeros(JITTER_BINS, np.int64)
        self._last: float | None = None
        self.ticks = 0

    def add(self, late: float) -> None:
        if self._last is not None:
            self.counts[min(int(abs(late - self._last) / JITTER_BIN_S), JITTER_BINS - 1)] += 1
            self.ticks += 1
        self._last = late

    def percentile(self, q: float) -> float | None:
        """The jitter (s) with a share q of the ticks below it (nearest rank, to the bin)."""
        if not self.ticks:
            return None
        rank = min(self.ticks - 1, int(q * self.ticks))
        return int(np.searchsorted(np.cumsum(self.counts), rank, side="right")) * JITTER_BIN_S


class SimulatedVehicle:
    """One vehicle of the world: its model, disturbances and truth, and its MAVLink link to
    its controller (commands in, states out). The world (`PlantDaemon`) steps it."""

    def __init__(
        self,
        vehicle: VehicleParams,
        settings: PlantSettings,
        link: Link,
        index: int = 0,
        start: Vec3 = (0.0, 0.0, 0.0),
        fleet: bool = False,
    ):
        self.cfg, self.link, self.index = settings, link, index
        self.name = f"uav{settings.system + index}"
        self.label = f"plant: {self.name}: " if fleet else "plant: "
        dt = 1.0 / settings.rate
        self.plant = Quadrotor(vehicle, dt, settings.substeps)
        if start != (0.0, 0.0, 0.0):
            x = [0.0] * len(self.plant.x)
            x[6], x[7], x[8] = start
            self.plant.reset(x)
        self.disturbance = for_scenario(settings.scenario, dt, settings.seed + index)
        self.ltp = LocalTangentPlane(settings.home)
        system = settings.system + index
        self.mav = wire.new_mavlink(system, COMPONENT)
        self.decoder = wire.Decoder(wire.new_mavlink(system, COMPONENT), link.datagram)
        self.encoder = StateEncoder(self.ltp, settings.state_message == "quaternion")
        self.omega_max = vehicle.motors.omega_max
        self._read = np.empty(COMMAND_SIZE)  # read_actuator_controls' output
        self.commands = 0
        self.unmatched = 0  # lockstep: commands that answer no state being waited on
        self.resent = 0
        self.old_commands = 0  # real time: stamped earlier than the command in force
        self.arrivals = [0, 0, 0]  # real time: commands taken early, on time, late
        self.timesyncs = 0
        self.motors_off = 0  # real time: steps run with motors off (no or stale command)
        self.ignored = 0  # valid messages the plant has no use for
        # lockstep: state sent -> its command received, s (the most recent LATENCY_KEPT)
        self.latency: collections.deque[float] = collections.deque(maxlen=LATENCY_KEPT)
        self.peer_known = False
        self._omega = (0.0, 0.0, 0.0, 0.0)
        self.command_t = -math.inf  # simulated time the latest command arrived
        self._command_us = -1  # real time: the stamp of the command in force
        self._rtts: list[float] = []  # lockstep: recent round trips without a resend
        self._resend_after = RESEND_INITIAL_S
        self._awaited = -1  # time_usec of the state waiting for its command
        self.answered = False
        self._frame: bytes | None = None
        self.sent_at = 0.0
        self.resend_at = 0.0  # lockstep: when the state waiting for its command goes again
        self._resend_wait = 0.0
        self._was_resent = False
        self._flag_warned = False
        self.truth: TruthRecorder | None = None
        if settings.out is not None:  # streamed as it flies (its own directory in a fleet)
            self.truth = TruthRecorder()
            where = Path(settings.out) / self.name if fleet else Path(settings.out)
            self.truth.stream_to(where, scenario=settings.scenario, seed=settings.seed + index,
                                 dt=dt, source="plant")  # fmt: skip

    def say(self, text: str) -> None:
        print(self.label + text, file=sys.stderr, flush=True)

    # --- messages -------------------------------------------------------------------------

    def handle(self, data: bytes) -> None:
        """A datagram of the link: one valid command frame read by the kernel
        (`read_actuator_controls`), anything else by the decoder, which counts what it
        refuses."""
        if self.decoder.datagram and read_actuator_controls(data, self.omega_max, self._read):
            t_us, lockstep_flag, omega, _ = command_values(self._read.tolist())
            self._on_command(t_us, lockstep_flag, omega)
            return
        for kind, m, _ in self.decoder.feed(data):
            if kind is wire.HIL_ACTUATOR_CONTROLS:
                omega = wire.actuator_command(m, self.omega_max)[0]
                self._on_command(m[0], bool(m[1] & wire.LOCKSTEP), omega)
            elif kind is wire.TIMESYNC:
                self._on_timesync(m)
            elif kind is wire.HEARTBEAT:
                if m.type != wire.mavlink2.MAV_TYPE_GCS and (
                    not self.peer_known or self.link.last_address != self.link.peer
                ):
                    self._set_peer()  # a (re)started controller: it gets the current state
                    if self._frame is not None and not self.answered:
                        self.link.send(self._frame)
            else:
                self.ignored += 1

    def _on_timesync(self, m) -> None:
        """Answer a request (tc1 = 0) with the simulated clock in ns (never 0: that is a
        request); answers addressed to someone else are ignored."""
        if m.tc1 != 0:
            self.ignored += 1
            return
        now = self.plant.t
        if self.cfg.realtime and self._frame is not None:
            now += (time.perf_counter() - self.sent_at) * self.cfg.speed_factor
        self.timesyncs += 1
        self.link.send(wire.encode_timesync(self.mav, max(1, round(now * 1e9)), m.ts1))

    def _set_peer(self) -> None:
        address = self.link.last_address
        if address is not None and address != self.link.peer:
            self.link.reply_to(address)
            self.say(f"controller at {address[0]}:{address[1]}")
        self.peer_known = True

    def _on_command(
        self, time_usec: int, lockstep_flag: bool, omega: tuple[float, float, float, float]
    ) -> None:
        """A HIL_ACTUATOR_CONTROLS: its stamp, its lockstep flag and the motor speeds it
        commands (rad/s; all 0 disarmed)."""
        self.commands += 1
        if self.link.last_address != self.link.peer:
            self._set_peer()
        if lockstep_flag == self.cfg.realtime and not self._flag_warned:
            self._flag_warned = True
            mode = "real time" if self.cfg.realtime else "lockstep"
            self.say(
                f"warning: the controller's lockstep flag is "
                f"{'set' if lockstep_flag else 'clear'} but the plant runs in {mode}"
            )
        if self.cfg.realtime:
            if time_usec <= self._command_us:
                self.old_commands += 1
                return
            self._command_us = time_usec
            # it acts over the period that starts at the last state sent: the one it was
            # stamped for, or an earlier or a later one
            now_us = wire.sim_time_usec(self.plant.t)
            self.arrivals[0 if time_usec > now_us else 1 if time_usec == now_us else 2] += 1
        elif time_usec == self._awaited and not self.answered:
            self.answered = True
            self.latency.append(time.perf_counter() - self.sent_at)
            if not self._was_resent:
                # A resent state has no round trip to learn from (a datagram was lost).
                # Leaving it out truncates the samples at the timeout, 4 × p90: far in the
                # tail, so the p90 barely moves (counting it as the timeout instead ratchets
                # the timeout up by 4× whenever a tenth of the exchanges lose a datagram).
                self._rtts.append(self.latency[-1])
        else:
            self.unmatched += 1
            return
        self._omega = omega
        self.command_t = self.plant.t

    def poll(self) -> bool:
        """Receive and handle one datagram within the link's timeout; False if none."""
        data = self.link.recv()
        if data is None:
            return False
        self.handle(data)
        return True

    def send_state(self) -> None:
        plant = self.plant
        force = plant.specific_force() if self.cfg.accelerometer else ZERO3
        self._frame = self.encoder.encode(self.mav, plant.t, plant.state_array, force)
        self._awaited = wire.sim_time_usec(plant.t)
        self.answered = False
        self._was_resent = False
        self.sent_at = time.perf_counter()
        self._resend_wait = self._resend_timeout()
        self.resend_at = self.sent_at + self._resend_wait
        self.link.send(self._frame)
        if self.truth is not None:  # while the controller computes
            self.truth.append(plant.state())

    def resend(self, now: float) -> None:
        """Lockstep: the state again (its command is overdue); the next wait doubles."""
        self._resend_wait = min(RESEND_S, 2.0 * self._resend_wait)
        self.resend_at = now + self._resend_wait
        self.resent += 1
        self._was_resent = True
        self.link.send(self._frame)

    def heartbeat(self) -> None:
        self.link.send(
            wire.encode_heartbeat(
                self.mav,
                wire.mavlink2.MAV_TYPE_GENERIC,
                wire.HIL_ENABLED,
                wire.mavlink2.MAV_STATE_ACTIVE,
            )
        )
        for notice in self.link.signing_notices():
            self.say(notice)

    def step(self, stale: bool = False) -> None:
        """One control period under the command in force (real time, `stale`: motors off
        when it arrived more than `STALE_S` ago)."""
        if stale and self.command_t > -math.inf and self.plant.t - self.command_t > STALE_S:
            self._omega = (0.0, 0.0, 0.0, 0.0)
            self.motors_off += 1
        self.plant.step(self._omega, *self.disturbance.sample())

    def _resend_timeout(self) -> float:
        """RESEND_RTT_FACTOR × p90 of the recent round trips, within the floor and cap."""
        rtts = self._rtts
        if len(rtts) >= _RTT_SAMPLES:
            p90 = sorted(rtts)[int(0.9 * len(rtts))]
            self._resend_after = max(RESEND_FLOOR_S, min(RESEND_S, RESEND_RTT_FACTOR * p90))
            rtts.clear()
        return self._resend_after

    def close_truth(self) -> None:
        """The true states' file complete on disk."""
        if self.truth is not None:
            path = self.truth.close()
            self.say(f"true states ({len(self.truth)} steps) written to {path}")

    def fields(self) -> dict:
        """This vehicle's summary fields."""
        fields = {
            "commands": self.commands,
            "unmatched": self.unmatched,
            "resent": self.resent,
            "resend_ms": f"{self._resend_after * 1e3:.2f}",
            "timesyncs": self.timesyncs,
            "encoded_in_python": self.encoder.fallbacks,  # states the kernel did not take
            **self.decoder.counters(),
            "ignored": self.ignored,
        }
        if self.link.verifier is not None:
            fields.update(self.link.verifier.counters())
        for q in (0.5, 0.9, 0.99):
            value = _percentile(self.latency, q)
            if value is not None:
                fields[f"latency_p{round(q * 100)}_us"] = f"{value * 1e6:.1f}"
        if self.cfg.realtime:
            early, on_time, late = self.arrivals
            fields.update(commands_early=early, commands_on_time=on_time, commands_late=late)
            fields["old_commands"] = self.old_commands
            fields["motors_off"] = self.motors_off
        return fields


def fleet_url(url: str, index: int) -> str:
    """The endpoint of vehicle `index` of a fleet whose first vehicle listens on `url`:
    the port + index (udpin:HOST:PORT, udp:..., tcpin:...)."""
    if index == 0:
        return url
    head, sep, port = url.rpartition(":")
    if not sep or not port.isdigit():
        raise ValueError(f"{url}: a fleet needs a HOST:PORT endpoint to number from")
    return f"{head}:{int(port) + index}"


def grid_starts(count: int, spacing: float) -> list[Vec3]:
    """Start positions on the ground: a square-ish grid `spacing` m apart, row by row."""
    columns = math.ceil(math.sqrt(count))
    return [(spacing * (i % columns), spacing * (i // columns), 0.0) for i in range(count)]


class PlantDaemon:
    """The world's event loop: every vehicle on one clock. `run()` returns the exit status.

    Lockstep: every vehicle sends its state, the world steps when each has been answered.
    Real time: one deadline for all; each vehicle steps with its newest command; the clock
    starts once every vehicle's controller has sent its first command."""

    def __init__(self, vehicles: list[SimulatedVehicle], settings: PlantSettings):
        self.vehicles, self.cfg = vehicles, settings
        self.fleet = len(vehicles) > 1
        self.dt = 1.0 / settings.rate
        self.stop_requested = False
        self.steps = 0
        self.jitter = Jitter()  # real time: of tick start - deadline
        self.missed = 0
        self.reanchored = 0
        self._next_heartbeat = 0.0
        self._started = time.perf_counter()
        self._by_fd = {v.link.fileno(): v for v in vehicles}
        self.heap = QuietHeap()

    @property
    def t(self) -> float:
        return self.vehicles[0].plant.t

    # --- receiving ------------------------------------------------------------------------

    def _poll(self, timeout: float) -> bool:
        """Handle what arrives within `timeout` (one vehicle: one datagram, through its
        link's own spin-then-block; a fleet: everything ready on any link); False if
        nothing came."""
        if not self.fleet:
            v = self.vehicles[0]
            v.link.timeout = timeout
            return v.poll()
        ready = select.select(list(self._by_fd), (), (), timeout)[0]
        for fd in ready:
            v = self._by_fd[fd]
            v.link.timeout = 0.0
            while v.poll():
                pass
        return bool(ready)

    def _rest(self, timeout: float) -> bool:
        """Real time between deadlines: one vehicle sleeps on its socket (`_poll`); a fleet
        sleeps on the clock, then handles what has come on any link. Its commands then
        never wake it: on a shared core each wake-up of this (SCHED_FIFO) process
        preempted the controller mid-send, once per vehicle and period."""
        if not self.fleet:
            return self._poll(timeout)
        time.sleep(timeout)
        return self._poll(0.0)

    def _heartbeat(self, now: float) -> None:
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + HEARTBEAT_S
            for v in self.vehicles:
                v.heartbeat()

    def _wait_for_controllers(self) -> bool:
        """Block until every vehicle's controller has made contact; False if stopped."""
        notice = time.perf_counter() + NOTICE_S
        while not all(v.peer_known for v in self.vehicles):
            if self.stop_requested:
                return False
            self._poll(RECV_TIMEOUT_S)
            if time.perf_counter() >= notice:
                notice += NOTICE_S
                for v in self.vehicles:
                    if not v.peer_known:
                        v.say(f"waiting for a controller on {v.link.url}")
                        for text in v.link.signing_notices():
                            v.say(text)
        return True

    # --- loops -------------------------------------------------------------------------------

    def _done(self) -> bool:
        limit = self._step_limit
        return self.stop_requested or (limit is not None and self.steps >= limit)

    def _run_lockstep(self) -> None:
        vehicles = self.vehicles
        while not self._done():
            for v in vehicles:
                v.send_state()
            notice = time.perf_counter() + NOTICE_S
            waiting = list(vehicles)
            while waiting:
                if self.stop_requested:
                    return
                resend = min(v.resend_at for v in waiting)
                timeout = max(0.0, min(RECV_TIMEOUT_S, resend - time.perf_counter()))
                if self._poll(timeout):
                    waiting = [v for v in waiting if not v.answered]
                    continue
                now = time.perf_counter()
                self._heartbeat(now)
                for v in waiting:
                    if now >= v.resend_at:
                        v.resend(now)
                if now >= notice:
                    notice = now + NOTICE_S
                    for v in waiting:
                        v.say(
                            f"waiting for the controller to answer the state at t = {self.t:.3f} s"
                        )
            for v in vehicles:
                v.step()
            self.steps += 1
            now = time.perf_counter()
            self._heartbeat(now)
            self.heap.tend(now)

    def _run_realtime(self) -> None:
        period = self.dt / self.cfg.speed_factor
        clock = time.perf_counter
        deadline = clock()
        half = 0.5 * period
        spin = self.cfg.spin
        vehicles = self.vehicles
        first = True
        while not self._done():
            # sleep (handling commands) until `spin` before the deadline,
            while True:
                remaining = deadline - clock() - spin
                if remaining <= 0.0:
                    break
                if self._rest(min(remaining, SLEEP_CHUNK_S)):
                    continue
                if self.stop_requested:
                    return
            # then busy-wait, still handling commands
            while clock() < deadline:
                self._poll(0.0)
            if self.stop_requested:
                return
            late = clock() - deadline
            if late > REANCHOR_PERIODS * period:
                self.reanchored += 1
                deadline = clock()
                late = 0.0
            self.jitter.add(late)
            if late > half:
                self.missed += 1
            # The clock starts with the controllers' first commands: until then the world
            # holds its initial states and keeps offering them.
            if not first and all(v.command_t > -math.inf for v in vehicles):
                for v in vehicles:
                    v.step(stale=True)
                self.steps += 1
            first = False
            for v in vehicles:
                v.send_state()
            now = clock()
            self._heartbeat(now)
            self.heap.tend(now)  # while the controllers compute
            deadline += period

    def run(self) -> int:
        cfg = self.cfg
        self._step_limit = None if cfg.duration is None else round(cfg.duration * cfg.rate)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._request_stop)
        settle_heap()  # before it says it listens: from then on it is ready
        mode = f"real time x{cfg.speed_factor:g}" if cfg.realtime else "lockstep"
        message = wire.STATE_MESSAGES[cfg.state_message]
        where = self.vehicles[0].link.url
        if self.fleet:
            n = len(self.vehicles)
            ports = "port" if n == 2 else f"{n - 1} ports"
            where = f"{where} and the next {ports} ({n} vehicles)"
        print(
            f"plant: listening on {where}, {mode}, {cfg.rate:g} Hz, "
            f"scenario {cfg.scenario}, sending {message}",
            file=sys.stderr,
            flush=True,
        )
        try:
            if self._wait_for_controllers():
                self.heap.begin()
                self._started = time.perf_counter()
                if cfg.realtime:
                    self._run_realtime()
                else:
                    self._run_lockstep()
        finally:
            self.heap.end()
            for v in self.vehicles:
                v.link.close()
            if self.fleet:
                for v in self.vehicles:
                    fields = " ".join(f"{k}={x}" for k, x in v.fields().items())
                    print(f"plant: {v.name} summary {fields}", file=sys.stderr, flush=True)
            print(self.summary(), file=sys.stderr, flush=True)
            for v in self.vehicles:
                v.close_truth()
        return 0

    def _request_stop(self, signum, frame) -> None:
        self.stop_requested = True

    def summary(self) -> str:
        """The final line: `plant: summary key=value ...` (tests and benchmarks parse it):
        the world's clock, and with one vehicle its link's counters too."""
        wall = time.perf_counter() - self._started
        fields: dict = {"steps": self.steps, "sim_s": f"{self.t:.3f}", "wall_s": f"{wall:.3f}"}
        if self.fleet:
            fields["vehicles"] = len(self.vehicles)
            fields["commands"] = sum(v.commands for v in self.vehicles)
            fields["resent"] = sum(v.resent for v in self.vehicles)
        else:
            fields.update(self.vehicles[0].fields())
        if self.cfg.realtime:
            fields["missed"] = self.missed
            fields["reanchored"] = self.reanchored
            for q in (0.5, 0.99):
                value = self.jitter.percentile(q)
                if value is not None:
                    fields[f"jitter_p{round(q * 100)}_us"] = f"{value * 1e6:.1f}"
        return "plant: summary " + " ".join(f"{k}={v}" for k, v in fields.items())
