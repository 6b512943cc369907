"""`quadctl plant`: the vehicle model of SPEC §1 behind a MAVLink link (SPEC §4).

The plant listens (default udp 127.0.0.1:4560 + instance), learns its controller from the
first HEARTBEAT or HIL_ACTUATOR_CONTROLS it receives, streams HIL_STATE (or
HIL_STATE_QUATERNION) to it and applies the motor commands it answers with.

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
  on the socket in chunks of at most `SLEEP_CHUNK_S` and busy-waiting the last `spin`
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

import math
import signal
import sys
import time
from dataclasses import dataclass

from bridge import mavlink as wire
from bridge.frames import DEFAULT_HOME, Home, LocalTangentPlane
from bridge.link import Link
from plant.disturbances import for_scenario
from plant.dynamics import Quadrotor
from quadctl.params import VehicleParams
from quadctl.record import TruthRecorder
from quadctl.state import rotation

PLANT_PORT = 4560
COMPONENT = wire.mavlink2.MAV_COMP_ID_USER1  # the simulator, beside the autopilot (1)
RECV_TIMEOUT_S = 0.02  # bounds the reaction to a stop signal
RESEND_S = 0.05  # lockstep: the longest wait before repeating an unanswered state
RESEND_FLOOR_S = 0.0005  # lockstep: the shortest
RESEND_INITIAL_S = 0.01  # lockstep: the wait until round trips have been measured
RESEND_RTT_FACTOR = 4.0  # lockstep: wait this many p90 round trips
_RTT_SAMPLES = 64  # lockstep: round trips the resend timeout looks at
TRUTH_OPEN_ENDED_S = 600.0  # an open-ended run keeps the last 5 to 10 minutes of truth
STALE_S = wire.COMMAND_TIMEOUT_S  # real time: an older command means motors off (sim. s)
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
    out: str | None = None  # write the true state of every step here (plant.npz) on exit
    accelerometer: bool = True  # False: xacc/yacc/zacc stay 0, as from a plant without one


def specific_force(plant: Quadrotor) -> tuple[float, float, float]:
    """What an accelerometer reads, body FLU (m/s²): f = Rᵀ(η)(v̇ + g z₃) at the plant's
    state. With v̇ of (1d) that is (u_th/m) z₃ + Rᵀ(η)(Δf_o + ground − d_p v/m): only the
    thrust, the drag, the disturbance and what the ground supports, not the whole
    derivative (standing on the ground, the accelerometer reads +g up)."""
    x = plant.x
    veh = plant.vehicle
    m = veh.mass
    dx, dy, dz = veh.translational_drag
    do, ground = plant.disturbance_outer, plant.ground.support
    ax = do[0] + ground[0] - dx * x[9] / m
    ay = do[1] + ground[1] - dy * x[10] / m
    az = do[2] + ground[2] - dz * x[11] / m
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation((x[0], x[1], x[2]))
    return (  # Rᵀ a: the columns of R are the body axes in the world frame
        r00 * ax + r10 * ay + r20 * az,
        r01 * ax + r11 * ay + r21 * az,
        r02 * ax + r12 * ay + r22 * az + plant.wrench(plant.omega)[0] / m,
    )


def _percentile(values: list[float], q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


class PlantDaemon:
    """The plant's event loop. `run()` returns the process exit status."""

    def __init__(self, vehicle: VehicleParams, settings: PlantSettings, link: Link):
        self.vehicle, self.cfg, self.link = vehicle, settings, link
        self.dt = 1.0 / settings.rate
        self.plant = Quadrotor(vehicle, self.dt, settings.substeps)
        self.disturbance = for_scenario(settings.scenario, self.dt, settings.seed)
        self.ltp = LocalTangentPlane(settings.home)
        self.mav = wire.new_mavlink(settings.system, COMPONENT)
        self.decoder = wire.Decoder(wire.new_mavlink(settings.system, COMPONENT), link.datagram)
        self._encode = (
            wire.encode_hil_state_quaternion
            if settings.state_message == "quaternion"
            else wire.encode_hil_state
        )
        self.omega_max = vehicle.motors.omega_max
        self.stop_requested = False
        self.steps = 0
        self.commands = 0
        self.unmatched = 0  # lockstep: commands that answer no state being waited on
        self.resent = 0
        self.old_commands = 0  # real time: stamped earlier than the command in force
        self.arrivals = [0, 0, 0]  # real time: commands taken early, on time, late
        self.timesyncs = 0
        self.motors_off = 0  # real time: steps run with motors off (no or stale command)
        self.ignored = 0  # valid messages the plant has no use for
        self.latency: list[float] = []  # lockstep: state sent -> its command received, s
        self.lateness: list[float] = []  # real time: tick start - deadline, s
        self.missed = 0
        self.reanchored = 0
        self._peer_known = False
        self._omega = (0.0, 0.0, 0.0, 0.0)
        self._command_t = -math.inf  # simulated time the latest command arrived
        self._command_us = -1  # real time: the stamp of the command in force
        self._rtts: list[float] = []  # lockstep: recent round trips without a resend
        self._resend_after = RESEND_INITIAL_S
        self._awaited = -1  # time_usec of the state waiting for its command
        self._answered = False
        self._frame: bytes | None = None
        self._sent_at = 0.0
        self._next_heartbeat = 0.0
        self._flag_warned = False
        self._started = time.perf_counter()
        self.truth: TruthRecorder | None = None
        if settings.out is not None:
            open_ended = settings.duration is None
            self.truth = TruthRecorder(
                round(TRUTH_OPEN_ENDED_S * settings.rate) if open_ended else None
            )

    # --- messages -------------------------------------------------------------------------

    def _handle(self, data: bytes) -> None:
        for kind, m, _ in self.decoder.feed(data):
            if kind is wire.HIL_ACTUATOR_CONTROLS:
                self._on_command(m)
            elif kind is wire.TIMESYNC:
                self._on_timesync(m)
            elif kind is wire.HEARTBEAT:
                if m.type != wire.mavlink2.MAV_TYPE_GCS and (
                    not self._peer_known or self.link.last_address != self.link.peer
                ):
                    self._set_peer()  # a (re)started controller: it gets the current state
                    if self._frame is not None and not self._answered:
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
            now += (time.perf_counter() - self._sent_at) * self.cfg.speed_factor
        self.timesyncs += 1
        self.link.send(wire.encode_timesync(self.mav, max(1, round(now * 1e9)), m.ts1))

    def _set_peer(self) -> None:
        address = self.link.last_address
        if address is not None and address != self.link.peer:
            self.link.reply_to(address)
            print(f"plant: controller at {address[0]}:{address[1]}", file=sys.stderr, flush=True)
        self._peer_known = True

    def _on_command(self, v: tuple) -> None:
        """HIL_ACTUATOR_CONTROLS wire values: time_usec, flags, controls[16], mode."""
        self.commands += 1
        if self.link.last_address != self.link.peer:
            self._set_peer()
        lockstep_flag = bool(v[1] & wire.LOCKSTEP)
        if lockstep_flag == self.cfg.realtime and not self._flag_warned:
            self._flag_warned = True
            mode = "real time" if self.cfg.realtime else "lockstep"
            print(
                f"plant: warning: the controller's lockstep flag is "
                f"{'set' if lockstep_flag else 'clear'} but the plant runs in {mode}",
                file=sys.stderr,
                flush=True,
            )
        if self.cfg.realtime:
            if v[0] <= self._command_us:
                self.old_commands += 1
                return
            self._command_us = v[0]
            # it acts over the period that starts at the last state sent: the one it was
            # stamped for, or an earlier or a later one
            now_us = wire.sim_time_usec(self.plant.t)
            self.arrivals[0 if v[0] > now_us else 1 if v[0] == now_us else 2] += 1
        elif v[0] == self._awaited and not self._answered:
            self._answered = True
            self.latency.append(time.perf_counter() - self._sent_at)
        else:
            self.unmatched += 1
            return
        self._omega = wire.actuator_command(v, self.omega_max)[0]
        self._command_t = self.plant.t

    def _poll(self) -> bool:
        """Receive and handle one datagram; False on timeout."""
        data = self.link.recv()
        if data is None:
            return False
        self._handle(data)
        return True

    def _send_state(self) -> None:
        plant = self.plant
        state = plant.state()
        if self.truth is not None:
            self.truth.append(state)
        force = specific_force(plant) if self.cfg.accelerometer else (0.0, 0.0, 0.0)
        self._frame = self._encode(self.mav, self.ltp, state, force)
        self._awaited = wire.sim_time_usec(state.t)
        self._answered = False
        self._sent_at = time.perf_counter()
        self.link.send(self._frame)

    def _heartbeat(self, now: float) -> None:
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + HEARTBEAT_S
            self.link.send(
                wire.encode_heartbeat(
                    self.mav,
                    wire.mavlink2.MAV_TYPE_GENERIC,
                    wire.HIL_ENABLED,
                    wire.mavlink2.MAV_STATE_ACTIVE,
                )
            )
            self._say_signing_notices()

    def _say_signing_notices(self) -> None:
        for notice in self.link.signing_notices():
            print(f"plant: {notice}", file=sys.stderr, flush=True)

    def _wait_for_controller(self) -> bool:
        """Block until a controller has contacted the plant; False if stopped first."""
        notice = time.perf_counter() + NOTICE_S
        while not self._peer_known:
            if self.stop_requested:
                return False
            self._poll()
            if time.perf_counter() >= notice:
                notice += NOTICE_S
                print(
                    f"plant: waiting for a controller on {self.link.url}",
                    file=sys.stderr,
                    flush=True,
                )
                self._say_signing_notices()
        return True

    # --- loops -------------------------------------------------------------------------------

    def _step(self) -> None:
        self.plant.step(self._omega, *self.disturbance.sample())
        self.steps += 1

    def _done(self) -> bool:
        limit = self._step_limit
        return self.stop_requested or (limit is not None and self.steps >= limit)

    def _resend_timeout(self) -> float:
        """RESEND_RTT_FACTOR × p90 of the recent round trips, within the floor and cap."""
        rtts = self._rtts
        if len(rtts) >= _RTT_SAMPLES:
            p90 = sorted(rtts)[int(0.9 * len(rtts))]
            self._resend_after = max(RESEND_FLOOR_S, min(RESEND_S, RESEND_RTT_FACTOR * p90))
            rtts.clear()
        return self._resend_after

    def _run_lockstep(self) -> None:
        link = self.link
        while not self._done():
            self._send_state()
            wait = self._resend_timeout()
            resend = self._sent_at + wait
            notice = self._sent_at + NOTICE_S
            resent = False
            while not self._answered:
                if self.stop_requested:
                    return
                link.timeout = max(0.0, min(RECV_TIMEOUT_S, resend - time.perf_counter()))
                if self._poll():
                    continue
                now = time.perf_counter()
                self._heartbeat(now)
                if now >= resend:
                    wait = min(RESEND_S, 2.0 * wait)
                    resend = now + wait
                    self.resent += 1
                    resent = True
                    link.send(self._frame)
                if now >= notice:
                    notice = now + NOTICE_S
                    print(
                        f"plant: waiting for the controller to answer the state at "
                        f"t = {self.plant.t:.3f} s",
                        file=sys.stderr,
                        flush=True,
                    )
            # A resent state has no round trip to learn from (a datagram was lost). Leaving
            # it out truncates the samples at the timeout, 4 × p90: far in the tail, so the
            # p90 barely moves (counting it as the timeout instead ratchets the timeout up
            # by 4× whenever a tenth of the exchanges lose a datagram).
            if not resent:
                self._rtts.append(self.latency[-1])
            self._step()
            self._heartbeat(time.perf_counter())
        link.timeout = RECV_TIMEOUT_S

    def _run_realtime(self) -> None:
        period = self.dt / self.cfg.speed_factor
        clock = time.perf_counter
        deadline = clock()
        link = self.link
        half = 0.5 * period
        spin = self.cfg.spin
        first = True
        while not self._done():
            # sleep on the socket (handling commands) until `spin` before the deadline,
            while True:
                remaining = deadline - clock() - spin
                if remaining <= 0.0:
                    break
                link.timeout = min(remaining, SLEEP_CHUNK_S)
                if self._poll():
                    continue
                if self.stop_requested:
                    return
            # then busy-wait, still handling commands
            link.timeout = 0.0
            while clock() < deadline:
                self._poll()
            if self.stop_requested:
                return
            late = clock() - deadline
            if late > REANCHOR_PERIODS * period:
                self.reanchored += 1
                deadline = clock()
                late = 0.0
            self.lateness.append(late)
            if late > half:
                self.missed += 1
            # The clock starts with the controller's first command: until then the plant
            # holds its initial state and keeps offering it.
            if not first and self._command_t > -math.inf:
                if self.plant.t - self._command_t > STALE_S:
                    self._omega = (0.0, 0.0, 0.0, 0.0)
                    self.motors_off += 1
                self._step()
            first = False
            self._send_state()
            self._heartbeat(clock())
            deadline += period
        link.timeout = RECV_TIMEOUT_S

    def run(self) -> int:
        cfg = self.cfg
        self._step_limit = None if cfg.duration is None else round(cfg.duration * cfg.rate)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._request_stop)
        mode = f"real time x{cfg.speed_factor:g}" if cfg.realtime else "lockstep"
        message = wire.STATE_MESSAGES[cfg.state_message]
        print(
            f"plant: listening on {self.link.url}, {mode}, {cfg.rate:g} Hz, "
            f"scenario {cfg.scenario}, sending {message}",
            file=sys.stderr,
            flush=True,
        )
        try:
            if self._wait_for_controller():
                self._started = time.perf_counter()
                if cfg.realtime:
                    self._run_realtime()
                else:
                    self._run_lockstep()
        finally:
            self.link.close()
            print(self.summary(), file=sys.stderr, flush=True)
            if self.truth is not None and len(self.truth):
                path = self.truth.save(cfg.out)
                print(f"plant: true states written to {path}", file=sys.stderr, flush=True)
        return 0

    def _request_stop(self, signum, frame) -> None:
        self.stop_requested = True

    def summary(self) -> str:
        """The final line: `plant: summary key=value ...` (tests and benchmarks parse it)."""
        wall = time.perf_counter() - self._started
        fields = {
            "steps": self.steps,
            "sim_s": f"{self.plant.t:.3f}",
            "wall_s": f"{wall:.3f}",
            "commands": self.commands,
            "unmatched": self.unmatched,
            "resent": self.resent,
            "resend_ms": f"{self._resend_after * 1e3:.2f}",
            "timesyncs": self.timesyncs,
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
            fields["missed"] = self.missed
            fields["reanchored"] = self.reanchored
            jitter = [abs(b - a) for a, b in zip(self.lateness, self.lateness[1:], strict=False)]
            for q in (0.5, 0.99):
                value = _percentile(jitter, q)
                if value is not None:
                    fields[f"jitter_p{round(q * 100)}_us"] = f"{value * 1e6:.1f}"
        return "plant: summary " + " ".join(f"{k}={v}" for k, v in fields.items())
