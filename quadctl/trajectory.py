"""Reference trajectories: the paper's helix, hover, and smooth waypoint/setpoint transitions.

Pure and I/O-free. Everything is in the world frame of SPEC §1 (ENU, z up, SI units) and
uses the controller's clock: `sample(t)` takes absolute time in seconds. Numpy is only used
while planning; `sample` does plain float math because it runs at the control rate. The
helix is also compiled (`helix_kernel`, from the same source) for the offline loop.

Waypoint transitions are C2: each segment is a quintic (minimum-jerk) polynomial per axis
with position, velocity and acceleration fixed at both ends, so neither a new command nor a
waypoint ever makes the reference jump.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np
from numba import njit

from quadctl.state import ZERO3, Reference, Vec3, wrap_pi

#: Shortest segment duration, s (keeps a zero-length segment well defined).
MIN_SEGMENT_TIME = 0.05
#: Peak rate of the minimum-jerk shape s(u) = 10u³ − 15u⁴ + 6u⁵ is 15/8 of the mean.
_MIN_JERK_PEAK = 1.875
#: Relative slack on the sampled limits (the grid is a hair below the true peak).
_LIMIT_SLACK = 1e-9
_GRID = np.linspace(0.0, 1.0, 129)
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


# A segment as stored for sampling: (t0, p coeffs x/y/z (6 each), v coeffs (5 each),
# a coeffs (4 each), yaw at start (unwrapped), yaw change, duration).
_Segment = tuple[
    float,
    tuple[tuple[float, ...], ...],
    tuple[tuple[float, ...], ...],
    tuple[tuple[float, ...], ...],
    float,
    float,
    float,
]


class MinimumJerkWaypoints(Trajectory):
    """Piecewise-quintic C2 trajectory through waypoints; holds `final` after the last one.

    Build it with `waypoint_trajectory` or `setpoint_trajectory`. `waypoint_times[k]` is the
    arrival time at waypoint k; `end_time` is the arrival at the last one.
    """

    __slots__ = ("_final", "_segments", "_starts", "end_time", "name", "waypoint_times")

    def __init__(self, segments: list[_Segment], final: Reference, name: str = "waypoints") -> None:
        if not segments:
            raise ValueError("a waypoint trajectory needs at least one segment")
        self._segments = segments
        self._starts = [seg[0] for seg in segments]
        self._final = final
        last = segments[-1]
        # Arrival at waypoint k is the start of segment k + 1 (same float, so no gaps).
        self.waypoint_times: tuple[float, ...] = (*self._starts[1:], last[0] + last[6])
        self.end_time: float | None = self.waypoint_times[-1]
        self.name = name

    @property
    def start_time(self) -> float:
        """Time of the first sample (the start state)."""
        return self._starts[0]

    def sample(self, t: float) -> Reference:
        """Evaluate the active quintic with Horner's rule; before the start, the start state."""
        if t >= self.end_time:
            return self._final
        i = bisect_right(self._starts, t) - 1
        if i < 0:
            i = 0
        t0, pc, vc, ac, yaw0, dyaw, dur = self._segments[i]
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
        if dyaw == 0.0:
            yaw = yaw0
        else:
            u = tau / dur
            yaw = yaw0 + dyaw * (u * u * u * (10.0 + u * (-15.0 + 6.0 * u)))
        return Reference(pos, vel, acc, wrap_pi(yaw))


