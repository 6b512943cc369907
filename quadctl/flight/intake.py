"""The plant link's intake: datagrams in, one verdict per message out (SPEC §4, §7).

`PlantIntake` decodes what the plant sent and judges each message; the controller's loop
(`quadctl.flight.daemon`) acts on the verdicts. Nothing here touches a socket but the
backlog's reads: the judging is tested on frames alone.

- A state message is checked (finite values, a convertible attitude: else INVALID),
  converted, and classified by its stamp (`LinkHealth.on_state`): NEW, a repeat of the
  state the last command answered (REPEAT_OF_ANSWERED: the plant did not get the answer),
  or another duplicate or a reordered state (STALE). A plant restarted — two states in a
  row `RESTART_JUMP_US` before the newest, or one earlier stamp `RESTART_REPEATS` times in
  a row — gives RESTARTED: a new flight begins with that state. A new state after the
  flight's end is PAST_END (not flown).
- A new state also feeds the plant's clock (real time, after the flight's first state),
  the spacing check (one warning if the stamps are not a whole number of control periods
  apart) and the speed check (`SpeedMeter`: one warning, and the plant's speed adopted, if
  it does not run at the --speed-factor given).
- A TIMESYNC answer to one of our requests (matched by its echo) feeds the clock and the
  speed check (TIMESYNC); anything else is counted and IGNORED.
"""

from __future__ import annotations

import collections
import enum
from collections.abc import Callable, Iterator
from typing import NamedTuple, Protocol

import numpy as np

from bridge import mavlink as wire
from bridge.frames import LocalTangentPlane
from bridge.link import Link
from bridge.wire_kernels import READ_SIZE, read_hil_state, read_values
from quadctl.flight.link_clock import LinkClock, LinkHealth, SpeedMeter
from quadctl.state import Vec3, VehicleState

RESTART_JUMP_US = 500_000  # two states this much older than the newest: the plant restarted
RESTART_REPEATS = 3  # or one older stamp this many times in a row
DRAIN_READS = 256  # datagrams of the plant link read before the next command, at most
_OUTSTANDING_SYNCS = 64  # TIMESYNC requests whose answers are still taken
_CONVERTERS = {
    wire.HIL_STATE: wire.state_from_hil_state,
    wire.HIL_STATE_QUATERNION: wire.state_from_hil_state_quaternion,
}


class Kind(enum.Enum):
    """What a message of the plant is to the controller."""

    NEW = "new"  # a state later than any before: fly it
    RESTARTED = "restarted"  # the plant restarted: a new flight begins with this state
    REPEAT_OF_ANSWERED = "repeat of answered"  # the plant did not get our answer: again
    STALE = "stale"  # a reordered state, or a duplicate of one not answered: passed over
    PAST_END = "past end"  # a new state after the flight's end: not flown
    INVALID = "invalid"  # a state with non-finite or impossible values (counted)
    TIMESYNC = "timesync"  # an answer to one of our TIMESYNC requests: fed the clock
    IGNORED = "ignored"  # anything else (counted)


class Verdict(NamedTuple):
    """A message judged; `state` is None for INVALID, TIMESYNC and IGNORED (no state)."""

    kind: Kind
    state: VehicleState | None = None
    t_us: int = -1  # the state's stamp, time_usec
    specific_force: Vec3 | None = None  # body FLU, m/s² (NEW and RESTARTED)
    frame: bytes = b""  # the message's bytes (NEW and RESTARTED)


_INVALID = Verdict(Kind.INVALID)
_TIMESYNC = Verdict(Kind.TIMESYNC)
_IGNORED = Verdict(Kind.IGNORED)


class FlightStatus(Protocol):
    """What the intake reads of the flight it feeds, at each message."""

    @property
    def started(self) -> bool:
        """A state has been flown (the flight computer started)."""
        ...

    @property
    def finished(self) -> bool:
        """The flight has flown its duration: new states are no longer flown."""
        ...

    @property
    def last_state_wall(self) -> float:
        """Wall time of the last state flown or answered again."""
        ...


