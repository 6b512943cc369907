"""Reference trajectories: the paper's helix, hover, and smooth waypoint/setpoint transitions.

Pure and I/O-free. Everything is in the world frame of SPEC §1 (ENU, z up, SI units) and
uses the controller's clock: `sample(t)` takes absolute time in seconds. Numpy is only used
while planning; `sample` does plain float math because it runs at the control rate. The
helix is also compiled (`helix_kernel`, from the same source) for the offline loop.

Every plan is C2 (position, velocity and acceleration continuous), so neither a new command
nor a waypoint ever makes the reference jump. A waypoint path keeps to its straight legs,
with jerk-limited speed changes along them, and rounds each corner by one quartic inside the
triangle of its two legs, within the waypoint's acceptance radius; setpoints and transitions
are single quintics (minimum-jerk from rest) with position, velocity and acceleration fixed
at both ends.
"""

from __future__ import annotations

import itertools
import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numba import njit

from quadctl.params import LimitParams
from quadctl.state import ZERO3, Reference, Vec3, wrap_pi

#: Shortest segment duration, s (keeps a zero-length segment well defined).
MIN_SEGMENT_TIME = 0.05
#: Peak rate of the minimum-jerk shape s(u) = 10u³ − 15u⁴ + 6u⁵ is 15/8 of the mean.
_MIN_JERK_PEAK = 1.875
#: Relative slack on the sampled limits (the grid is a hair below the true peak).
_LIMIT_SLACK = 1e-9
_ROUNDING_S = 1e-9  # times within this of each other are one instant (summed two ways)
_GRID = np.linspace(0.0, 1.0, 129)
#: Peak rate of the smoothstep 3u² − 2u³ is 3/2 of the mean.
_SMOOTHSTEP_PEAK = 1.5
#: A speed change along a leg ramps its acceleration up to a_max (and back) over this
#: time, s, along a half-parabola: its jerk is at most 2·a_max/SPEED_RAMP_S.
SPEED_RAMP_S = 0.25
#: Default acceptance radius of a waypoint, m (the vehicle file's `[limits]`).
DEFAULT_ACCEPTANCE_RADIUS = LimitParams().acceptance_radius
#: The reference passes a waypoint within this share of its acceptance radius (the rest
#: is the tracking error's).
PASS_SHARE = 0.6
#: A corner of half-length L flown at speed v through a turn θ (`_corner_coeffs`: from L
#: before the vertex to L after it in 2L/v, the velocity turning along the smoothstep)
#: passes the vertex at 3/8·sin(θ/2)·L and peaks at 3/2·sin(θ/2)·v²/L in acceleration.
_CORNER_PASS = 0.375
_CORNER_ACCEL = 1.5
_ZERO = np.zeros(3)
_new = tuple.__new__


@runtime_checkable
class Trajectory(Protocol):
    """Anything the controller can follow: a reference as a function of absolute time."""

    name: str
    end_time: float | None  # time the motion ends (then it holds); None = endless

    def sample(self, t: float) -> Reference:
        """Desired position, velocity, acceleration and yaw at absolute time `t`."""
        ...


class Helix(Trajectory):
    """The paper's path p^d(τ) = [(1+τ)cos(τ/2), (4+τ/10)sin(τ/2), 1+τ/2], ψ^d = 0, τ = t - t0,
    shifted by `origin` (a vehicle of a fleet flies it from where it starts).

    The formula is evaluated for every t (also τ < 0); the scenario decides the duration.
    """

    __slots__ = ("end_time", "name", "origin", "t0")

    def __init__(self, t0: float = 0.0, origin: Sequence[float] = ZERO3) -> None:
        self.t0 = float(t0)
        self.origin = _vec3(origin, "origin")
        self.end_time: float | None = None
        self.name = "helix"

    def sample(self, t: float) -> Reference:
        """Position and exact analytic first and second derivatives (`helix_at`)."""
        ox, oy, oz = self.origin
        return _new(Reference, helix_at(t - self.t0, ox, oy, oz))


def helix_at(tau: float, ox: float, oy: float, oz: float):
    """The helix of `Helix` at τ = t − t0 from origin (ox, oy, oz): (p^d, ṗ^d, p̈^d, ψ^d),
    the fields of its Reference. The one source of the formula: `Helix.sample` calls it,
    and `helix_kernel` is it compiled (numba, cached, no fastmath: the same IEEE
    operations in the same order, sin and cos from the same libm), for compiled loops."""
    c = math.cos(0.5 * tau)
    s = math.sin(0.5 * tau)
    rx = 1.0 + tau
    ry = 4.0 + 0.1 * tau
    return (
        (ox + rx * c, oy + ry * s, oz + 1.0 + 0.5 * tau),
        (c - 0.5 * rx * s, 0.1 * s + 0.5 * ry * c, 0.5),
        (-s - 0.25 * rx * c, 0.1 * c - 0.25 * ry * s, 0.0),
        0.0,
    )


