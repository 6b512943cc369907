"""The controller daemon's pure core: measured states in, motor commands out.

`FlightComputer` owns the state estimate, the control law (SPEC §2), the reference source,
the flight's state machine (`quadctl.flight.modes.Commander`: armed or not, taking off,
landing, which mode) and the commands it has sent. `measure(state, f)` takes each new
state in time order (with its accelerometer reading f); `command(t)` gives the motor
command for plant time t: the newest estimate, predicted to t when t is later
(`quadctl.flight.predictor`), the reference at t and the cascade. In lockstep t is the
state's own time; in real time the daemon asks for the time its command will act (SPEC
§7). Everything advances by the elapsed time between the states and commands it is given.

The initial trajectory is anchored on the first state (helix: t0 = that state's time;
hover: hold that state's position and yaw). Requests — zenoh commands, and the ground
station's through `request` — go to the commander first, and what it takes to the one
`ReferenceManager`, which switches it in without a jump. The motors follow the commander:
off when disarmed, idle armed on the ground, the law in flight. No I/O: the daemon wires
transports to it, tests drive it directly.
"""

from __future__ import annotations

import collections
import struct
from dataclasses import dataclass, replace

import numpy as np

from quadctl.commands import DEFAULT_VOLUME, Event, FlightVolume, Notice
from quadctl.control.laws import BSMC, build_law
from quadctl.control.vectors import RECORD_IN_FRAME, entry_point
from quadctl.flight.estimator import (
    C_SIZE,
    M_ACCEL,
    M_BIAS,
    M_D,
    M_ESTIMATE,
    M_PACKED,
    M_SIZE,
    AccelerometerCheck,
    StateEstimator,
    accelerometer_acceleration,
    measure_step,
)
from quadctl.flight.modes import Commander, Motors, Verdict
from quadctl.flight.predictor import CommandHistory, StatePredictor
from quadctl.flight.references import Done, Flying, ReferenceManager
from quadctl.model.dynamics import state_vector
from quadctl.params import COMMAND_TIMEOUT_S, ESTIMATOR_SOURCES, Gains, LimitParams, VehicleParams
from quadctl.state import ZERO3, ControlOutput, Reference, Vec3, VehicleState, elapsed
from quadctl.trajectory import Hover, Trajectory, paper_helix

INITIAL_TRAJECTORIES = ("helix", "hover")
#: The translational disturbance seen by the accelerometer (beyond the model) is averaged
#: over this long before the predictor holds it over its horizon.
DISTURBANCE_TIME_CONSTANT_S = 0.05
_pack_measure = struct.Struct(f"<{M_PACKED}d").pack_into


@dataclass(frozen=True)
class EstimatorSettings:
    """`source`: where the estimator's acceleration comes from — the accelerometer, the
    model and the commanded thrust, or `auto` (the accelerometer, the model once the
    accelerometer is found absent or implausible). time_constant 0: no estimator, the
    control law sees the measurements as they are."""

    source: str = "auto"
    time_constant: float = 0.05

    def __post_init__(self) -> None:
        if self.source not in ESTIMATOR_SOURCES:
            raise ValueError(f"unknown estimator {self.source!r}")
        if self.time_constant < 0:
            raise ValueError("the estimator time constant must be >= 0")


def initial_trajectory(kind: str, state: VehicleState, limits: LimitParams) -> Trajectory:
    """The trajectory a flight starts on, anchored at its first state (the helix: the
    paper's 30 s from where the vehicle stands, then a smooth stop)."""
    if kind == "helix":
        return paper_helix(state.t, limits.max_speed, limits.max_accel, state.position)
    if kind == "hover":
        return Hover(state.position, state.attitude[2])
    raise ValueError(f"unknown trajectory {kind!r} (choose {', '.join(INITIAL_TRAJECTORIES)})")


