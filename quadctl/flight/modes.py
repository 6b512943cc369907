"""The flight's state machine, apart from the control law (as PX4's commander is): what
the vehicle is doing, what it may be asked to do, and what its motors do (SPEC §7).

    DISARMED ──arm──▶ IDLE ──takeoff / mission / command──▶ TAKEOFF ──airborne──▶ FLYING
       ▲               │                                                      │  │
       └─ 2 s ─ LANDED ◀── on the ground ── LANDING ◀── land / RTL done / ────┘  │
                                                        mission ends with LAND   │
    FLYING's mode: HOLD (also after a reposition), MISSION, OFFBOARD, POSCTL (a zenoh command
    or the initial trajectory), RTL; disarming is refused in the air.

Every request returns a `Verdict` (taken, or refused with the reason a ground station and
a zenoh sender are told) and, when taken, the plan the reference manager is to fly (a
`quadctl.flight.references` command), so every route — MAVLink command, mission, offboard
setpoint, zenoh — ends in the same place. `update` runs once per control step with the
vehicle's state and moves the machine on by itself: airborne after a takeoff, landed,
auto-disarmed, RTL's landing, a mission's end, an offboard stream that stopped. Modes are
reported in PX4's encoding (main, sub) because MAVSDK and QGroundControl decode a generic
autopilot's custom_mode that way. Pure: no I/O, no clock of its own; thread-safe.
"""

from __future__ import annotations

import collections
import enum
import threading
from dataclasses import dataclass

from quadctl.state import Vec3, VehicleState

AIRBORNE_M = 0.3  # above the ground: the vehicle has left it (takeoff done when also at alt)
ON_GROUND_M = 0.05  # within this of the ground and still: landed
STILL_MPS = 0.2
LANDED_AFTER_S = 0.3  # on the ground and still this long: landed
AUTO_DISARM_S = 2.0  # landed this long: disarmed
OFFBOARD_TIMEOUT_S = 0.5  # setpoints at under 2 Hz for this long: hold


class FlightState(enum.Enum):
    DISARMED = "disarmed"  # on the ground, motors off
    IDLE = "idle"  # armed on the ground, motors at idle
    TAKEOFF = "takeoff"  # leaving the ground
    FLYING = "flying"
    LANDING = "landing"
    LANDED = "landed"  # on the ground after a landing, motors at idle, about to disarm