helix_kernel = njit(cache=True)(helix_at)


class Hover(Trajectory):
    """Hold a position and yaw: zero velocity and acceleration, endless."""

    __slots__ = ("_ref", "end_time", "name")

    def __init__(self, position: Sequence[float], yaw: float = 0.0) -> None:
        p = _vec3(position, "position")
        self._ref = Reference(p, ZERO3, ZERO3, wrap_pi(_finite(yaw, "yaw")))
        self.end_time: float | None = None
        self.name = "hover"

    @property
    def position(self) -> Vec3:
        """The held position."""
        return self._ref.position

    def sample(self, t: float) -> Reference:
        """The constant hover reference."""
        return self._ref


# A piece as stored for sampling: (t0, p coeffs x/y/z (6 each), v coeffs (5 each),
# a coeffs (4 each), duration); a yaw piece: (t0, yaw at start (unwrapped), change, duration).
_Piece = tuple[
    float,
    tuple[tuple[float, ...], ...],
    tuple[tuple[float, ...], ...],
    tuple[tuple[float, ...], ...],
    float,
]
_YawPiece = tuple[float, float, float, float]


class MinimumJerkWaypoints(Trajectory):
    """Piecewise-polynomial (degree ≤ 5 per axis) C2 trajectory; holds `final` after it.

    Build it with `waypoint_trajectory`, `setpoint_trajectory` or `transition`.
    `waypoint_times[k]` is when waypoint k is passed (the middle of its corner; the arrival
    at the last one), `breaks` the start times of the pieces, `end_time` the end of the
    motion and of the turn.
    """

    __slots__ = (
        "_final",
        "_pieces",
        "_yaw_pieces",
        "_yaw_starts",
        "breaks",
        "end_time",
        "name",
        "waypoint_times",
    )

    def __init__(
        self,
        pieces: list[_Piece],
        yaw_pieces: list[_YawPiece],
        waypoint_times: Sequence[float],
        final: Reference,
        name: str = "waypoints",
    ) -> None:
        if not pieces or not yaw_pieces:
            raise ValueError("a waypoint trajectory needs at least one piece")
        motion_end = pieces[-1][0] + pieces[-1][4]
        turn_end = yaw_pieces[-1][0] + yaw_pieces[-1][3]
        if turn_end - motion_end > _ROUNDING_S:  # still turning at the last point: hold it
            pieces = [*pieces, _hold_piece(motion_end, final.position, turn_end - motion_end)]
        else:  # the turn ends with the motion (its end summed another way may be an ulp off)
            turn_end = motion_end
        self._pieces = pieces
        self._yaw_pieces = yaw_pieces
        self._yaw_starts = [y[0] for y in yaw_pieces]
        self._final = final
        self.breaks: tuple[float, ...] = tuple(p[0] for p in pieces)
        self.waypoint_times: tuple[float, ...] = tuple(waypoint_times)
        self.end_time: float | None = max(motion_end, turn_end)
        self.name = name

    @property
    def start_time(self) -> float:
        """Time of the first sample (the start state)."""
        return self.breaks[0]

    def sample(self, t: float) -> Reference:
        """Evaluate the active piece with Horner's rule; before the start, the start state."""
        if t >= self.end_time:
            return self._final
        i = bisect_right(self.breaks, t) - 1
        if i < 0:
            i = 0
        t0, pc, vc, ac, _ = self._pieces[i]
        tau = t - t0
        if tau < 0.0:
            tau = 0.0
        (px, py, pz), (vx, vy, vz), (ax, ay, az) = pc, vc, ac
        pos = (
            px[0] + tau * (px[1] + tau * (px[2] + tau * (px[3] + tau * (px[4] + tau * px[5])))),
            py[0] + tau * (py[1] + tau * (py[2] + tau * (py[3] + tau * (py[4] + tau * py[5])))),
            pz[0] + tau * (pz[1] + tau * (pz[2] + tau * (pz[3] + tau * (pz[4] + tau * pz[5])))),
        )
        vel = (
            vx[0] + tau * (vx[1] + tau * (vx[2] + tau * (vx[3] + tau * vx[4]))),
            vy[0] + tau * (vy[1] + tau * (vy[2] + tau * (vy[3] + tau * vy[4]))),
            vz[0] + tau * (vz[1] + tau * (vz[2] + tau * (vz[3] + tau * vz[4]))),
        )
        acc = (
            ax[0] + tau * (ax[1] + tau * (ax[2] + tau * ax[3])),
            ay[0] + tau * (ay[1] + tau * (ay[2] + tau * ay[3])),
            az[0] + tau * (az[1] + tau * (az[2] + tau * az[3])),
        )
        return Reference(pos, vel, acc, wrap_pi(self._yaw(t)))

    def _yaw(self, t: float) -> float:
        """The unwrapped yaw at t: the active turn's minimum-jerk shape, held at its end."""
        i = bisect_right(self._yaw_starts, t) - 1
        t0, yaw0, dyaw, dur = self._yaw_pieces[i if i > 0 else 0]
        if dyaw == 0.0:
            return yaw0
        u = min(max((t - t0) / dur, 0.0), 1.0)
        return yaw0 + dyaw * (u * u * u * (10.0 + u * (-15.0 + 6.0 * u)))