def waypoint_trajectory(
    start: Reference,
    t_start: float,
    waypoints: Sequence[tuple[Sequence[float], float]],
    speed: float,
    max_accel: float = 4.0,
    *,
    max_yaw_rate: float = 1.0,
) -> MinimumJerkWaypoints:
    """Smooth (C2) flight from the desired state `start` through `waypoints`, ending at rest.

    `waypoints` is a list of (position, yaw). Each waypoint is passed with velocity along the
    bisector of the adjacent segment directions, |v| = speed·cos(turn/2), capped at
    sqrt(max_accel·shorter segment) (zero at the last one), and zero acceleration. Each
    segment lasts at least length/speed and is stretched until its sampled peak speed is
    <= speed (first segment: max(speed, |start.velocity|)) and its peak acceleration is
    <= max_accel (first segment: max(max_accel, |start.acceleration|)); where the start
    state makes that impossible, the least-violating duration is used. Yaw turns the short
    way to each waypoint's yaw, with the segment's minimum-jerk shape and peak rate at most
    `max_yaw_rate` (rad/s).
    """
    speed = _positive(speed, "speed")
    max_accel = _positive(max_accel, "max_accel")
    max_yaw_rate = _positive(max_yaw_rate, "max_yaw_rate")
    if len(waypoints) == 0:
        raise ValueError("waypoints: need at least one waypoint")
    pts = []
    yaws = []
    for k, wp in enumerate(waypoints):
        try:
            pos, yaw = wp
        except (TypeError, ValueError):
            raise ValueError(f"waypoints[{k}]: expected (position, yaw)") from None
        pts.append(_vec3(pos, f"waypoints[{k}].position"))
        yaws.append(_finite(yaw, f"waypoints[{k}].yaw"))

    p_prev = np.array(_vec3(start.position, "start.position"))
    path = np.array([p_prev, *pts])
    legs = np.diff(path, axis=0)
    lengths = np.linalg.norm(legs, axis=1)
    dirs = np.zeros_like(legs)
    nz = lengths > 0.0
    dirs[nz] = legs[nz] / lengths[nz, None]

    n = len(pts)
    vels = []
    for k in range(n):
        if k == n - 1:
            vels.append(np.zeros(3))
            continue
        v = 0.5 * speed * (dirs[k] + dirs[k + 1])
        cap = math.sqrt(max_accel * min(lengths[k], lengths[k + 1]))
        vn = float(np.linalg.norm(v))
        if vn > cap:
            v = v * (cap / vn)
        vels.append(v)
    accs = [np.zeros(3)] * n
    return _plan(
        start,
        t_start,
        pts,
        yaws,
        vels,
        accs,
        speed,
        max_accel,
        max_yaw_rate,
        Reference(pts[-1], ZERO3, ZERO3, wrap_pi(_unwrap_chain(start, yaws)[-1])),
        "waypoints",
    )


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

    Without feed-forward it is a one-waypoint `waypoint_trajectory` ending at rest. With
    `velocity`/`acceleration` feed-forward the reference passes through the state
    (position, velocity, acceleration) — "be here, moving like this" — and then brakes
    smoothly to rest at `stopping_point(position, velocity, max_accel)`, where it holds.
    """
    max_speed = _positive(max_speed, "max_speed")
    max_accel = _positive(max_accel, "max_accel")
    p = _vec3(position, "position")
    y = _finite(yaw, "yaw")
    if velocity is None and acceleration is None:
        traj = waypoint_trajectory(start, t_start, [(p, y)], max_speed, max_accel)
        traj.name = "setpoint"
        return traj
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
    moving path), timed like a waypoint segment; it holds `target` afterwards."""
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
    t = _finite(t_start, "t_start")
    yaw_chain = _unwrap_chain(start, yaws)
    p0 = np.array(_vec3(start.position, "start.position"))
    v0 = np.array(_vec3(start.velocity, "start.velocity"))
    a0 = np.array(_vec3(start.acceleration, "start.acceleration"))
    segments: list[_Segment] = []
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
        c = _quintic(p0, v0, a0, p1, v1, a1, np.float64(dur)).tolist()
        pc = tuple(tuple(row) for row in c)
        vc = tuple((r[1], 2 * r[2], 3 * r[3], 4 * r[4], 5 * r[5]) for r in c)
        ac = tuple((2 * r[2], 6 * r[3], 12 * r[4], 20 * r[5]) for r in c)
        # Exact start values: the first sample reproduces the start state bit for bit.
        pc = tuple((float(p0[i]), *pc[i][1:]) for i in range(3))
        vc = tuple((float(v0[i]), *vc[i][1:]) for i in range(3))
        ac = tuple((float(a0[i]), *ac[i][1:]) for i in range(3))
        segments.append((t, pc, vc, ac, yaw_chain[k], dyaw, dur))
        t = t + dur
        p0, v0, a0 = p1, v1, a1
    return MinimumJerkWaypoints(segments, final, name)