class FlightComputer:
    """measure(state, f) per new state, command(t) per control step."""

    def __init__(
        self,
        vehicle: VehicleParams,
        gains: Gains,
        initial: str = "hover",
        volume: FlightVolume = DEFAULT_VOLUME,
        lockstep: bool = True,
        estimator: EstimatorSettings | None = None,
        on_ground: bool = False,
        law: str = BSMC,
    ):
        if initial not in INITIAL_TRAJECTORIES:
            raise ValueError(f"unknown trajectory {initial!r}")
        self.vehicle, self.gains, self.initial = vehicle, gains, initial
        self.volume, self.lockstep = volume, lockstep
        self.law_name = law  # gains: that law's (`quadctl.control.laws`)
        self.law = build_law(law, vehicle, gains)
        self.dt = self.law.dt
        self.history = CommandHistory()
        self.predictor = StatePredictor(vehicle, self.dt)
        self._model = self.predictor.model  # the same equations, for the model acceleration
        settings = estimator or EstimatorSettings(time_constant=0.0)
        self.estimator_source = settings.source
        self.estimator = (
            StateEstimator(self.dt, settings.time_constant) if settings.time_constant > 0 else None
        )
        self.check = (
            AccelerometerCheck(vehicle.gravity, settings.time_constant)
            if settings.source == "auto"
            else None
        )
        self.notices: collections.deque[tuple[str, str]] = collections.deque(maxlen=100)
        self.references: ReferenceManager | None = None
        self.plan_check = None  # the fleet's separation check of every plan (see references)
        self.reference: Reference | None = None  # the last reference flown
        self.estimate: VehicleState | None = None  # at the newest measurement
        self.seen: VehicleState | None = None  # what the law was given at the last command
        self.t: float | None = None  # the time of the last command
        self.disturbance: Vec3 = ZERO3  # translational, m/s², beyond the model
        # the previous measurement and the world acceleration its accelerometer gave
        self._last: tuple[VehicleState, Vec3] | None = None
        self.commander = Commander(vehicle.ground.height, armed=not on_ground)
        self._cruise: float | None = None  # DO_CHANGE_SPEED; None: the speed limit
        self.events: collections.deque[dict] = collections.deque(maxlen=1000)
        self._flying = False  # the law ran at the last command
        self._idle = (vehicle.motors.idle_speed,) * 4
        # measure_step's frame and constants (`_measure_compiled`)
        self._frame = np.zeros(M_SIZE)
        self._frame_buffer = memoryview(self._frame)
        self._constants = np.array(
            [vehicle.gravity, self.dt, settings.time_constant, DISTURBANCE_TIME_CONSTANT_S]
        )
        self._no_check = np.zeros(C_SIZE)
        self._measure_step = entry_point(measure_step)
        self._plan_kind: str | None = None  # the commander's plan switched in, flying
        self._awaited: str | None = None  # the commander's plan waiting to switch in

    @property
    def started(self) -> bool:
        return self.references is not None

    @property
    def limits(self) -> LimitParams:
        return self.vehicle.limits

    def set_limits(self, limits: LimitParams) -> None:
        """Speed and acceleration limits of the next plans."""
        self.vehicle = replace(self.vehicle, limits=limits)
        if self.references is not None:
            self.references.limits = limits

    @property
    def cruise(self) -> float:
        """The speed of gotos, RTL and missions (DO_CHANGE_SPEED; at most the limit)."""
        return min(self._cruise or self.limits.max_speed, self.limits.max_speed)

    @cruise.setter
    def cruise(self, value: float | None) -> None:
        self._cruise = value

    def set_gains(self, gains: Gains) -> None:
        """New gains from the next step on, bumplessly (`CascadedController.set_gains`);
        the paper's law only (ValueError for another: its gains are its TOML's)."""
        if self.law_name != BSMC:
            raise ValueError(f"the {self.law_name} law flies the gains of its TOML file")
        if self.seen is not None and self.reference is not None:
            self.law.set_gains(gains, self.seen, self.reference)
        else:
            self.law = build_law(BSMC, self.vehicle, gains)
        self.gains = gains

    @property
    def mode(self) -> str:
        """What the reference flies (helix, hover, takeoff, mission, ...)."""
        return "waiting" if self.references is None else self.references.mode

    def start(self, state: VehicleState) -> None:
        """Begin a flight at `state` on the initial trajectory; the control law reset there."""
        first = initial_trajectory(self.initial, state, self.vehicle.limits)
        self.references = ReferenceManager(
            first, self.vehicle.limits, self.volume, self.dt, self.lockstep
        )
        self.references.plan_check = self.plan_check
        self._sync_flying()
        self.history.clear()
        self._reset_at(state, first.sample(state.t))

    def resume(self, state: VehicleState) -> None:
        """Continue after a gap in the states: same reference, estimate and control law
        reset at `state` (the integrator and the filters cannot bridge lost time). A plant
        that got no command for `COMMAND_TIMEOUT_S` has turned the motors off: so does the
        command history the prediction runs on."""
        assert self.references is not None
        last = self.history.last_time
        if last is not None and state.t - last > COMMAND_TIMEOUT_S:
            self.history.add(last + COMMAND_TIMEOUT_S, (0.0, 0.0, 0.0, 0.0))
        self._reset_at(state, self.references.active.sample(state.t))

    def _reset_at(self, state: VehicleState, ref: Reference) -> None:
        self.law.reset(state, ref)
        self._restart_estimate(state)
        if self.check is not None:
            self.check.reset()

    def _restart_estimate(self, state: VehicleState) -> None:
        """The estimate starts again at `state`, with no memory of the states before."""
        if self.estimator is not None:
            self.estimator.reset(state)
        self._last = None
        self.estimate = None
        self.disturbance = ZERO3

    def submit(self, kind: str, cmd, done: Done, route: str = "zenoh") -> None:
        """A decoded zenoh command (any thread), if the commander takes it (armed, no
        failsafe): flown in POSCTL."""
        if self.references is None:
            done(False, "not flying yet: no state from the plant")
            return
        verdict = self.commander.command(kind)
        if not verdict.ok:
            done(False, verdict.reason)
            return
        self._plan_kind = self._awaited = None
        self.references.submit(kind, cmd, done, route)

    def request(self, verdict: Verdict, kind: str, route: str = "mavlink") -> Verdict:
        """The commander's answer to a request (`verdict`); its plan, if any, is flown."""
        if verdict.ok and verdict.plan is not None:
            self._fly(verdict.plan, kind, route)
        return verdict

    def _fly(self, plan: object, kind: str, route: str) -> None:
        if self.references is None:
            return
        self._awaited, self._plan_kind = kind, None
        self._sync_flying()

        def done(ok: bool, error: str | None) -> None:
            if not ok and error and error != "superseded by a newer command":
                self.notices.append((Notice.PLAN, f"{kind} refused: {error}"))

        self.references.submit(kind, plan, done, route)

    def _sync_flying(self) -> None:
        """What plans need to know now: the ground, the cruise speed, the takeoff height."""
        self.references.flying = Flying(
            self.vehicle.ground.height, self._cruise, self.commander.takeoff_height
        )

    # --- the state ------------------------------------------------------------------------

    def measure(self, state: VehicleState, specific_force: Vec3 = ZERO3) -> VehicleState:
        """A new measured state (later than any before) and its accelerometer reading
        (body FLU, m/s²): the estimate at state.t."""
        if self.references is None:
            self.start(state)
        last = self._last
        trusted = self.estimator_source != "model"
        if last is not None and trusted and self.estimator is not None and specific_force != ZERO3:
            return self._measure_compiled(state, specific_force, last)
        return self._measure_steps(state, specific_force, last, trusted)

    def _measure_steps(
        self,
        state: VehicleState,
        specific_force: Vec3,
        last: tuple[VehicleState, Vec3] | None,
        trusted: bool,
    ) -> VehicleState:
        """`measure` step by step: any state (the first, an accelerometer reading zero or
        not trusted, no estimator)."""
        accel = (
            accelerometer_acceleration(state.attitude, specific_force, self.vehicle.gravity)
            if trusted
            else ZERO3
        )
        self._last = (state, accel)
        if (
            self.check is not None
            and last is not None
            and self._check_fails(state, specific_force, last[0])
        ):
            self._fall_back(state)
            return self.measure(state, specific_force)
        estimator = self.estimator
        if estimator is None:
            estimate = state
        elif last is None:
            estimate = estimator.step(state, ZERO3)
        elif trusted:  # from the previous measurement on, with its accelerometer's
            estimate = estimator.step(state, last[1])
        else:
            estimate = estimator.step(state, self._model_acceleration(self.estimate, last[0].t))
        if not self.lockstep and last is not None and trusted:
            self._estimate_disturbance(estimate, accel, last[0].t)
        self.estimate = estimate
        return estimate

    def _measure_compiled(
        self, state: VehicleState, force: Vec3, last: tuple[VehicleState, Vec3]
    ) -> VehicleState:
        """`measure` for the usual state — an estimator, the accelerometer trusted and
        reading, a state before — in one kernel call (`measure_step`): the same steps."""
        t_last = last[0].t
        check = self.check
        frame = self._frame
        _pack_measure(self._frame_buffer, 0, state.t, *state.position, *state.velocity,
                      *state.attitude, *state.rates, *force, *last[1],
                      *self.history.at(t_last), t_last, 0.0 if check is None else 1.0,
                      0.0 if self.lockstep else 1.0, *self.disturbance)  # fmt: skip
        self._measure_step(
            frame,
            self._constants,
            self.estimator.state_array,
            self._no_check if check is None else check.state_array,
            self._model.P,
        )
        o = frame.tolist()
        self._last = (state, (o[M_ACCEL], o[M_ACCEL + 1], o[M_ACCEL + 2]))
        if o[M_BIAS] >= 0.0:
            reason = check.implausible(o[M_BIAS])
            self.notices.append(
                ("estimator", f"at t = {state.t:.3f} s {reason}; estimating with the model instead")
            )
            self._fall_back(state)
            return self.measure(state, force)
        e = M_ESTIMATE
        self.estimate = VehicleState(
            state.t, (o[e], o[e + 1], o[e + 2]), (o[e + 3], o[e + 4], o[e + 5]),
            state.attitude, state.rates,
        )  # fmt: skip
        if not self.lockstep:
            self.disturbance = (o[M_D], o[M_D + 1], o[M_D + 2])
        return self.estimate

    def _wrench_at(self, t: float) -> tuple[float, float, float, float, float]:
        """The wrench of the command in force at t (clipped as the plant clips it)."""
        return self._model.wrench_of(self.history.at(t))

    def _model_acceleration(self, state: VehicleState, t: float) -> Vec3:
        """v̇ of eqs. (1c)–(1d) at `state` under the command in force at t, no disturbance."""
        return self._model.acceleration(state_vector(state), self.history.at(t))

    def _check_fails(self, state: VehicleState, force: Vec3, previous: VehicleState) -> bool:
        """The accelerometer check at this state (the thrust since `previous` counts when it
        reads zero; the estimator's innovation when there is one). Said once when it fails."""
        check = self.check
        thrust = None
        if force == ZERO3:
            thrust = self._wrench_at(previous.t)[0] / self.vehicle.mass
        reason = check.reads_zero(thrust)
        if reason is None and self.estimator is not None:
            reason = check.consistent(state.t, self.estimator.innovation)
        if reason is None:
            return False
        self.notices.append(
            ("estimator", f"at t = {state.t:.3f} s {reason}; estimating with the model instead")
        )
        return True

    def _fall_back(self, state: VehicleState) -> None:
        """From now on the model, not the accelerometer, carries the estimate and the
        prediction: the estimate and the disturbance learnt from it start again here."""
        self.check = None
        self.estimator_source = "model"
        self._restart_estimate(state)

    def _estimate_disturbance(self, estimate: VehicleState, measured: Vec3, t_last: float) -> None:
        """What the accelerometer measures (`measured`, world frame) beyond the model,
        low-passed over the elapsed time (real time only: the predictor holds it over its
        horizon)."""
        model = self._model_acceleration(estimate, t_last)
        k = min(1.0, elapsed(estimate.t, t_last, self.dt) / DISTURBANCE_TIME_CONSTANT_S)
        d = self.disturbance
        self.disturbance = (
            d[0] + k * (measured[0] - model[0] - d[0]),
            d[1] + k * (measured[1] - model[1] - d[1]),
            d[2] + k * (measured[2] - model[2] - d[2]),
        )

    # --- the command ------------------------------------------------------------------------

    def command(self, t: float) -> ControlOutput:
        """The motor command acting from plant time t (≥ the newest measurement): the
        estimate predicted to t, the reference at t, then the cascade of Fig. 2."""
        assert self.references is not None and self.estimate is not None
        state = self.estimate
        if t - state.t > 0.5e-6:
            state = self.predictor.predict(state, t, self.history, self.disturbance)
        commander = self.commander
        plan = commander.update(state)
        if plan is not None:
            self._fly(plan, type(plan).__name__.lower(), "commander")
        while commander.notices:
            self.notices.append((Notice.FLIGHT, commander.notices.popleft()))
        ref = self.references.sample(t)
        if self.references.events:
            self._take_events()
        self.reference, self.t, self.seen = ref, t, state
        motors = commander.motors
        if motors is Motors.FLY:
            if not self._flying:  # leaving the ground: the law starts here
                self.law.reset(state, ref)
                self._flying = True
            out = self.law.step(state, ref)
        else:
            self._flying = False
            omega = self._idle if motors is Motors.IDLE else (0.0, 0.0, 0.0, 0.0)
            out = ControlOutput(omega, 0.0, ZERO3, state.attitude, False)
        self.history.add(t, out.omega)
        return out

    def _take_events(self) -> None:
        """The reference manager's events: a plan of the commander switched in or done, a
        mission item reached; all kept in `events` for the daemon to publish."""
        events = self.references.events
        while events:
            event = events.popleft()
            kind = event["event"]
            if kind == Event.ACCEPTED and event.get("kind") == self._awaited:
                self._plan_kind, self._awaited = self._awaited, None
            elif kind == Event.TRAJECTORY_FINISHED and self._plan_kind is not None:
                self._plan_kind = None
                self.commander.plan_finished()
            elif kind == Event.MISSION_ITEM_REACHED:
                self.commander.mission_progress(event["index"])
            self.events.append(event)

    def record_row(self) -> np.ndarray | None:
        """The record's row of the last command (`quadctl.record.COLUMNS`) read from the
        law's frame when the law computed it (the state it was given, the reference, its
        output: `Recorder.append`'s values); None when it did not (idle or off)."""
        if not self._flying:
            return None
        return self.law.frame.array.take(RECORD_IN_FRAME)

    @property
    def law_running(self) -> bool:
        """The control law computed the last command (in flight, not idle or off)."""
        return self._flying

    def horizon(self) -> float:
        """How far the last command was predicted ahead of the newest state, s."""
        if self.t is None or self.estimate is None:
            return 0.0
        return max(0.0, self.t - self.estimate.t)

    def close(self) -> None:
        if self.references is not None:
            self.references.close()