def waypoint_trajectory(
    start: Reference,
    t_start: float,
    waypoints: Sequence[tuple[Sequence[float], float]],
    speed: float,
    max_accel: float = 4.0,
    *,
    acceptance_radius: float | Sequence[float] = DEFAULT_ACCEPTANCE_RADIUS,
    max_yaw_rate: float = 1.0,
) -> MinimumJerkWaypoints:
    """C2 flight from the desired state `start` along the straight legs through `waypoints`
    (a list of (position, yaw)), ending at rest exactly on the last one.

    Legs are flown straight, at most at `speed`, speeding up and slowing down by
    jerk-limited speed changes at most `max_accel` (`_speed_change`). Each corner turns
    the velocity smoothly from one leg to the next inside the triangle of the two legs
    (`_corner_coeffs`), passing the waypoint within `PASS_SHARE` of its `acceptance_radius`
    (one for all, or one per waypoint; 0 stops there) and slow enough for `max_accel`. A
    moving start joins the first leg by one quintic within max(speed, |v|) and
    max(max_accel, |a|) (the least violating one for a start already speeding up at that
    speed). Yaw turns the short way to each waypoint's yaw by the time it is passed, with a
    minimum-jerk shape at most `max_yaw_rate` (rad/s) fast; legs are slowed for it, and
    where that cannot be (a moving start, a repeated point) the turn ends late.
    """
    speed = _positive(speed, "speed")
    max_accel = _positive(max_accel, "max_accel")
    max_yaw_rate = _positive(max_yaw_rate, "max_yaw_rate")
    pts, yaws, radii = _parse_waypoints(waypoints, acceptance_radius)
    t = _finite(t_start, "t_start")
    p0 = _vec3(start.position, "start.position")
    verts, vertex_of = _vertices(p0, pts)
    chain = _unwrap_chain(start, yaws)
    turns = [_MIN_JERK_PEAK * abs(b - a) / max_yaw_rate for a, b in itertools.pairwise(chain)]
    radius_at = [min(r, default=0.0) for r in _by_vertex(radii, vertex_of, len(verts))]
    turn_to = [ts[0] for ts in _by_vertex(turns, vertex_of, len(verts))[1:]]
    v_start = np.array(_vec3(start.velocity, "start.velocity"))
    route = _route(verts, radius_at, turn_to, speed, max_accel, v_start)
    pieces, times = _fly(t, route, _lead_in(t, start, route, speed, max_accel), max_accel)
    passed = [times[j] for j in vertex_of]
    final = Reference(pts[-1], ZERO3, ZERO3, wrap_pi(chain[-1]))
    return MinimumJerkWaypoints(
        pieces or [_hold_piece(t, p0, MIN_SEGMENT_TIME)],
        _turns(t, chain, passed, max_yaw_rate),
        passed,
        final,
    )


def _parse_waypoints(waypoints, acceptance_radius) -> tuple[list[Vec3], list[float], list[float]]:
    """Positions, yaws and acceptance radii (one each) of `waypoints`, checked."""
    if len(waypoints) == 0:
        raise ValueError("waypoints: need at least one waypoint")
    pts, yaws = [], []
    for k, wp in enumerate(waypoints):
        try:
            pos, yaw = wp
        except (TypeError, ValueError):
            raise ValueError(f"waypoints[{k}]: expected (position, yaw)") from None
        pts.append(_vec3(pos, f"waypoints[{k}].position"))
        yaws.append(_finite(yaw, f"waypoints[{k}].yaw"))
    if np.ndim(acceptance_radius) == 0:
        radii = [_non_negative(acceptance_radius, "acceptance_radius")] * len(pts)
    elif len(acceptance_radius) == len(pts):
        radii = [
            _non_negative(r, f"acceptance_radius[{k}]") for k, r in enumerate(acceptance_radius)
        ]
    else:
        raise ValueError(f"acceptance_radius: expected one per waypoint ({len(pts)})")
    return pts, yaws, radii


def _vertices(p0: Vec3, pts: list[Vec3]) -> tuple[list[Vec3], list[int]]:
    """The polyline from p0 through `pts` with repeated points merged, and each point's vertex."""
    verts, vertex_of = [p0], []
    for p in pts:
        if p != verts[-1]:
            verts.append(p)
        vertex_of.append(len(verts) - 1)
    return verts, vertex_of


def _by_vertex(values: list[float], vertex_of: list[int], n: int) -> list[list[float]]:
    """The waypoints' `values` gathered per vertex, in order (empty where none is)."""
    grouped: list[list[float]] = [[] for _ in range(n)]
    for value, j in zip(values, vertex_of, strict=True):
        grouped[j].append(value)
    return grouped