class PlantIntake:
    """Judges the plant's messages (`feed`), feeding the link's health and clock it is
    given; keeps the rest judging needs: the stamp answered last, the TIMESYNC requests
    awaiting answers, the speed check and the counters."""

    def __init__(
        self,
        decoder: wire.Decoder,
        ltp: LocalTangentPlane,
        clock: LinkClock,
        health: LinkHealth,
        flight: FlightStatus,
        say: Callable[[str], None],
        realtime: bool = False,
    ):
        self.decoder, self.ltp, self.clock, self.health = decoder, ltp, clock, health
        self.flight, self.say, self.realtime = flight, say, realtime
        self.speed_factor = clock.speed  # the --speed-factor given
        self.invalid = 0  # states with non-finite or impossible values
        self.ignored = 0  # messages neither a state nor an answer to our TIMESYNC
        self.restarts = 0
        self.answered_us = -1  # the stamp of the state the last command answered
        self._dt_us = wire.sim_time_usec(clock.period)
        self._spacing_warned = False
        self._old: tuple[int, int] = (-1, 0)  # (stamp, count) of old states in a row
        self._syncs: collections.deque[int] = collections.deque(maxlen=_OUTSTANDING_SYNCS)
        self._speed: SpeedMeter | None = SpeedMeter()  # None once the speed is checked
        self._ltp_packed = ltp.packed
        self._read = np.empty(READ_SIZE)  # read_hil_state's output

    def expect_timesync(self, stamp: int) -> None:
        """A TIMESYNC request stamped `stamp` (ns) went out: its answer will be taken."""
        self._syncs.append(stamp)

    def feed(self, data: bytes, now: float) -> Iterator[Verdict]:
        """The verdict on each message of a datagram that arrived at `now`, each judged
        when it is asked for (after the verdicts before it are acted on). A datagram that
        is one valid HIL_STATE frame is read by the compiled kernel (`read_hil_state`, the
        same values as the decoder and `state_from_hil_state`); any other goes through the
        decoder, which counts what it refuses."""
        if self.decoder.datagram and read_hil_state(data, self._ltp_packed, self._read):
            t_us, state, force = read_values(self._read.tolist())
            yield self._classify(t_us, state, force, data, now)
            return
        for kind, value, frame in self.decoder.feed(data):
            convert = _CONVERTERS.get(kind)
            if convert is not None:
                yield self._judge_state(value, convert, frame, now)
            elif kind is wire.TIMESYNC:
                yield self._on_timesync(value, now)
            else:
                self.ignored += 1  # heartbeats of the plant among them
                yield _IGNORED

    def backlog(self, link: Link) -> Iterator[bytes]:
        """Everything else the plant link holds, at most `DRAIN_READS` datagrams, read
        before the next command: after a stall (the machine busy, the process descheduled)
        the backlog is read at once, so the command is computed from the newest state, not
        one per queued state from ever older ones (which would predict ever further ahead,
        each command costlier than the period, and never catch up)."""
        link.timeout = 0.0
        for _ in range(DRAIN_READS):
            if not link.ready():  # most often: one look, no failed read
                return
            data = link.recv()
            if data is None:
                return
            yield data

    def _on_timesync(self, m, now: float) -> Verdict:
        """An answer to one of our requests (matched by its echo) feeds the clock."""
        if m.tc1 == 0 or m.ts1 not in self._syncs:
            self.ignored += 1
            return _IGNORED
        self._syncs.remove(m.ts1)
        self.clock.on_timesync(m.ts1 * 1e-9, m.tc1 * 1e-9, now)
        if self._speed is not None:
            speed = self._speed.add_sync(m.ts1 * 1e-9, m.tc1 * 1e-9, now)
            newest = self.health.newest_us
            if newest is not None:  # restarted the estimates from the newest state
                self._adopt_speed(speed, newest * 1e-6, self.flight.last_state_wall)
        return _TIMESYNC

    def _judge_state(self, v: tuple, convert, frame: bytes, now: float) -> Verdict:
        if not wire.state_values_finite(v):
            self.invalid += 1
            return _INVALID
        try:
            state: VehicleState = convert(v, self.ltp)
        except (ValueError, ZeroDivisionError, OverflowError):  # e.g. a zero quaternion
            self.invalid += 1
            return _INVALID
        return self._classify(v[0], state, wire.specific_force_from(v), frame, now)

    def _classify(
        self, t_us: int, state: VehicleState, force: Vec3, frame: bytes, now: float
    ) -> Verdict:
        """A valid state stamped t_us, by its stamp: NEW, RESTARTED, a repeat, STALE or
        PAST_END; a new one feeds the spacing check and the clock."""
        newest = self.health.newest_us
        if (self._old[1] or (newest is not None and t_us < newest)) and self._restarted(t_us):
            self._begin_again()
            self.health.on_state(t_us, now)  # new: the first of a new stamp sequence
            return Verdict(Kind.RESTARTED, state, t_us, force, frame)
        kind = self.health.on_state(t_us, now)
        if kind != "new":
            if kind == "duplicate" and t_us == self.answered_us:
                return Verdict(Kind.REPEAT_OF_ANSWERED, state, t_us)
            return Verdict(Kind.STALE, state, t_us)
        if self.flight.finished:
            return Verdict(Kind.PAST_END, state, t_us)
        if newest is not None and (t_us - newest) % self._dt_us:
            self._warn_spacing(t_us - newest)
        if self.realtime and self.flight.started:
            self._arrived(state.t, now)
        return Verdict(Kind.NEW, state, t_us, force, frame)

    def _restarted(self, t_us: int) -> bool:
        """A restarted plant: two states in a row from far before the newest (one alone may
        be a datagram held up on the link), or one earlier stamp again and again."""
        newest = self.health.newest_us
        if not self.flight.started or newest is None or t_us >= newest:
            self._old = (-1, 0)
            return False
        stamp, count = self._old
        far = t_us < newest - RESTART_JUMP_US
        count = count + 1 if far or t_us == stamp else 1
        self._old = (t_us, count)
        return (far and count >= 2) or count >= RESTART_REPEATS

    def _begin_again(self) -> None:
        """The plant restarted: its clock, its stamps and its speed are learnt anew."""
        self.restarts += 1
        self.clock.reset()
        self.health.restart()
        self.answered_us = -1
        self._old = (-1, 0)
        self._syncs.clear()
        self._speed = SpeedMeter()

    def _arrived(self, t: float, now: float) -> None:
        """Real time, after the flight's first state: a new state stamped t, read at `now`,
        feeds the clock, the ages on arrival and the speed check."""
        clock = self.clock
        clock.on_state(t, now)
        if clock.ready:
            self.health.add_age(max(0.0, clock.age(t, now)))
        if self._speed is not None:
            self._adopt_speed(self._speed.add(t, now), t, now)

    def _adopt_speed(self, speed: float | None, t: float, now: float) -> None:
        """Once, half a second into a real-time flight (`SpeedMeter`): does the plant run
        at the --speed-factor given? If not, say so and fly at its speed (the clock's
        estimates start again from the state stamped t, read at `now`)."""
        if speed is None:
            return
        self._speed = None
        expected = self.speed_factor
        if abs(speed - expected) > 0.05 * expected:
            adopted = float(f"{speed:.3g}")
            self.say(
                f"warning: the plant runs at {adopted:g} simulated seconds per second, not "
                f"--speed-factor {expected:g}; flying at its speed from now on (give both "
                "the same --speed-factor: until now every prediction was off)"
            )
            self.clock.adopt_speed(adopted, t, now)

    def _warn_spacing(self, gap: int) -> None:
        if not self._spacing_warned:
            self._spacing_warned = True
            self.say(
                f"warning: states are {gap / 1000:g} ms of simulated time apart, the control "
                f"period is {self._dt_us / 1000:g} ms: --rate must equal the plant's"
            )