class Mode(enum.Enum):
    """(main, sub) of PX4's custom_mode = main << 16 | sub << 24."""

    POSCTL = (3, 0)
    TAKEOFF = (4, 2)
    HOLD = (4, 3)
    MISSION = (4, 4)
    RTL = (4, 5)
    LAND = (4, 6)
    OFFBOARD = (6, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return main << 16 | sub << 24

    @classmethod
    def of(cls, main: int, sub: int) -> Mode | None:
        """The mode of DO_SET_MODE's (main, sub); AUTO without a sub mode is the mission
        (as PX4 takes it: MAVProxy's `mode 4`)."""
        if (main, sub) == (4, 0):
            return cls.MISSION
        for mode in cls:
            if mode.value == (main, sub) or (mode.value[0] == main and main in (3, 6)):
                return mode
        return None


class Motors(enum.Enum):
    OFF = "off"
    IDLE = "idle"
    FLY = "fly"


ON_THE_GROUND = (FlightState.DISARMED, FlightState.IDLE, FlightState.LANDED)


@dataclass(frozen=True)
class Verdict:
    ok: bool
    reason: str = ""
    plan: object | None = None  # what the reference manager is to fly now


def refused(reason: str) -> Verdict:
    return Verdict(False, reason)


# --- the plans the commander asks for (quadctl.flight.references plans them) ----------------


@dataclass(frozen=True)
class Takeoff:
    height: float  # m above the ground


@dataclass(frozen=True)
class Land:
    pass


@dataclass(frozen=True)
class Hold:
    pass


@dataclass(frozen=True)
class Goto:
    position: Vec3
    yaw: float | None = None  # None: keep the current yaw


@dataclass(frozen=True)
class ReturnHome:
    home: Vec3
    height: float  # climb to at least this height above the ground before returning


@dataclass(frozen=True)
class MissionPlan:
    """A mission of `quadctl.flight.mission` items, flown from `start` (an item index)."""

    items: tuple
    start: int = 0
    from_ground: bool = False


class Commander:
    """The state machine; `state`, `mode`, `motors` and `landed_state` describe it now.

    `armed` from the start is a vehicle already flying its initial trajectory (POSCTL),
    else it waits on the ground, disarmed."""

    def __init__(self, ground_z: float = 0.0, armed: bool = True):
        self.ground_z = ground_z
        self._lock = threading.RLock()
        self.state = FlightState.FLYING if armed else FlightState.DISARMED
        self.mode = Mode.POSCTL if armed else Mode.HOLD
        self.failsafe = False
        self.has_state = False
        self.mission: tuple = ()  # the uploaded mission items
        self.mission_current = 0
        self.takeoff_height = 2.5
        self.rtl_height = 5.0
        self.home: Vec3 | None = None
        self.notices: collections.deque[str] = collections.deque(maxlen=100)
        self._since: float | None = None  # when the current landing/landed condition began
        self._t = 0.0
        self._plan_done = False  # the plan of the current state has finished
        self._last_offboard: float | None = None
        self._offboard_setpoint: object | None = None
        self._after_plan: object | None = None  # what to do when the plan finishes

    # --- what it is --------------------------------------------------------------------

    @property
    def armed(self) -> bool:
        return self.state is not FlightState.DISARMED

    @property
    def motors(self) -> Motors:
        if self.state is FlightState.DISARMED:
            return Motors.OFF
        if self.state in (FlightState.IDLE, FlightState.LANDED):
            return Motors.IDLE
        return Motors.FLY

    @property
    def in_air(self) -> bool:
        return self.state not in ON_THE_GROUND

    @property
    def landed_state(self) -> str:
        """MAV_LANDED_STATE: on_ground, takeoff, in_air, landing."""
        return {
            FlightState.TAKEOFF: "takeoff",
            FlightState.FLYING: "in_air",
            FlightState.LANDING: "landing",
        }.get(self.state, "on_ground")

    def _can_fly(self) -> Verdict | None:
        if self.failsafe:
            return refused("failsafe: no state from the plant")
        if not self.has_state:
            return refused("no state from the plant yet")
        if not self.armed:
            return refused("not armed")
        return None

    def _fly(self, mode: Mode, plan: object, after: object | None = None) -> Verdict:
        """Fly `plan` in `mode`; from the ground through TAKEOFF."""
        if self.state in ON_THE_GROUND:
            self.state = FlightState.TAKEOFF
        elif self.state is not FlightState.TAKEOFF:
            self.state = FlightState.FLYING
        self.mode = mode
        self._plan_done = False
        self._after_plan = after
        if mode is not Mode.OFFBOARD:
            self._last_offboard = None
        return Verdict(True, plan=plan)

    # --- requests ----------------------------------------------------------------------

    def arm(self) -> Verdict:
        with self._lock:
            if self.failsafe:
                return refused("failsafe: no state from the plant")
            if not self.has_state:
                return refused("no state from the plant yet")
            if self.state is FlightState.DISARMED:
                self.state = FlightState.IDLE
            return Verdict(True)

    def disarm(self, force: bool = False) -> Verdict:
        with self._lock:
            if self.in_air and not force:
                return refused("in the air: land first (or force it)")
            self.state = FlightState.DISARMED
            return Verdict(True)

    def takeoff(self, height: float | None = None) -> Verdict:
        with self._lock:
            if (no := self._can_fly()) is not None:
                return no
            if self.in_air:
                return refused("already flying")
            height = self.takeoff_height if height is None else height
            return self._fly(Mode.TAKEOFF, Takeoff(height), after=Hold())

    def land(self) -> Verdict:
        with self._lock:
            if self.failsafe:
                return refused("failsafe: no state from the plant")
            if not self.in_air:
                return Verdict(True)  # on the ground already
            # Brake to rest first, then straight down: a descent planned from a moving
            # reference would carry its horizontal motion through the whole slow descent.
            self.state = FlightState.LANDING
            self.mode = Mode.LAND
            self._since = None
            self._plan_done, self._after_plan = False, Land()
            return Verdict(True, plan=Hold())

    def return_home(self) -> Verdict:
        with self._lock:
            if (no := self._can_fly()) is not None:
                return no
            if not self.in_air:
                return refused("on the ground")
            if self.home is None:
                return refused("no home position")
            return self._fly(Mode.RTL, ReturnHome(self.home, self.rtl_height), after=Land())

    def hold(self) -> Verdict:
        with self._lock:
            if (no := self._can_fly()) is not None:
                return no
            if not self.in_air:
                self.mode = Mode.HOLD  # selected for when it flies
                return Verdict(True)
            return self._fly(Mode.HOLD, Hold())

    def goto(self, position: Vec3, yaw: float | None = None) -> Verdict:
        with self._lock:
            if (no := self._can_fly()) is not None:
                return no
            if not self.in_air:
                return refused("on the ground: take off first")
            return self._fly(Mode.HOLD, Goto(position, yaw))

    def set_mission(self, items: tuple) -> Verdict:
        with self._lock:
            if self.mode is Mode.MISSION and self.in_air:
                return refused("a mission is being flown: hold first")
            self.mission, self.mission_current = tuple(items), 0
            return Verdict(True)

    def set_mission_current(self, index: int) -> Verdict:
        with self._lock:
            if not 0 <= index < max(1, len(self.mission)):
                return refused(f"no mission item {index}")
            self.mission_current = index
            if self.mode is Mode.MISSION and self.in_air:
                return self._fly(Mode.MISSION, MissionPlan(self.mission, index))
            return Verdict(True)

    def start_mission(self, first: int | None = None) -> Verdict:
        with self._lock:
            if (no := self._can_fly()) is not None:
                return no
            if not self.mission:
                return refused("no mission uploaded")
            if first is not None:
                self.mission_current = first
            if self.mission_current >= len(self.mission):
                self.mission_current = 0
            plan = MissionPlan(self.mission, self.mission_current, not self.in_air)
            last = self.mission[-1]
            after = {"land": Land(), "rtl": ReturnHome(self.home, self.rtl_height)}.get(
                last.kind, Hold()
            )
            return self._fly(Mode.MISSION, plan, after=after)

    def mission_progress(self, index: int) -> None:
        """The mission reached item `index`; the next is current (the end: past the last)."""
        with self._lock:
            self.mission_current = index + 1

    def offboard(self) -> Verdict:
        with self._lock:
            if (no := self._can_fly()) is not None:
                return no
            if self._offboard_setpoint is None or self._offboard_stale(self._t):
                return refused("no offboard setpoints are streaming: send some first")
            if not self.in_air:
                return refused("on the ground: take off first")
            self._fly(Mode.OFFBOARD, None)
            return Verdict(True, plan=self._offboard_setpoint)

    def offboard_setpoint(self, setpoint: object, t: float) -> Verdict:
        """A setpoint of the offboard stream (a setpoint command): flown in OFFBOARD, kept
        otherwise for when OFFBOARD is asked for."""
        with self._lock:
            self._offboard_setpoint, self._last_offboard = setpoint, t
            if self.mode is Mode.OFFBOARD and self.in_air and not self.failsafe:
                return Verdict(True, plan=setpoint)
            return Verdict(True)

    def _offboard_stale(self, t: float) -> bool:
        return self._last_offboard is None or t - self._last_offboard > OFFBOARD_TIMEOUT_S

    def command(self, kind: str) -> Verdict:
        """A zenoh command of `kind` (setpoint, waypoints, trajectory): flown in POSCTL."""
        with self._lock:
            if (no := self._can_fly()) is not None:
                return no
            return self._fly(Mode.POSCTL, None)

    def set_mode(self, mode: Mode) -> Verdict:
        """DO_SET_MODE (what MAVSDK's hold, start_mission and offboard send)."""
        return {
            Mode.HOLD: self.hold,
            Mode.MISSION: self.start_mission,
            Mode.OFFBOARD: self.offboard,
            Mode.LAND: self.land,
            Mode.RTL: self.return_home,
            Mode.TAKEOFF: self.takeoff,
            Mode.POSCTL: self.hold,
        }[mode]()

    # --- on its own --------------------------------------------------------------------

    def plan_finished(self) -> None:
        """The reference manager's current plan has reached its end."""
        with self._lock:
            self._plan_done = True

    def update(self, s: VehicleState) -> object | None:
        """One control step at the vehicle's state `s`: the machine moves on by itself; a
        plan to fly now, if that takes one (RTL's landing, a hold after a takeoff)."""
        with self._lock:
            self.has_state = True
            self._t = t = s.t
            if self.home is None:
                self.home = s.position
            height = s.position[2] - self.ground_z
            still = abs(s.velocity[2]) < STILL_MPS
            state = self.state
            if state is FlightState.TAKEOFF:
                if height > AIRBORNE_M and (self._plan_done or self.mode is not Mode.TAKEOFF):
                    self.state = FlightState.FLYING
                    if self.mode is Mode.TAKEOFF:
                        self.mode = Mode.HOLD
                        return self._after_plan_now()
            elif state is FlightState.FLYING:
                if self.mode is Mode.OFFBOARD and self._offboard_stale(t):
                    self.notices.append(
                        "offboard setpoints stopped (under 2 Hz for 0.5 s): holding"
                    )
                    return self._fly(Mode.HOLD, Hold()).plan
                if self._plan_done and self._after_plan is not None:
                    return self._after_plan_now()
            elif state is FlightState.LANDING:
                if self._plan_done and isinstance(self._after_plan, Land):
                    return self._after_plan_now()  # braked: now down
                if height < ON_GROUND_M and still:
                    if self._since is None:
                        self._since = t
                    elif t - self._since >= LANDED_AFTER_S:
                        self.state, self._since = FlightState.LANDED, t
                        self.notices.append("landed")
                else:
                    self._since = None
            elif state is FlightState.LANDED and t - self._since >= AUTO_DISARM_S:
                self.state = FlightState.DISARMED
                self.mode = Mode.HOLD
                self.notices.append(f"disarmed {AUTO_DISARM_S:g} s after landing")
            return None

    def _after_plan_now(self) -> object | None:
        after, self._after_plan = self._after_plan, None
        if isinstance(after, Land):
            self.state, self.mode, self._since = FlightState.LANDING, Mode.LAND, None
            return after
        if isinstance(after, Hold):
            self.mode = Mode.HOLD if self.mode is not Mode.TAKEOFF else self.mode
            return None  # the plan holds where it ended already
        if isinstance(after, ReturnHome):
            self.mode, self._after_plan, self._plan_done = Mode.RTL, Land(), False
        return after

    def set_failsafe(self, on: bool) -> None:
        with self._lock:
            self.failsafe = on