@dataclass(frozen=True)
class _Route:
    """The polyline as flown: per leg its unit direction, length and speed cap; per vertex
    its corner's half-length (0 at both ends) and the speed it is passed at."""

    verts: list[np.ndarray]
    dirs: list[np.ndarray]
    lengths: list[float]
    caps: list[float]
    half: list[float]
    speeds: list[float]

    def straight(self, j: int) -> float:
        """The length of leg j between its corners."""
        return self.lengths[j] - self.half[j] - self.half[j + 1]


def _route(verts, radii, turn_times, speed, accel, v_start) -> _Route:
    """Corners and speeds of the polyline `verts`: leg j flown at most `speed`, and slow
    enough that it lasts `turn_times[j]` (the yaw turn to its end); the start at most at
    `v_start`'s speed along the first leg; each corner as `_corner` sizes it."""
    arr = np.array(verts, dtype=float)
    legs = np.diff(arr, axis=0)
    lengths = np.linalg.norm(legs, axis=1).tolist()
    dirs = [leg / n for leg, n in zip(legs, lengths, strict=True)]
    caps = [
        min(speed, n / turn) if turn > 0.0 else speed
        for n, turn in zip(lengths, turn_times, strict=True)
    ]
    half, corner_speeds = [0.0], []
    for j in range(1, len(dirs)):
        h, v = _corner(dirs[j - 1], dirs[j], lengths[j - 1], lengths[j], radii[j], accel)
        half.append(h)
        corner_speeds.append(min(v, caps[j - 1], caps[j]))
    half.append(0.0)
    first = min(max(float(np.dot(v_start, dirs[0])), 0.0), caps[0]) if dirs else 0.0
    straights = [n - half[j] - half[j + 1] for j, n in enumerate(lengths)]
    speeds = _node_speeds([first, *corner_speeds, 0.0], straights, accel)
    return _Route(list(arr), dirs, lengths, caps, half, speeds)


def _corner(d_in, d_out, len_in, len_out, radius, accel) -> tuple[float, float]:
    """Half-length and top speed of the corner between legs d_in and d_out: within half
    of each leg, passing the vertex within PASS_SHARE·radius, its peak acceleration at
    most `accel` (speed inf on a straight line; (0, 0) where it must stop)."""
    turn = 0.5 * float(np.linalg.norm(d_out - d_in))  # sin(θ/2), θ the turn
    half = 0.5 * min(len_in, len_out)
    if turn == 0.0:
        return half, math.inf
    half = min(half, PASS_SHARE * radius / (_CORNER_PASS * turn))
    return half, math.sqrt(accel * half / (_CORNER_ACCEL * turn))


def _node_speeds(caps: list[float], straights: list[float], accel: float) -> list[float]:
    """Speeds at the nodes, each at most its cap, such that each straight between node j
    and j + 1 is long enough for the speed change between them."""
    speeds = list(caps)
    for j, d in enumerate(straights):
        speeds[j + 1] = min(speeds[j + 1], _reachable(speeds[j], d, accel))
    for j in reversed(range(len(straights))):
        speeds[j] = min(speeds[j], _reachable(speeds[j + 1], straights[j], accel))
    return speeds


def _lead_in(t: float, start: Reference, route: _Route, speed: float, accel: float):
    """The quintic piece from a moving `start` at t onto the first leg, reaching it at the
    route's start speed, and how far along the leg; None when `start` is already a state
    of the leg. Within max(speed, |v|) and max(accel, |a|)."""
    p0 = route.verts[0]
    v0 = np.array(_vec3(start.velocity, "start.velocity"))
    a0 = np.array(_vec3(start.acceleration, "start.acceleration"))
    d = route.dirs[0] if route.dirs else _ZERO
    v1 = route.speeds[0] * d
    if not a0.any() and np.array_equal(v0, v1):
        return None
    vlim = max(speed, float(np.linalg.norm(v0)))
    alim = max(accel, float(np.linalg.norm(a0)))
    t_lo = max(MIN_SEGMENT_TIME, _SMOOTHSTEP_PEAK * float(np.linalg.norm(v0 - v1)) / alim)
    room = 0.0
    if route.dirs:
        room = route.straight(0) - _change_distance(route.speeds[0], route.speeds[1], accel)
    along = 0.5 * (max(float(np.dot(v0, d)), 0.0) + route.speeds[0]) * t_lo
    ell = min(along, max(room, 0.0))
    p1 = p0 + ell * d
    dur = _segment_time(p0, v0, a0, p1, v1, _ZERO, t_lo, vlim, alim)
    coeffs = _quintic(p0, v0, a0, p1, v1, _ZERO, np.float64(dur))
    return _piece(t, dur, coeffs, (p0, v0, a0)), ell


