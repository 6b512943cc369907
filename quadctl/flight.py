"""The controller daemon's pure core: one measured state in, one motor command out.

`FlightComputer` owns the control law (SPEC §2) and the active trajectory. It anchors the
initial trajectory on the first state (helix: t0 = that state's time; hover: hold that
state's position and yaw), and swaps trajectories at a control step without a jump in the
reference (`set_trajectory`, safe to call from another thread, e.g. a zenoh callback).
No I/O: the daemon wires transports to it, tests drive it directly.
"""

from __future__ import annotations

import math
import threading

from quadctl.control import CascadedController, ControlOutput
from quadctl.params import Gains, VehicleParams
from quadctl.state import Reference, VehicleState, wrap_pi
from quadctl.trajectory import Helix, Hover, Trajectory

INITIAL_TRAJECTORIES = ("helix", "hover")
#: Below this difference (m, m/s, m/s², rad) a new trajectory takes over directly.
JOIN_TOLERANCE = 1e-6
#: Blend timing: at least this long (s), and slow enough for these peak limits.
BLEND_MIN_S = 0.5
BLEND_MAX_SPEED = 2.0  # m/s of the blend's own motion
BLEND_MAX_ACCEL = 4.0  # m/s²
_MIN_JERK_PEAK_RATE = 1.875  # max s'(u) of 10u³ − 15u⁴ + 6u⁵
_MIN_JERK_PEAK_ACCEL = 5.7735  # max |s''(u)| = 10/√3


def initial_trajectory(kind: str, state: VehicleState) -> Trajectory:
    """The trajectory a flight starts on, anchored at its first state."""
    if kind == "helix":
        return Helix(t0=state.t)
    if kind == "hover":
        return Hover(state.position, state.attitude[2])
    raise ValueError(f"unknown trajectory {kind!r} (choose {', '.join(INITIAL_TRAJECTORIES)})")


def _norm(a, b) -> float:
    return math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b, strict=True)))


class Blend(Trajectory):
    """C2 hand-over from trajectory `a` to `b` over [t0, t0 + T]: r = a + s(u)(b − a) with
    the minimum-jerk s(u) = 10u³ − 15u⁴ + 6u⁵, u = (t − t0)/T. s' and s'' vanish at both
    ends, so position, velocity and acceleration stay continuous; after t0 + T it is `b`."""

    __slots__ = ("a", "b", "duration", "end_time", "name", "t0")

    def __init__(self, a: Trajectory, b: Trajectory, t0: float, duration: float):
        self.a, self.b, self.t0, self.duration = a, b, t0, duration
        self.end_time = b.end_time
        self.name = b.name

    @classmethod
    def between(cls, a: Trajectory, b: Trajectory, t0: float) -> Blend:
        """A blend whose duration keeps its own peak speed and acceleration in the limits."""
        ra, rb = a.sample(t0), b.sample(t0)
        gap = _norm(ra.position, rb.position)
        duration = max(
            BLEND_MIN_S,
            _MIN_JERK_PEAK_RATE * gap / BLEND_MAX_SPEED,
            math.sqrt(_MIN_JERK_PEAK_ACCEL * gap / BLEND_MAX_ACCEL),
        )
        return cls(a, b, t0, duration)

    def sample(self, t: float) -> Reference:
        u = (t - self.t0) / self.duration
        if u >= 1.0:
            return self.b.sample(t)
        ra = self.a.sample(t)
        if u <= 0.0:
            return ra
        rb = self.b.sample(t)
        big_t = self.duration
        s = u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
        s1 = 30.0 * u * u * (1.0 - u) ** 2 / big_t
        s2 = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / (big_t * big_t)
        dp = [pb - pa for pa, pb in zip(ra.position, rb.position, strict=True)]
        dv = [vb - va for va, vb in zip(ra.velocity, rb.velocity, strict=True)]
        da = [ab - aa for aa, ab in zip(ra.acceleration, rb.acceleration, strict=True)]
        pos = tuple(p + s * d for p, d in zip(ra.position, dp, strict=True))
        vel = tuple(v + s * d + s1 * e for v, d, e in zip(ra.velocity, dv, dp, strict=True))
        acc = tuple(
            a + s * d + 2.0 * s1 * e + s2 * f
            for a, d, e, f in zip(ra.acceleration, da, dv, dp, strict=True)
        )
        yaw = wrap_pi(ra.yaw + s * wrap_pi(rb.yaw - ra.yaw))
        return Reference(pos, vel, acc, yaw)  # type: ignore[arg-type]


class FlightComputer:
    """`step(state)` once per received state, at the control rate of `gains`."""

    def __init__(self, vehicle: VehicleParams, gains: Gains, initial: str = "hover"):
        if initial not in INITIAL_TRAJECTORIES:
            raise ValueError(f"unknown trajectory {initial!r}")
        self.vehicle, self.gains, self.initial = vehicle, gains, initial
        self.law = CascadedController(vehicle, gains)
        self.dt = self.law.dt
        self.trajectory: Trajectory | None = None
        self.reference: Reference | None = None  # the last reference flown
        self.t: float | None = None  # the time of the last step
        self._pending: Trajectory | None = None
        self._lock = threading.Lock()

    @property
    def started(self) -> bool:
        return self.trajectory is not None

    def start(self, state: VehicleState) -> None:
        """Begin a flight at `state`: the trajectory set before it, else the initial one
        anchored at `state`; the control law reset there."""
        with self._lock:
            chosen, self._pending = self._pending, None
        self.trajectory = chosen or initial_trajectory(self.initial, state)
        self.law.reset(state, self.trajectory.sample(state.t))

    def resume(self, state: VehicleState) -> None:
        """Continue after a gap in the states: same trajectory, control law reset at `state`
        (its integrator and command filter cannot bridge lost time)."""
        assert self.trajectory is not None
        self.law.reset(state, self.trajectory.sample(state.t))

    def set_trajectory(self, trajectory: Trajectory) -> None:
        """Fly `trajectory` from the next control step on. If it does not continue the
        current reference there, a `Blend` joins the two, so the reference never jumps."""
        with self._lock:
            self._pending = trajectory

    def _take_pending(self, t: float) -> None:
        with self._lock:
            new, self._pending = self._pending, None
        old = self.trajectory
        if new is None or old is None:
            return
        ra, rb = old.sample(t), new.sample(t)
        joined = (
            _norm(ra.position, rb.position) <= JOIN_TOLERANCE
            and _norm(ra.velocity, rb.velocity) <= JOIN_TOLERANCE
            and _norm(ra.acceleration, rb.acceleration) <= JOIN_TOLERANCE
            and abs(wrap_pi(ra.yaw - rb.yaw)) <= JOIN_TOLERANCE
        )
        self.trajectory = new if joined else Blend.between(old, new, t)

    def step(self, state: VehicleState) -> ControlOutput:
        """One control period: reference at state.t, then the cascade of Fig. 2."""
        if self.trajectory is None:
            self.start(state)
        elif self._pending is not None:
            self._take_pending(state.t)
        ref = self.trajectory.sample(state.t)  # type: ignore[union-attr]
        self.reference, self.t = ref, state.t
        return self.law.step(state, ref)
