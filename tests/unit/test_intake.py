"""The plant intake's verdicts (`quadctl.flight.intake`), from real MAVLink frames and no
socket: what the controller makes of each message of the plant."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from bridge import mavlink as wire
from bridge.frames import LocalTangentPlane
from quadctl.flight.intake import DRAIN_READS, Kind, PlantIntake, Verdict
from quadctl.flight.link_clock import LinkClock, LinkHealth
from quadctl.state import VehicleState

DT = 0.002
LTP = LocalTangentPlane()
PLANT = wire.new_mavlink(1, 25)  # the plant's side of the link
FORCE = (0.0, 0.0, 9.8)  # a resting vehicle's accelerometer, body FLU


@dataclass
class Flight:
    """The flight the intake feeds, as the daemon would keep it."""

    started: bool = False
    finished: bool = False
    last_state_wall: float = 0.0


def new_intake() -> tuple[PlantIntake, Flight, list[str]]:
    """A lockstep intake, its flight, and what it said."""
    flight, said = Flight(), []
    decoder = wire.Decoder(wire.new_mavlink(1, 1))
    intake = PlantIntake(decoder, LTP, LinkClock(DT), LinkHealth(DT), flight, said.append)
    return intake, flight, said


def state(k: int, attitude=(0.0, 0.0, 0.0)) -> bytes:
    """The HIL_STATE frame of a resting vehicle at step k."""
    rest = VehicleState(k * DT, (0.0, 0.0, 1.0), (0, 0, 0), attitude, (0, 0, 0))
    return wire.encode_hil_state(PLANT, LTP, rest, FORCE)


def judge(intake: PlantIntake, frame: bytes, now: float = 0.0) -> Verdict:
    [verdict] = intake.feed(frame, now)
    return verdict


def fly(intake: PlantIntake, flight: Flight, steps) -> None:
    """New states at these steps, each flown and answered, as the daemon does."""
    for k in steps:
        verdict = judge(intake, state(k), k * DT)
        assert verdict.kind is Kind.NEW, k
        flight.started = True
        intake.answered_us = verdict.t_us


def test_a_new_state_comes_with_its_force_and_frame():
    intake, _, said = new_intake()
    frame = state(3)
    verdict = judge(intake, frame)
    assert verdict.kind is Kind.NEW
    assert verdict.state.t == pytest.approx(3 * DT)
    assert verdict.state.position == pytest.approx((0.0, 0.0, 1.0), abs=1e-3)
    assert verdict.t_us == 6000
    assert verdict.specific_force == pytest.approx(FORCE, abs=0.01)
    assert verdict.frame == frame
    assert judge(intake, state(4)).kind is Kind.NEW
    assert intake.health.newest_us == 8000 and said == []


def test_a_repeat_of_the_answered_state_is_answered_again():
    intake, flight, _ = new_intake()
    fly(intake, flight, range(3))
    again = judge(intake, state(2))  # the plant did not get the answer to step 2
    assert again.kind is Kind.REPEAT_OF_ANSWERED
    assert again.t_us == 4000
    assert judge(intake, state(1)).kind is Kind.STALE  # answered before: not again
    assert intake.health.duplicates == 2


def test_an_older_reordered_state_is_passed_over():
    intake, flight, _ = new_intake()
    fly(intake, flight, [0, 1, 3])
    late = judge(intake, state(2))  # overtaken by step 3
    assert late.kind is Kind.STALE
    assert late.state.t == pytest.approx(2 * DT)
    assert (intake.health.reordered, intake.health.lost) == (1, 0)
    assert judge(intake, state(4)).kind is Kind.NEW
    assert intake.restarts == 0


def test_a_state_with_nan_or_a_zero_quaternion_is_invalid():
    intake, flight, _ = new_intake()
    fly(intake, flight, [0])
    verdict = judge(intake, state(1, attitude=(math.nan, 0.0, 0.0)))
    assert verdict == Verdict(Kind.INVALID)
    rest = VehicleState(2 * DT, (0, 0, 1), (0, 0, 0), (0, 0, 0), (0, 0, 0))
    [(_, values, _)] = wire.Decoder(wire.new_mavlink(1, 1)).feed(
        wire.encode_hil_state_quaternion(PLANT, LTP, rest, FORCE)
    )
    zero = (values[0], 0.0, 0.0, 0.0, 0.0, *values[5:])  # a quaternion of no rotation at all
    assert judge(intake, wire.HIL_STATE_QUATERNION.pack(PLANT, zero)).kind is Kind.INVALID
    assert intake.invalid == 2
    assert intake.health.received == 1  # the invalid ones are not states
    assert judge(intake, state(1)).kind is Kind.NEW


def test_a_restart_is_two_far_earlier_states_in_a_row_not_one():
    intake, flight, _ = new_intake()
    fly(intake, flight, range(300))  # 0.6 s: more than RESTART_JUMP_US
    assert judge(intake, state(5)).kind is Kind.STALE  # one held up on the link
    fly(intake, flight, [300])
    assert judge(intake, state(0)).kind is Kind.STALE
    restarted = judge(intake, state(1))
    assert restarted.kind is Kind.RESTARTED
    assert restarted.state.t == pytest.approx(DT)
    assert restarted.specific_force == pytest.approx(FORCE, abs=0.01)
    assert intake.restarts == 1
    assert (intake.health.newest_us, intake.answered_us) == (2000, -1)  # a new sequence
    flight.started = False  # the daemon's new flight
    fly(intake, flight, [2])


def test_a_restart_is_also_one_earlier_stamp_again_and_again():
    intake, flight, _ = new_intake()
    fly(intake, flight, range(10))
    assert [judge(intake, state(5)).kind for _ in range(3)] == [
        Kind.STALE,
        Kind.STALE,
        Kind.RESTARTED,
    ]
    assert intake.restarts == 1


def test_a_new_state_after_the_flights_end_is_not_flown():
    intake, flight, said = new_intake()
    fly(intake, flight, range(3))
    flight.finished = True
    assert judge(intake, state(5)).kind is Kind.PAST_END  # off the grid, and not said
    assert said == []


def test_the_spacing_of_the_stamps_is_checked_once():
    intake, flight, said = new_intake()
    fly(intake, flight, [0])
    odd = wire.encode_hil_state(
        PLANT, LTP, VehicleState(0.003, (0, 0, 1), (0, 0, 0), (0, 0, 0), (0, 0, 0)), FORCE
    )
    assert judge(intake, odd).kind is Kind.NEW
    fly(intake, flight, [2, 4])
    assert said == [
        "warning: states are 3 ms of simulated time apart, the control period is 2 ms: "
        "--rate must equal the plant's"
    ]


def test_a_timesync_answer_is_matched_by_its_echo():
    intake, _, _ = new_intake()
    sent = 1_000_000_000  # ns of the controller's clock
    intake.expect_timesync(sent)
    answer = wire.encode_timesync(PLANT, 5_000_000, sent)  # the plant's clock: 5 ms
    assert judge(intake, answer, now=1.001) == Verdict(Kind.TIMESYNC)
    assert intake.clock.synchronised
    assert intake.ignored == 0
    assert judge(intake, answer, now=1.002).kind is Kind.IGNORED  # taken already
    intake.expect_timesync(sent + 1)
    assert judge(intake, wire.encode_timesync(PLANT, 5_000_000, sent + 2)).kind is Kind.IGNORED
    assert judge(intake, wire.encode_timesync(PLANT, 0, sent + 1)).kind is Kind.IGNORED
    assert intake.ignored == 3


def test_the_backlog_is_read_to_its_end_or_drain_reads():
    class Link:
        timeout = 0.01

        def __init__(self, n: int):
            self.queued = [state(k) for k in range(n)]

        def ready(self) -> bool:
            return bool(self.queued)

        def recv(self) -> bytes | None:
            return self.queued.pop(0) if self.queued else None

    intake, _, _ = new_intake()
    short = Link(3)
    queued = list(short.queued)
    assert list(intake.backlog(short)) == queued
    assert short.timeout == 0.0  # nothing waited for
    long = Link(DRAIN_READS + 5)
    assert len(list(intake.backlog(long))) == DRAIN_READS
    assert len(long.queued) == 5