def _fly(t: float, route: _Route, lead, accel: float) -> tuple[list[_Piece], list[float]]:
    """The pieces flying `route` from t (after the lead-in `lead`), and when each vertex
    is passed (the middle of its corner)."""
    pieces: list[_Piece] = []
    times = [t]
    offset = 0.0
    if lead is not None:
        piece, offset = lead
        pieces.append(piece)
        t += piece[4]
    for j, d in enumerate(route.dirs):
        joined = offset if j == 0 else 0.0  # the lead-in flew this much of the first leg
        origin = (route.verts[j] + (route.half[j] + joined) * d).tolist()
        w_in, w_out = route.speeds[j], route.speeds[j + 1]
        profile = _leg_profile(route.straight(j) - joined, w_in, w_out, route.caps[j], accel)
        for dur, s in profile:
            pieces.append(_piece(t, dur, _along(origin, d.tolist(), s)))
            t += dur
        half = route.half[j + 1]
        if half > 0.0:
            dur = 2.0 * half / w_out
            pieces.append(_piece(t, dur, _corner_coeffs(route, j + 1, w_out, dur)))
            times.append(t + 0.5 * dur)
            t += dur
        else:
            times.append(t)
    if not route.dirs:  # no leg: the one vertex is reached as the lead-in ends
        times[0] = t
    return pieces, times


def _corner_coeffs(route: _Route, j: int, speed: float, dur: float) -> list[list[float]]:
    """Per-axis coefficients of the corner at vertex j: from `half` before it to `half`
    after, its velocity turning from speed·d_in to speed·d_out along the smoothstep
    3u² − 2u³ (u = τ/dur, dur = 2·half/speed), so no acceleration at either end."""
    d_in, d_out, half = route.dirs[j - 1], route.dirs[j], route.half[j]
    entry = route.verts[j] - half * d_in
    return [
        [float(e), speed * a, 0.0, 2.0 * half * (b - a) / dur**3, -half * (b - a) / dur**4, 0.0]
        for e, a, b in zip(entry, d_in.tolist(), d_out.tolist(), strict=True)
    ]


def _leg_profile(dist: float, v_in: float, v_out: float, v_cap: float, accel: float):
    """Pieces (duration, coefficients of s(τ)) covering `dist` on a line: a speed change
    from v_in to the cruise, the cruise, a change to v_out; the cruise as fast as v_cap and
    `dist` allow."""

    def fits(v: float) -> bool:
        return _change_distance(v_in, v, accel) + _change_distance(v, v_out, accel) <= dist

    cruise = v_cap if fits(v_cap) else _bisect(fits, max(v_in, v_out), v_cap)
    pieces = _speed_change(0.0, v_in, cruise, accel)
    s = _change_distance(v_in, cruise, accel)
    flat = dist - s - _change_distance(cruise, v_out, accel)
    if flat > 0.0:
        pieces.append((flat / cruise, [s, cruise, 0.0, 0.0, 0.0, 0.0]))
    return pieces + _speed_change(s + max(flat, 0.0), cruise, v_out, accel)


def _speed_change(s: float, v1: float, v2: float, accel: float):
    """Pieces (duration, coefficients of s(τ)) from speed v1 at s to v2 (`_change_shape`):
    the acceleration rises along a half-parabola, holds, and falls along the mirrored one."""
    if v1 == v2:
        return []
    peak, ramp, hold = _change_shape(abs(v2 - v1), accel)
    a = math.copysign(peak, v2 - v1)
    k = a / (12.0 * ramp * ramp)
    pieces = [(ramp, [s, v1, 0.0, 4.0 * k * ramp, -k, 0.0])]
    s, v = s + v1 * ramp + 0.25 * a * ramp * ramp, v1 + 2.0 * a * ramp / 3.0
    if hold > 0.0:
        pieces.append((hold, [s, v, 0.5 * a, 0.0, 0.0, 0.0]))
        s, v = s + v * hold + 0.5 * a * hold * hold, v + a * hold
    pieces.append((ramp, [s, v, 0.5 * a, 0.0, -k, 0.0]))
    return pieces


def _change_shape(dv: float, accel: float) -> tuple[float, float, float]:
    """Peak acceleration, ramp time and hold time of a speed change by dv > 0: each ramp
    gains 2/3·peak·ramp, with jerk at most 2·accel/SPEED_RAMP_S (a small change peaks
    lower and sooner, and does not hold)."""
    peak = min(accel, math.sqrt(0.75 * accel * dv / SPEED_RAMP_S))
    ramp = SPEED_RAMP_S * peak / accel
    return peak, ramp, max(dv / peak - ramp / 0.75, 0.0)


def _change_distance(v1: float, v2: float, accel: float) -> float:
    """Distance `_speed_change` from v1 to v2 covers (its acceleration is symmetric in
    time, so the mean speed is (v1 + v2)/2)."""
    dv = abs(v2 - v1)
    if dv >= 4.0 * accel * SPEED_RAMP_S / 3.0:  # ramps of SPEED_RAMP_S and a hold
        duration = dv / accel + 2.0 * SPEED_RAMP_S / 3.0
    else:  # two shorter ramps
        duration = math.sqrt(3.0 * SPEED_RAMP_S * dv / accel)
    return 0.5 * (v1 + v2) * duration


