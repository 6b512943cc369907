"""The controller daemon's pure core: one measured state in, one motor command out.

`FlightComputer` owns the control law (SPEC §2) and the reference source. It anchors the
initial trajectory on the first state (helix: t0 = that state's time; hover: hold that
state's position and yaw); commands from zenoh go to its `ReferenceManager`, which switches
them in without a jump (quadctl.flight.references). No I/O: the daemon wires transports to it, tests
drive it directly.
"""

from __future__ import annotations

from bridge.schemas import DEFAULT_VOLUME, FlightVolume
from quadctl.control import CascadedController, ControlOutput
from quadctl.flight.references import Done, ReferenceManager
from quadctl.params import Gains, LimitParams, VehicleParams
from quadctl.state import Reference, VehicleState
from quadctl.trajectory import Hover, Trajectory, paper_helix

INITIAL_TRAJECTORIES = ("helix", "hover")


def initial_trajectory(kind: str, state: VehicleState, limits: LimitParams) -> Trajectory:
    """The trajectory a flight starts on, anchored at its first state (the helix: the
    paper's 30 s, then a smooth stop)."""
    if kind == "helix":
        return paper_helix(state.t, limits.max_speed, limits.max_accel)
    if kind == "hover":
        return Hover(state.position, state.attitude[2])
    raise ValueError(f"unknown trajectory {kind!r} (choose {', '.join(INITIAL_TRAJECTORIES)})")


class FlightComputer:
    """`step(state)` once per received state, at the control rate of `gains`."""

    def __init__(
        self,
        vehicle: VehicleParams,
        gains: Gains,
        initial: str = "hover",
        volume: FlightVolume = DEFAULT_VOLUME,
        lockstep: bool = True,
    ):
        if initial not in INITIAL_TRAJECTORIES:
            raise ValueError(f"unknown trajectory {initial!r}")
        self.vehicle, self.gains, self.initial = vehicle, gains, initial
        self.volume, self.lockstep = volume, lockstep
        self.law = CascadedController(vehicle, gains)
        self.dt = self.law.dt
        self.references: ReferenceManager | None = None
        self.reference: Reference | None = None  # the last reference flown
        self.t: float | None = None  # the time of the last step

    @property
    def started(self) -> bool:
        return self.references is not None

    @property
    def mode(self) -> str:
        return "waiting" if self.references is None else self.references.mode

    def start(self, state: VehicleState) -> None:
        """Begin a flight at `state` on the initial trajectory; the control law reset there."""
        first = initial_trajectory(self.initial, state, self.vehicle.limits)
        self.references = ReferenceManager(
            first, self.vehicle.limits, self.volume, self.dt, self.lockstep
        )
        self.law.reset(state, first.sample(state.t))

    def resume(self, state: VehicleState) -> None:
        """Continue after a gap in the states: same reference, control law reset at `state`
        (its integrator and command filter cannot bridge lost time)."""
        assert self.references is not None
        self.law.reset(state, self.references.active.sample(state.t))

    def submit(self, kind: str, cmd, done: Done) -> None:
        """A decoded zenoh command (any thread); refused until the flight has started."""
        if self.references is None:
            done(False, "not flying yet: no state from the plant")
            return
        self.references.submit(kind, cmd, done)

    def step(self, state: VehicleState) -> ControlOutput:
        """One control period: reference at state.t, then the cascade of Fig. 2."""
        if self.references is None:
            self.start(state)
        ref = self.references.sample(state.t)  # type: ignore[union-attr]
        self.reference, self.t = ref, state.t
        return self.law.step(state, ref)

    def close(self) -> None:
        if self.references is not None:
            self.references.close()
