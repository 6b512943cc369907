"""Missions: items in the world frame, and the smooth trajectory that flies them (SPEC §7).

A ground station's mission (`quadctl.flight.gcs.missions` turns MISSION_ITEM_INT into these
items) is flown like zenoh waypoints: consecutive waypoints at one speed and without a
hold are one C2 waypoint trajectory through all of them; a hold stops at its waypoint
for its time; a change of speed starts a new group; a takeoff climbs straight up; LAND and
RTL end the mission (the commander lands or returns after it). Each item's arrival time
is known from the plan, so "reached" is the moment the reference passes it: the legs are
straight, each corner rounded within the waypoint's acceptance radius (the item's, or the
vehicle's `acceptance_radius` where the item has none), and the vehicle tracks the
reference to millimetres.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass

from quadctl.state import Reference, Vec3
from quadctl.trajectory import Hover, Trajectory, setpoint_trajectory, waypoint_trajectory

ITEM_KINDS = ("waypoint", "takeoff", "land", "rtl", "speed")


@dataclass(frozen=True)
class MissionItem:
    """One item: a waypoint (position, yaw or None to keep, hold s, acceptance m), a
    takeoff (position: where to climb to), a land (position or None: here), rtl, or a
    speed change (m/s)."""

    kind: str
    position: Vec3 | None = None
    yaw: float | None = None
    hold: float = 0.0
    acceptance: float = 0.0
    speed: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in ITEM_KINDS:
            raise ValueError(f"unknown mission item {self.kind!r}")


class MissionTrajectory(Trajectory):
    """Pieces flown one after the other (each holds its end until the next begins);
    `item_times[i]` is when item i is reached, `end_time` when the last one is done."""

    def __init__(
        self, pieces: list[tuple[float, Trajectory]], item_times: dict[int, float], end: float
    ):
        self.pieces, self.item_times = pieces, item_times
        self._starts = [t for t, _ in pieces]
        self.end_time: float | None = end
        self.name = "mission"

    def sample(self, t: float) -> Reference:
        i = max(0, bisect_right(self._starts, t) - 1)
        return self.pieces[i][1].sample(t)


def mission_trajectory(
    items: tuple[MissionItem, ...],
    first: int,
    start: Reference,
    t_start: float,
    speed: float,
    max_accel: float,
    takeoff_speed: float,
    ground_z: float,
    from_ground: bool,
    takeoff_height: float,
    acceptance_radius: float,
) -> MissionTrajectory:
    """The items from index `first` on, flown from the reference state `start` at
    t_start; `from_ground`: climb first (to the first waypoint's height, or
    `takeoff_height`) when the mission does not begin with a takeoff. A waypoint without
    an acceptance radius of its own has `acceptance_radius`."""
    pieces: list[tuple[float, Trajectory]] = []
    times: dict[int, float] = {}
    now, ref = t_start, start
    group: list[tuple[int, Vec3, float, float]] = []  # (index, position, yaw, radius)
    yaw = start.yaw

    def add(traj: Trajectory, t0: float) -> None:
        nonlocal now, ref
        pieces.append((t0, traj))
        now = traj.end_time if traj.end_time is not None else t0
        ref = traj.sample(now)

    def flush() -> None:
        if not group:
            return
        traj = waypoint_trajectory(
            ref, now, [(p, y) for _, p, y, _ in group], speed, max_accel,
            acceptance_radius=[r for *_, r in group],
        )  # fmt: skip
        for (index, *_), t in zip(group, traj.waypoint_times, strict=True):
            times[index] = t
        add(traj, now)
        group.clear()

    def climb_to(height_z: float, index: int | None) -> None:
        p = ref.position
        traj = setpoint_trajectory(
            ref, now, (p[0], p[1], height_z), ref.yaw, max_speed=takeoff_speed, max_accel=max_accel
        )
        add(traj, now)
        if index is not None:
            times[index] = now

    todo = list(enumerate(items))[first:]
    if from_ground and (not todo or todo[0][1].kind != "takeoff"):
        target = next((it.position for _, it in todo if it.position is not None), None)
        height = target[2] if target is not None else ground_z + takeoff_height
        climb_to(max(height, ground_z + takeoff_height), None)
    for index, item in todo:
        if item.kind == "takeoff":
            flush()
            climb_to(item.position[2] if item.position else ground_z + takeoff_height, index)
        elif item.kind == "speed":
            flush()
            speed = item.speed or speed
            times[index] = now
        elif item.kind == "waypoint":
            yaw = item.yaw if item.yaw is not None else yaw
            group.append((index, item.position, yaw, item.acceptance or acceptance_radius))
            if item.hold > 0.0:
                flush()
                add(Hover(ref.position, ref.yaw), now)
                now += item.hold
        else:  # land or rtl: fly over the landing point, the commander takes it from there
            if item.kind == "land" and item.position is not None:
                above = (item.position[0], item.position[1], ref.position[2])
                group.append((index, above, yaw, acceptance_radius))
            flush()
            times[index] = now
            break
    flush()
    if not pieces:  # nothing to fly: hold where the reference is
        add(Hover(start.position, start.yaw), t_start)
    return MissionTrajectory(pieces, times, now)