def _reachable(v1: float, dist: float, accel: float) -> float:
    """The highest speed a `_speed_change` from v1 reaches within `dist` (`_change_distance`
    solved for v2)."""
    ramp = SPEED_RAMP_S
    if dist >= (2.0 * v1 + 4.0 * accel * ramp / 3.0) * ramp:  # with a hold: a quadratic
        b = 2.0 * accel * ramp / 3.0
        return 0.5 * (-b + math.sqrt((2.0 * v1 - b) ** 2 + 8.0 * accel * dist))
    # without: (v1 + dv/2)·√(3·ramp·dv/accel) = dist, the cubic x³ + p·x + q = 0 in x = √dv
    p, q = 2.0 * v1, -2.0 * dist / math.sqrt(3.0 * ramp / accel)
    if p == 0.0:
        x = (-q) ** (1.0 / 3.0)
    else:
        root = math.sqrt(p / 3.0)
        x = -2.0 * root * math.sinh(math.asinh(1.5 * q / (p * root)) / 3.0)
    return v1 + x * x


def _bisect(ok, lo: float, hi: float) -> float:
    """The largest x in [lo, hi] with ok(x), for ok true at lo and monotone."""
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def _along(origin, direction, s: list[float]) -> list[list[float]]:
    """Per-axis coefficients of origin + direction·s(τ)."""
    return [[o + u * s[0], *(u * c for c in s[1:])] for o, u in zip(origin, direction, strict=True)]


def _piece(t0: float, dur: float, coeffs, state=None) -> _Piece:
    """A piece from per-axis position coefficients c0..c5, with its derivatives'; `state`
    (p, v, a) puts its start values in exactly (2·(a/2) is not a when a/2 underflows)."""
    pc = tuple(tuple(map(float, row)) for row in coeffs)
    vc = tuple((r[1], 2 * r[2], 3 * r[3], 4 * r[4], 5 * r[5]) for r in pc)
    ac = tuple((2 * r[2], 6 * r[3], 12 * r[4], 20 * r[5]) for r in pc)
    if state is not None:
        p, v, a = (tuple(float(c) for c in x) for x in state)
        pc = tuple((p[i], *pc[i][1:]) for i in range(3))
        vc = tuple((v[i], *vc[i][1:]) for i in range(3))
        ac = tuple((a[i], *ac[i][1:]) for i in range(3))
    return (t0, pc, vc, ac, dur)


def _hold_piece(t0: float, position, dur: float) -> _Piece:
    """A piece at rest at `position`."""
    return _piece(t0, dur, [[float(c), 0.0, 0.0, 0.0, 0.0, 0.0] for c in position])


def _turns(t: float, chain: list[float], times: list[float], max_yaw_rate: float):
    """Yaw pieces turning chain[k] → chain[k + 1] by times[k] with the minimum-jerk shape,
    later where the rate limit needs more time."""
    pieces: list[_YawPiece] = []
    for k, arrive in enumerate(times):
        dyaw = chain[k + 1] - chain[k]
        dur = max(arrive - t, _MIN_JERK_PEAK * abs(dyaw) / max_yaw_rate)
        pieces.append((t, chain[k], dyaw, dur))
        t += dur
    return pieces


def setpoint_trajectory(
    start: Reference,
    t_start: float,
    position: Sequence[float],
    yaw: float,
    velocity: Sequence[float] | None = None,
    acceleration: Sequence[float] | None = None,
    max_speed: float = 2.0,
    max_accel: float = 4.0,
) -> MinimumJerkWaypoints:
    """A direct setpoint, reached by one smooth C2 transition from `start`, then held.

    Without feed-forward it is one quintic ending at rest there (a straight line from
    rest), timed like a `transition`. With `velocity`/`acceleration` feed-forward the
    reference passes through the state (position, velocity, acceleration) — "be here,
    moving like this" — and then brakes smoothly to rest at
    `stopping_point(position, velocity, max_accel)`, where it holds.
    """
    max_speed = _positive(max_speed, "max_speed")
    max_accel = _positive(max_accel, "max_accel")
    p = _vec3(position, "position")
    y = _finite(yaw, "yaw")
    if velocity is None and acceleration is None:
        return transition(start, t_start, Reference(p, yaw=y), max_speed, max_accel, "setpoint")
    v = ZERO3 if velocity is None else _vec3(velocity, "velocity")
    a = ZERO3 if acceleration is None else _vec3(acceleration, "acceleration")
    vlim = max(max_speed, math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2))
    alim = max(max_accel, math.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2))
    stop = stopping_point(p, v, max_accel)
    final = Reference(stop, ZERO3, ZERO3, wrap_pi(_unwrap_chain(start, [y])[-1]))
    return _plan(
        start,
        t_start,
        [p, stop],
        [y, y],
        [np.array(v), np.zeros(3)],
        [np.array(a), np.zeros(3)],
        vlim,
        alim,
        1.0,
        final,
        "setpoint",
    )


