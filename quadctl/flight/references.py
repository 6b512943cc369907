"""Commands in flight: decoded setpoints, waypoints and trajectories (SPEC §5) → the
reference the control law follows, switched without a jump.

`ReferenceManager.sample(t)` is the controller's one source of p^d, ṗ^d, p̈^d, ψ^d. New
commands are planned on a worker thread (a 1,000-point plan takes ≈ 0.5 s) from the state
the current reference will have at the switch time t_s, and take over at t_s exactly, so
p^d, ṗ^d and p̈^d stay continuous. In lockstep t_s is the next control step and the
control loop waits for the plan (the plant waits too); in real time t_s leaves a margin
for planning and a late plan is planned again from a later t_s.
"""

from __future__ import annotations

import collections
import itertools
import math
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from quadctl.commands import (
    Event,
    FlightVolume,
    SchemaError,
    SetpointCommand,
    TrajectoryCommand,
    WaypointsCommand,
)
from quadctl.flight.mission import MissionTrajectory, mission_trajectory
from quadctl.flight.modes import Goto, Hold, Land, MissionPlan, ReturnHome, Takeoff
from quadctl.params import LimitParams
from quadctl.state import Reference
from quadctl.trajectory import (
    Chain,
    Helix,
    MinimumJerkWaypoints,
    Trajectory,
    paper_helix,
    setpoint_trajectory,
    stopping_point,
    transition,
    waypoint_trajectory,
)

Done = Callable[[bool, str | None], None]
_LATE_RETRIES = 3
_LOCKSTEP_PLAN_TIMEOUT_S = 5.0  # the loop waits no longer for a plan (signals stay live)


_CHECKS_PER_SEGMENT = 16


def _check_path(
    traj: MinimumJerkWaypoints, t_start: float, volume: FlightVolume, field: str
) -> MinimumJerkWaypoints:
    """Refuse a plan whose smooth path leaves the volume between its points (the legs and
    corners keep inside the points' hull, but a lead-in from a moving start can swing out)."""
    times = (t_start, *traj.waypoint_times)
    for k, (a, b) in enumerate(itertools.pairwise(times)):
        for j in range(1, _CHECKS_PER_SEGMENT + 1):
            p = traj.sample(a + (b - a) * j / _CHECKS_PER_SEGMENT).position
            if not volume.contains(p):
                where = ", ".join(f"{c:.2f}" for c in p)
                raise SchemaError(
                    field,
                    f"the smooth path to point {k} leaves the flight "
                    f"volume near [{where}]; move it inwards",
                )
    return traj


def plan_targets(cmd, traj: Trajectory, radius: float) -> list[dict]:
    """The points a plan flies to, for the report: each one's position, when the reference
    passes it (`t`) and its acceptance radius; a mission's waypoints, a waypoints command's,
    the end of a setpoint, goto, takeoff or hover; none for the rest (a helix, a landing)."""
    if isinstance(cmd, WaypointsCommand) and isinstance(traj, MinimumJerkWaypoints):
        times = traj.waypoint_times
        points = [(w.position, t, radius) for w, t in zip(cmd.waypoints, times, strict=False)]
    elif isinstance(cmd, MissionPlan) and isinstance(traj, MissionTrajectory):
        items = [(i, it) for i, it in enumerate(cmd.items) if it.kind == "waypoint"]
        points = [(it.position, traj.item_times[i], it.acceptance or radius)
                  for i, it in items if i in traj.item_times]  # fmt: skip
    elif _ends_at_a_point(cmd) and traj.end_time is not None:
        points = [(traj.sample(traj.end_time).position, traj.end_time, radius)]
    else:
        points = []
    return [{"position": [float(c) for c in p], "t": float(t), "radius": float(r)}
            for p, t, r in points]  # fmt: skip


def _ends_at_a_point(cmd) -> bool:
    if isinstance(cmd, TrajectoryCommand):
        return cmd.type == "hover"
    return isinstance(cmd, SetpointCommand | Goto | Takeoff)


LAND_BELOW_M = 0.2  # a landing aims this far below the ground: the ground stops it
#: plans never refused by `plan_check` (the fleet's separation): getting down, stopping
UNCHECKED_KINDS = frozenset({"land", "hold", "takeoff", "rtl"})
PLAN_CHECK_S = 0.01  # more wall time a plan may take when the fleet's check runs on it


@dataclass(frozen=True)
class Flying:
    """What plans need beyond the limits: the ground, the cruise speed, the takeoff height."""

    ground_z: float = 0.0
    cruise: float | None = None  # m/s for goto, RTL and missions (None: the speed limit)
    takeoff_height: float = 2.5


def plan_flight(
    cmd, start: Reference, t_start: float, limits: LimitParams, volume: FlightVolume, f: Flying
) -> Trajectory | None:
    """The trajectory of a commander's plan (quadctl.flight.modes), or None if `cmd` is
    not one."""
    cruise = min(f.cruise or limits.max_speed, limits.max_speed)
    p = start.position
    if isinstance(cmd, Takeoff):
        target = (p[0], p[1], f.ground_z + cmd.height)
        volume.check(target, field="altitude")
        traj = setpoint_trajectory(
            start, t_start, target, start.yaw, max_speed=limits.takeoff_speed,
            max_accel=limits.max_accel,
        )  # fmt: skip
        traj.name = "takeoff"
        return traj
    if isinstance(cmd, Land):  # no volume check: landing is always allowed
        target = (p[0], p[1], f.ground_z - LAND_BELOW_M)
        traj = setpoint_trajectory(
            start, t_start, target, start.yaw, max_speed=limits.land_speed,
            max_accel=limits.max_accel,
        )  # fmt: skip
        traj.name = "land"
        return traj
    if isinstance(cmd, Hold):  # brake to rest where the reference can stop
        target = stopping_point(p, start.velocity, limits.max_accel)
        traj = setpoint_trajectory(
            start, t_start, target, start.yaw, max_speed=limits.max_speed,
            max_accel=limits.max_accel,
        )  # fmt: skip
        traj.name = "hold"
        return traj
    if isinstance(cmd, Goto):
        volume.check(cmd.position, field="position")
        yaw = start.yaw if cmd.yaw is None else cmd.yaw
        traj = setpoint_trajectory(
            start, t_start, cmd.position, yaw, max_speed=cruise, max_accel=limits.max_accel
        )
        traj.name = "goto"
        return _check_path(traj, t_start, volume, "position")
    if isinstance(cmd, ReturnHome):
        z = max(p[2], f.ground_z + cmd.height)
        home = cmd.home
        points = [((p[0], p[1], z), start.yaw), ((home[0], home[1], z), start.yaw)]
        traj = waypoint_trajectory(
            start, t_start, points, cruise, limits.max_accel,
            acceptance_radius=limits.acceptance_radius,
        )  # fmt: skip
        traj.name = "rtl"
        return traj
    if isinstance(cmd, MissionPlan):
        return mission_trajectory(
            cmd.items, cmd.start, start, t_start, cruise, limits.max_accel,
            limits.takeoff_speed, f.ground_z, cmd.from_ground, f.takeoff_height,
            limits.acceptance_radius,
        )  # fmt: skip
    return None


def plan(
    cmd,
    start: Reference,
    t_start: float,
    limits: LimitParams,
    volume: FlightVolume,
    flying: Flying | None = None,
) -> Trajectory:
    """The trajectory for one command, starting from the reference state `start` at t_start.

    Raises SchemaError (naming the field) when the command cannot be flown inside `volume`.
    """
    traj = plan_flight(cmd, start, t_start, limits, volume, flying or Flying())
    if traj is not None:
        return traj
    if isinstance(cmd, SetpointCommand):
        if cmd.velocity is not None:
            volume.check(
                stopping_point(cmd.position, cmd.velocity, limits.max_accel), field="velocity"
            )
        return setpoint_trajectory(
            start,
            t_start,
            cmd.position,
            cmd.yaw,
            cmd.velocity,
            cmd.acceleration,
            limits.max_speed,
            limits.max_accel,
        )
    if isinstance(cmd, WaypointsCommand):
        points = [(w.position, w.yaw) for w in cmd.waypoints]
        speed = min(cmd.speed, limits.max_speed)
        traj = waypoint_trajectory(
            start, t_start, points, speed, limits.max_accel,
            acceptance_radius=limits.acceptance_radius,
        )  # fmt: skip
        return _check_path(traj, t_start, volume, "waypoints")
    if isinstance(cmd, TrajectoryCommand):
        if cmd.type == "hover":
            target = cmd.position if cmd.position is not None else start.position
            traj = setpoint_trajectory(
                start,
                t_start,
                target,
                cmd.yaw,
                max_speed=limits.max_speed,
                max_accel=limits.max_accel,
            )
            traj.name = "hover"
            return _check_path(traj, t_start, volume, "position")
        if cmd.type == "helix":
            first = Helix().sample(0.0)
            volume.check(first.position, field="type")
            lead_in = transition(start, t_start, first, limits.max_speed, limits.max_accel)
            t0 = lead_in.end_time
            helix = paper_helix(t0, limits.max_speed, limits.max_accel)
            volume.check(helix.sample(helix.end_time).position, field="type")
            return Chain(lead_in, helix, t0, name="helix")
    raise SchemaError("kind", f"cannot plan a {type(cmd).__name__}")