def transition(
    start: Reference,
    t_start: float,
    target: Reference,
    max_speed: float = 2.0,
    max_accel: float = 4.0,
    name: str = "transition",
) -> MinimumJerkWaypoints:
    """One C2 quintic from `start` to the full state `target` (e.g. the first point of a
    moving path), the shortest within the limits; it holds `target` afterwards."""
    p = _vec3(target.position, "position")
    v = _vec3(target.velocity, "velocity")
    a = _vec3(target.acceleration, "acceleration")
    y = _finite(target.yaw, "yaw")
    final = Reference(p, v, a, wrap_pi(_unwrap_chain(start, [y])[-1]))
    return _plan(
        start,
        t_start,
        [p],
        [y],
        [np.array(v)],
        [np.array(a)],
        _positive(max_speed, "max_speed"),
        _positive(max_accel, "max_accel"),
        1.0,
        final,
        name,
    )


def stopping_point(position: Vec3, velocity: Vec3, max_accel: float) -> Vec3:
    """Where a reference moving at `velocity` comes to rest: |v|/a_max · v ahead (twice the
    constant-deceleration distance, room for the smooth braking profile)."""
    speed = math.sqrt(velocity[0] ** 2 + velocity[1] ** 2 + velocity[2] ** 2)
    k = speed / max_accel
    return (
        position[0] + k * velocity[0],
        position[1] + k * velocity[1],
        position[2] + k * velocity[2],
    )


PAPER_DURATION_S = 30.0


def paper_helix(
    t0: float, max_speed: float, max_accel: float, origin: Sequence[float] = ZERO3
) -> Trajectory:
    """The paper's helix for its 30 s from t0 (shifted by `origin`), then a smooth stop: its
    radius and speed keep growing (≈ 11 m/s at 30 s, beyond |x| = 100 m after 99 s), so an
    open-ended flight brakes from the helix's last state to rest and holds there."""
    helix = Helix(t0, origin)
    t_end = t0 + PAPER_DURATION_S
    last = helix.sample(t_end)
    stop = setpoint_trajectory(
        last,
        t_end,
        stopping_point(last.position, last.velocity, max_accel),
        last.yaw,
        max_speed=max_speed,
        max_accel=max_accel,
    )
    return Chain(helix, stop, t_end, name="helix")


class Chain(Trajectory):
    """`first` until `t_switch`, `second` from then on (C2 when they agree at `t_switch`)."""

    __slots__ = ("end_time", "first", "name", "second", "t_switch")

    def __init__(
        self, first: Trajectory, second: Trajectory, t_switch: float, name: str | None = None
    ) -> None:
        self.first, self.second, self.t_switch = first, second, t_switch
        self.end_time = second.end_time
        self.name = name or second.name

    def sample(self, t: float) -> Reference:
        return self.first.sample(t) if t < self.t_switch else self.second.sample(t)


# --- planning helpers (construction time only) ---------------------------------------------


def _finite(x: object, field: str) -> float:
    try:
        f = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{field}: expected a number, got {x!r}") from None
    if not math.isfinite(f):
        raise ValueError(f"{field}: must be finite, got {f}")
    return f


def _positive(x: object, field: str) -> float:
    f = _finite(x, field)
    if f <= 0.0:
        raise ValueError(f"{field}: must be > 0, got {f}")
    return f


def _non_negative(x: object, field: str) -> float:
    f = _finite(x, field)
    if f < 0.0:
        raise ValueError(f"{field}: must be >= 0, got {f}")
    return f


def _vec3(v: object, field: str) -> Vec3:
    try:
        items = list(v)  # type: ignore[call-overload]
    except TypeError:
        raise ValueError(f"{field}: expected 3 numbers") from None
    if len(items) != 3:
        raise ValueError(f"{field}: expected 3 numbers, got {len(items)}")
    x, y, z = (_finite(c, f"{field}[{i}]") for i, c in enumerate(items))
    return (x, y, z)


def _unwrap_chain(start: Reference, yaws: list[float]) -> list[float]:
    """Start yaw followed by each target yaw, each reached the short way from the last."""
    chain = [_finite(start.yaw, "start.yaw")]
    for y in yaws:
        d = wrap_pi(y - chain[-1])
        chain.append(chain[-1] + d)
    return chain