@dataclass
class _Request:
    kind: str
    cmd: object
    done: Done
    route: str = "zenoh"
    attempt: int = 0
    received: float = field(default_factory=time.perf_counter)
    received_t: float | None = None  # the flight's time when it arrived (the last step's)


@dataclass
class _Plan:
    request: _Request
    trajectory: Trajectory
    t_switch: float
    targets: list[dict] = field(default_factory=list)  # `plan_targets`


FLOWN_KEPT = 10_000  # commands kept in `flown`, the newest


class ReferenceManager:
    """The active trajectory, commands switched in at a planned time, and flight events.

    Every `done` callback runs on a notifier thread of its own, never under the lock nor
    on the control thread: answering a query or publishing a status is network I/O.
    """

    def __init__(
        self,
        trajectory: Trajectory,
        limits: LimitParams,
        volume: FlightVolume,
        dt: float,
        lockstep: bool = True,
    ):
        self.limits, self.volume, self.dt, self.lockstep = limits, volume, dt, lockstep
        self.flying = Flying()  # the ground, the cruise speed: set by the flight computer
        #: (trajectory, t_start) → why it cannot be flown (another vehicle's plan), or None
        self.plan_check: Callable[[object, float], str | None] | None = None
        self.active = trajectory
        self.events: collections.deque[dict] = collections.deque(maxlen=1000)
        # wall seconds from a command's arrival to the first control step that flies it
        self.latencies: collections.deque[float] = collections.deque(maxlen=10_000)
        #: what was flown, in order: the start, then each command from its first step (kind,
        #: route, mode, t_received, t_start, latency_s, targets): the report's segments
        self.flown: collections.deque[dict] = collections.deque(maxlen=FLOWN_KEPT)
        self.late_plans = 0  # plans that arrived after their switch time and were redone
        self._cv = threading.Condition()
        self._queued: _Request | None = None
        self._planning: _Request | None = None
        self._planning_until: float | None = None
        self._planning_dropped = False
        self._ready: _Plan | None = None
        self._t: float | None = None
        self._rate = 1.0  # simulated seconds per wall second, measured
        self._clock: tuple[float, float] | None = None
        self._watched: Trajectory | None = None
        self._is_mission = self._is_waypoints = False  # what _watched is
        self._items: list[tuple[int, float]] = []  # a mission's (item, time reached)
        self._next_waypoint = 0
        self._finished = False
        self._closed = False
        self._switching: list[_Plan] = []  # plans switched in, not yet flying, in order
        self._answers: queue.SimpleQueue = queue.SimpleQueue()
        self._notifier = threading.Thread(target=self._notify_loop, name="answers", daemon=True)
        self._notifier.start()
        self._worker = threading.Thread(target=self._plan_loop, name="planner", daemon=True)
        self._worker.start()

    @property
    def mode(self) -> str:
        return self.active.name

    def submit(self, kind: str, cmd, done: Done, route: str = "zenoh") -> None:
        """Queue a decoded command; `done(ok, error)` is called once it is taken or refused.
        A newer command replaces one that is still waiting (latest wins). `route`: where
        it came from (zenoh, mavlink, commander), told in the `accepted` event."""
        request = _Request(kind, cmd, done, route, received_t=self._t)
        with self._cv:
            if self._closed:
                self._answer(request, False, "controller stopping")
                return
            if self._queued is not None:
                self._answer(self._queued, False, "superseded by a newer command")
            self._queued = request
            self._cv.notify_all()

    def close(self) -> None:
        """Stop planning; every command not yet taken is refused, none is left unanswered."""
        with self._cv:
            self._closed = True
            pending = [self._queued, self._planning, self._ready and self._ready.request]
            self._queued = self._planning = self._ready = None
            self._planning_until = None
            for request in pending:
                if request is not None:
                    self._answer(request, False, "controller stopping")
            self._cv.notify_all()
        self._worker.join(timeout=2.0)
        self._answers.put(None)
        self._notifier.join(timeout=2.0)

    def _answer(self, request: _Request, ok: bool, error: str | None) -> None:
        if self._notifier.is_alive():
            self._answers.put((request.done, ok, error))
        else:  # after close(): nobody left to hand it to
            request.done(ok, error)

    def _notify_loop(self) -> None:
        stopping = False
        while not stopping or not self._answers.empty():
            item = self._answers.get()
            if item is None:  # close(): deliver what is still queued, then stop
                stopping = True
                continue
            done, ok, error = item
            try:
                done(ok, error)
            except Exception as exc:  # a vanished peer must not stop the answers
                print(f"controller: could not answer a command: {exc}", file=sys.stderr)

    # --- control thread ---------------------------------------------------------------

    def sample(self, t: float) -> Reference:
        """p^d, ṗ^d, p̈^d, ψ^d at control step time t (call once per step, t increasing)."""
        if self._t is None:
            self.flown.append({"kind": self.active.name, "route": "start",
                               "mode": self.active.name, "t_start": t})  # fmt: skip
        self._note_time(t)
        if self._ready is not None or self._planning_until is not None:
            self._take_plan(t)
        active = self.active
        if isinstance(active, Chain) and t >= active.t_switch:
            active = self.active = active.second
        while self._switching and t >= self._switching[0].t_switch:  # as Chain.sample
            self._log_flown(self._switching.pop(0))  # a plan that flew, however briefly
        ref = active.sample(t)
        self._watch(active, t)
        return ref

    def _log_flown(self, ready: _Plan) -> None:
        """A command's first step: its latency, its entry in `flown`."""
        request = ready.request
        latency = time.perf_counter() - request.received
        self.latencies.append(latency)
        entry = {
            "kind": request.kind,
            "route": request.route,
            "mode": ready.trajectory.name,
            "t_start": ready.t_switch,
            "latency_s": latency,
            "targets": ready.targets,
        }
        if request.received_t is not None:
            entry["t_received"] = request.received_t
        self.flown.append(entry)

    def _note_time(self, t: float) -> None:
        if self.lockstep:  # the simulated rate only sizes the real-time planning margin
            self._set_time(t)
            return
        now = time.monotonic()
        if self._clock is None:
            self._clock = (t, now)
        elif now - self._clock[1] >= 1.0:
            t0, w0 = self._clock
            self._rate = max(0.1, (t - t0) / (now - w0))
            self._clock = (t, now)
        self._set_time(t)

    def _set_time(self, t: float) -> None:
        if self._t is None:  # the planner waits for the first time
            with self._cv:
                self._t = t
                self._cv.notify_all()
        else:
            self._t = t  # one attribute store, atomic: the planner reads it under the lock

    def _take_plan(self, t: float) -> None:
        half = 0.5 * self.dt  # step times are whole µs: compare with half a step of slack
        with self._cv:
            until = self._planning_until
            waits = self.lockstep and until is not None and t >= until - half
            if waits and not self._cv.wait_for(
                lambda: self._planning_until is None, timeout=_LOCKSTEP_PLAN_TIMEOUT_S
            ):
                self._planning_until = None  # give up on it; the planner's result is dropped
                self._planning_dropped = True
            ready, self._ready = self._ready, None
            self._cv.notify_all()
        if ready is None:
            return
        request = ready.request
        if t <= ready.t_switch + half:
            self.active = Chain(self.active, ready.trajectory, ready.t_switch)
            # a plan switching in no later than one waiting replaces it: that one never flies
            self._switching = [p for p in self._switching if p.t_switch < ready.t_switch]
            self._switching.append(ready)
            self.events.append(
                {
                    "event": Event.ACCEPTED,
                    "kind": request.kind,
                    "route": request.route,
                    "mode": ready.trajectory.name,
                    "t": ready.t_switch,
                }
            )
            self._answer(request, True, None)
            return
        self.late_plans += 1
        with self._cv:
            if request.attempt + 1 >= _LATE_RETRIES:
                self._answer(request, False, "planning could not keep up; try fewer points")
            elif self._queued is not None:
                self._answer(request, False, "superseded by a newer command")
            else:
                request.attempt += 1
                self._queued = request
                self._cv.notify_all()

    def _watch(self, active: Trajectory, t: float) -> None:
        if active is not self._watched:  # classified once: isinstance of a Protocol is slow
            self._watched, self._next_waypoint, self._finished = active, 0, False
            self._is_mission = isinstance(active, MissionTrajectory)
            self._is_waypoints = isinstance(active, MinimumJerkWaypoints)
            if self._is_mission:  # in the order they are reached
                self._items = sorted(active.item_times.items(), key=lambda it: (it[1], it[0]))
        if self._is_mission:
            items = self._items
            while self._next_waypoint < len(items) and t >= items[self._next_waypoint][1]:
                index, at = items[self._next_waypoint]
                self.events.append({"event": Event.MISSION_ITEM_REACHED, "index": index, "t": at})
                self._next_waypoint += 1
        elif self._is_waypoints:
            times = active.waypoint_times
            while self._next_waypoint < len(times) and t >= times[self._next_waypoint]:
                self.events.append(
                    {
                        "event": Event.WAYPOINT_REACHED,
                        "index": self._next_waypoint,
                        "of": len(times),
                        "t": times[self._next_waypoint],
                    }
                )
                self._next_waypoint += 1
        end = active.end_time
        if not self._finished and end is not None and t >= end:
            self._finished = True
            self.events.append({"event": Event.TRAJECTORY_FINISHED, "mode": active.name, "t": end})

    # --- planner thread ---------------------------------------------------------------

    def _plan_loop(self) -> None:
        while True:
            with self._cv:
                self._cv.wait_for(
                    lambda: (
                        self._closed
                        or (
                            self._queued is not None and self._t is not None and self._ready is None
                        )
                    )
                )
                if self._closed:
                    return
                request, self._queued = self._queued, None
                t_switch = self._t + self.dt + self._margin(request)
                self._planning, self._planning_until = request, t_switch
                self._planning_dropped = False
                base = self.active
            try:
                start = base.sample(t_switch)
                traj = plan(request.cmd, start, t_switch, self.limits, self.volume, self.flying)
                targets = plan_targets(request.cmd, traj, self.limits.acceptance_radius)
                error = None
                check = self.plan_check
                if check is not None and request.kind not in UNCHECKED_KINDS:
                    error = check(traj, t_switch)
            except (SchemaError, ValueError) as exc:
                error = str(exc)
            except Exception as exc:  # a planner bug must refuse the command, not wedge the loop
                error = f"cannot plan this command: {type(exc).__name__}: {exc}"
            with self._cv:
                if self._planning is not request:  # close() has answered it already
                    continue
                dropped = self._planning_dropped
                self._planning = self._planning_until = None
                if error is None and not dropped:
                    self._ready = _Plan(request, traj, t_switch, targets)
                else:
                    self._answer(request, False, error or "planning timed out")
                self._cv.notify_all()

    def _margin(self, request: _Request) -> float:
        """Simulated time to leave for planning: none in lockstep (the loop waits)."""
        if self.lockstep:
            return 0.0
        points = len(getattr(request.cmd, "waypoints", getattr(request.cmd, "items", ()))) + 1
        wall = (0.005 + 0.001 * points) * (2**request.attempt)  # planning: ≈ 0.5 ms a point
        if self.plan_check is not None:  # the fleet's check: 0.2 ms alone, more under load
            wall += PLAN_CHECK_S
        return math.ceil(wall * self._rate / self.dt) * self.dt