def _quintic(p0, v0, a0, p1, v1, a1, T):
    """Coefficients c0..c5 (last axis) of the quintic meeting (p, v, a) at τ = 0 and τ = T.

    Inputs broadcast: p0 etc. shape (3,), T shape (n, 1) gives (n, 3, 6).
    """
    dp = p1 - p0
    T2 = T * T
    T3 = T2 * T
    c3 = (20.0 * dp - (8.0 * v1 + 12.0 * v0) * T - (3.0 * a0 - a1) * T2) / (2.0 * T3)
    c4 = (-30.0 * dp + (14.0 * v1 + 16.0 * v0) * T + (3.0 * a0 - 2.0 * a1) * T2) / (2.0 * T3 * T)
    c5 = (12.0 * dp - 6.0 * (v1 + v0) * T - (a0 - a1) * T2) / (2.0 * T3 * T2)
    shape = np.broadcast_shapes(np.shape(c3), np.shape(p0))
    c0 = np.broadcast_to(p0, shape)
    c1 = np.broadcast_to(v0, shape)
    c2 = np.broadcast_to(0.5 * a0, shape)
    return np.stack([c0, c1, c2, c3, c4, c5], axis=-1)


def _peaks(p0, v0, a0, p1, v1, a1, Ts):
    """Sampled peak speed and acceleration magnitude for each candidate duration in Ts."""
    T = Ts[:, None]
    c = _quintic(p0, v0, a0, p1, v1, a1, T)  # (n, 3, 6)
    tau = (Ts[:, None] * _GRID[None, :])[:, None, :]  # (n, 1, m)
    c1, c2, c3, c4, c5 = (c[..., i : i + 1] for i in range(1, 6))
    vel = c1 + tau * (2 * c2 + tau * (3 * c3 + tau * (4 * c4 + tau * 5 * c5)))
    acc = 2 * c2 + tau * (6 * c3 + tau * (12 * c4 + tau * 20 * c5))
    return np.linalg.norm(vel, axis=1).max(axis=1), np.linalg.norm(acc, axis=1).max(axis=1)


def _segment_time(p0, v0, a0, p1, v1, a1, t_lo, vlim, alim) -> float:
    """Shortest duration >= t_lo meeting the limits (coarse geometric scan, then refined)."""
    vmax = vlim * (1.0 + _LIMIT_SLACK)
    amax = alim * (1.0 + _LIMIT_SLACK)
    dist = float(np.linalg.norm(p1 - p0))
    dv = float(np.linalg.norm(v0) + np.linalg.norm(v1))
    t_hi = 20.0 * max(t_lo, math.sqrt(6.0 * dist / alim), 6.0 * dv / alim, 1.0)
    count = math.ceil(math.log(t_hi / t_lo) / math.log(1.1)) + 1
    ts = t_lo * 1.1 ** np.arange(count)
    vp, ap = _peaks(p0, v0, a0, p1, v1, a1, ts)
    ok = (vp <= vmax) & (ap <= amax)
    if not ok.any():
        worst = np.maximum(vp / vlim, np.sqrt(ap / alim))
        return float(ts[int(np.argmin(worst))])
    k = int(np.argmax(ok))
    if k == 0:
        return float(ts[0])
    fine = np.linspace(ts[k - 1], ts[k], 17)[1:]
    vp, ap = _peaks(p0, v0, a0, p1, v1, a1, fine)
    ok = (vp <= vmax) & (ap <= amax)
    return float(fine[int(np.argmax(ok))])


def _plan(start, t_start, pts, yaws, vels, accs, speed, max_accel, max_yaw_rate, final, name):
    """Quintics from `start` through the states (pts, vels, accs), each the shortest within
    the limits (and long enough for its yaw turn at max_yaw_rate)."""
    t = _finite(t_start, "t_start")
    yaw_chain = _unwrap_chain(start, yaws)
    p0 = np.array(_vec3(start.position, "start.position"))
    v0 = np.array(_vec3(start.velocity, "start.velocity"))
    a0 = np.array(_vec3(start.acceleration, "start.acceleration"))
    pieces: list[_Piece] = []
    turns: list[_YawPiece] = []
    for k, (pos, vel, acc) in enumerate(zip(pts, vels, accs, strict=True)):
        p1 = np.array(pos)
        v1 = np.asarray(vel, dtype=float)
        a1 = np.asarray(acc, dtype=float)
        vlim = max(speed, float(np.linalg.norm(v0)), float(np.linalg.norm(v1)))
        alim = max(max_accel, float(np.linalg.norm(a0)), float(np.linalg.norm(a1)))
        dyaw = yaw_chain[k + 1] - yaw_chain[k]
        t_lo = max(
            MIN_SEGMENT_TIME,
            float(np.linalg.norm(p1 - p0)) / vlim,
            _MIN_JERK_PEAK * abs(dyaw) / max_yaw_rate,
        )
        dur = _segment_time(p0, v0, a0, p1, v1, a1, t_lo, vlim, alim)
        c = _quintic(p0, v0, a0, p1, v1, a1, np.float64(dur))
        pieces.append(_piece(t, dur, c, (p0, v0, a0)))
        turns.append((t, yaw_chain[k], dyaw, dur))
        t = t + dur
        p0, v0, a0 = p1, v1, a1
    return MinimumJerkWaypoints(pieces, turns, [p[0] + p[4] for p in pieces], final, name)
