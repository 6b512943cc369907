"""The ground station's side of the controller (SPEC §7): MAVLink commands, missions,
parameters and offboard setpoints in, ACKs and telemetry out, every request through the
flight computer's commander (`quadctl.flight.modes`) to the one reference manager.

`GcsServer.handle(fc, msg, t, now)` takes one message from the GCS link (`fc`: the flight
computer now, `t`: simulated time, `now`: wall time) and returns the frames to send back;
`tick(fc, t, now)` the periodic telemetry that is due. No sockets here.

Commands (COMMAND_LONG and COMMAND_INT): COMPONENT_ARM_DISARM (400), NAV_TAKEOFF (22,
height above home in param7; NaN: MIS_TAKEOFF_ALT), NAV_LAND (21), NAV_RETURN_TO_LAUNCH
(20), DO_REPOSITION (192), DO_SET_MODE (176, PX4's numbers), MISSION_START (300),
DO_SET_MISSION_CURRENT (224), DO_CHANGE_SPEED (178), SET_MESSAGE_INTERVAL (511),
REQUEST_MESSAGE (512), REQUEST_AUTOPILOT_CAPABILITIES (520), GET_HOME_POSITION (410);
anything else is UNSUPPORTED. A refusal is DENIED with a STATUSTEXT giving the
commander's reason. A command repeated (MAVSDK resends one it has no ACK for, raising
`confirmation`) within `REPEAT_S` gets the same ACK again and no second effect.
"""

from __future__ import annotations

import math

from bridge import mavlink as wire
from bridge.frames import Home, LocalTangentPlane, geodetic_to_enu
from quadctl.commands import Event, FlightVolume, SchemaError
from quadctl.flight.gcs import offboard, telemetry
from quadctl.flight.gcs.missions import RELATIVE_FRAMES, MissionError, MissionServer, to_item
from quadctl.flight.gcs.params import NAME_LEN, PARAMETERS, ParameterStore
from quadctl.flight.modes import Mode

m2 = wire.mavlink2
REPEAT_S = 3.0
ACCEPTED, DENIED = m2.MAV_RESULT_ACCEPTED, m2.MAV_RESULT_DENIED
UNSUPPORTED = m2.MAV_RESULT_UNSUPPORTED
FORCE_DISARM = 21196  # param2 of COMPONENT_ARM_DISARM: even in the air
#: message id → default interval (simulated s) of the periodic telemetry
INTERVALS = {
    m2.MAVLINK_MSG_ID_ATTITUDE: 0.04,
    m2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.04,
    m2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.04,
    m2.MAVLINK_MSG_ID_GPS_RAW_INT: 0.2,
    m2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 0.5,
    m2.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    m2.MAVLINK_MSG_ID_HOME_POSITION: 2.0,
}
#: the three encode_telemetry packs at once, in its order
_KINEMATICS = (
    m2.MAVLINK_MSG_ID_ATTITUDE,
    m2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    m2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
)
ON_REQUEST = {
    m2.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    *INTERVALS,
}


class GcsServer:
    """One GCS link's services: commands, missions, parameters, offboard, telemetry."""

    def __init__(
        self,
        mav,
        system: int,
        ltp: LocalTangentPlane,
        volume: FlightVolume,
        params: ParameterStore | None = None,
    ):
        self.mav, self.system, self.ltp, self.volume = mav, system, ltp, volume
        self.home: Home = ltp.home
        self.params = params or ParameterStore()
        self.missions = MissionServer(mav, system)
        self.intervals = dict(INTERVALS)
        self._due = dict.fromkeys(INTERVALS, 0.0)
        self.next_due = 0.0  # simulated time the next periodic message is due
        self._last: tuple[tuple, list[bytes], float] | None = None  # the last command, its ACK
        self._offboard: object | None = None  # the last offboard setpoint flown
        self._shown_mission: tuple[int, int] | None = None
        self.commands = 0
        self.unsupported: dict[int, int] = {}  # command id → times asked
        self.ignored = 0

    # --- in ------------------------------------------------------------------------------

    def handle(self, fc, msg, t: float, now: float) -> list[bytes]:
        kind = msg.get_type()
        target = getattr(msg, "target_system", self.system)
        if target not in (0, self.system):
            return []
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            return self._command(fc, msg, now)
        if kind.startswith("MISSION_") and kind != "MISSION_SET_CURRENT":
            return self.missions.handle(msg, now, lambda raws: self._accept_mission(fc, raws))
        if kind == "MISSION_SET_CURRENT":
            verdict = fc.request(fc.commander.set_mission_current(msg.seq), "mission")
            return [self._mission_current(fc)] if verdict.ok else self._say(verdict.reason)
        if kind == "PARAM_REQUEST_LIST":
            return [self._param_value(fc, i) for i in range(len(PARAMETERS))]
        if kind == "PARAM_REQUEST_READ":
            index = msg.param_index
            if index < 0:
                index = next((i for i, p in enumerate(PARAMETERS) if p.name == msg.param_id), -1)
            return [self._param_value(fc, index)] if 0 <= index < len(PARAMETERS) else []
        if kind == "PARAM_SET":
            return self._param_set(fc, msg)
        if kind in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
            return self._offboard_setpoint(fc, msg, t)
        if kind == "TIMESYNC" and msg.tc1 == 0:
            return [wire.encode_timesync(self.mav, max(1, round(t * 1e9)), msg.ts1)]
        self.ignored += 1  # heartbeats of the GCS, and what there is no use for here
        return []

    def _command(self, fc, msg, now: float) -> list[bytes]:
        is_int = msg.get_type() == "COMMAND_INT"
        params = (msg.param1, msg.param2, msg.param3, msg.param4)
        where = (msg.x, msg.y, msg.z, msg.frame) if is_int else (msg.param5, msg.param6, msg.param7)
        key = (msg.command, is_int, *params, *where)
        last = self._last
        if last is not None and _same(last[0], key) and now - last[2] < REPEAT_S:
            return last[1]  # a resend: the same answer, no second effect
        self.commands += 1
        result, extra = self._execute(fc, msg, is_int)
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        frames = [telemetry.command_ack(self.mav, msg.command, result, target), *extra]
        self._last = (key, frames, now)
        return frames

    def _execute(self, fc, msg, is_int: bool) -> tuple[int, list[bytes]]:
        c, cmd = fc.commander, msg.command
        if cmd == m2.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 >= 0.5:
                return self._verdict(fc.request(c.arm(), "arm"))
            return self._verdict(fc.request(c.disarm(force=msg.param2 == FORCE_DISARM), "disarm"))
        if cmd == m2.MAV_CMD_NAV_TAKEOFF:
            height = msg.z if is_int else msg.param7
            if is_int and msg.frame in (m2.MAV_FRAME_GLOBAL, m2.MAV_FRAME_GLOBAL_INT):
                height -= self.home.alt_m + _home_enu(fc)[2]
            ok = math.isfinite(height) and height > 0.0
            return self._verdict(fc.request(c.takeoff(height if ok else None), "takeoff"))
        if cmd == m2.MAV_CMD_NAV_LAND:
            return self._verdict(fc.request(c.land(), "land"))
        if cmd == m2.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._verdict(fc.request(c.return_home(), "rtl"))
        if cmd == m2.MAV_CMD_DO_REPOSITION:
            return self._reposition(fc, msg, is_int)
        if cmd == m2.MAV_CMD_DO_SET_MODE:
            if not int(msg.param1) & m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return self._denied("only custom modes (PX4's numbers) can be set")
            mode = Mode.of(int(msg.param2), int(msg.param3))
            if mode is None:
                return self._denied(f"mode {int(msg.param2)}.{int(msg.param3)} is not flown here")
            return self._verdict(fc.request(c.set_mode(mode), mode.name.lower()))
        if cmd == m2.MAV_CMD_MISSION_START:
            first = int(msg.param1) if msg.param1 >= 0 and math.isfinite(msg.param1) else None
            return self._verdict(fc.request(c.start_mission(first), "mission"))
        if cmd == m2.MAV_CMD_DO_SET_MISSION_CURRENT:
            verdict = fc.request(c.set_mission_current(int(msg.param1)), "mission")
            result, extra = self._verdict(verdict)
            return result, [*extra, self._mission_current(fc)]
        if cmd == m2.MAV_CMD_DO_CHANGE_SPEED:
            if not (math.isfinite(msg.param2) and msg.param2 > 0.0):
                return ACCEPTED, []  # -1: no change
            fc.cruise = msg.param2
            return ACCEPTED, []
        if cmd == m2.MAV_CMD_SET_MESSAGE_INTERVAL:
            ident, interval = int(msg.param1), msg.param2
            if ident not in self.intervals:
                return UNSUPPORTED, []
            self.intervals[ident] = (
                INTERVALS[ident] if interval == 0 else math.inf if interval < 0 else interval * 1e-6
            )
            self._due[ident] = 0.0
            self.next_due = 0.0
            return ACCEPTED, []
        if cmd in (m2.MAV_CMD_REQUEST_MESSAGE, m2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            ident = (
                m2.MAVLINK_MSG_ID_AUTOPILOT_VERSION
                if cmd == m2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
                else int(msg.param1)
            )
            if ident not in ON_REQUEST:
                return DENIED, []
            return ACCEPTED, self._message(fc, ident)
        if cmd == m2.MAV_CMD_GET_HOME_POSITION:
            return ACCEPTED, self._message(fc, m2.MAVLINK_MSG_ID_HOME_POSITION)
        self.unsupported[cmd] = self.unsupported.get(cmd, 0) + 1
        return UNSUPPORTED, []

    def _reposition(self, fc, msg, is_int: bool) -> tuple[int, list[bytes]]:
        c = fc.commander
        ref = fc.reference.position if fc.reference is not None else (0.0, 0.0, 0.0)
        if is_int:
            lat, lon, alt = msg.x * 1e-7, msg.y * 1e-7, msg.z
            relative = msg.frame in RELATIVE_FRAMES
            no_place = msg.x == 0 and msg.y == 0
        else:
            lat, lon, alt, relative = msg.param5, msg.param6, msg.param7, False
            no_place = not (math.isfinite(lat) and math.isfinite(lon))
        home_alt = self.home.alt_m + _home_enu(fc)[2]
        if math.isfinite(alt):
            alt = alt + home_alt if relative else alt
        else:
            alt = self.home.alt_m + ref[2]
        if no_place:
            lat, lon, _ = self.ltp.to_geodetic(*ref)
        position = geodetic_to_enu(lat, lon, alt, self.home)
        if not self.volume.contains(position):
            where = ", ".join(f"{v:.1f}" for v in position)
            return self._denied(f"reposition to [{where}] leaves the flight volume")
        yaw = math.pi / 2 - math.radians(msg.param4) if math.isfinite(msg.param4) else None
        return self._verdict(fc.request(c.goto(position, yaw), "goto"))

    def _verdict(self, verdict) -> tuple[int, list[bytes]]:
        return (ACCEPTED, []) if verdict.ok else self._denied(verdict.reason)

    def _denied(self, reason: str) -> tuple[int, list[bytes]]:
        return DENIED, self._say(reason)

    def _accept_mission(self, fc, raws) -> MissionError | None:
        home_enu = _home_enu(fc)
        try:
            items = tuple(to_item(r, self.home, home_enu, self.volume) for r in raws)
        except MissionError as exc:
            return exc
        verdict = fc.commander.set_mission(items)
        return None if verdict.ok else MissionError(verdict.reason)

    def _param_value(self, fc, index: int) -> bytes:
        p = PARAMETERS[index]
        name = p.name.encode().ljust(NAME_LEN, b"\0")
        msg = m2.MAVLink_param_value_message(
            name, p.get(fc), m2.MAV_PARAM_TYPE_REAL32, len(PARAMETERS), index
        )
        return wire.pack_frame(self.mav, msg)

    def _param_set(self, fc, msg) -> list[bytes]:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        name = name.rstrip("\0")
        index = next((i for i, p in enumerate(PARAMETERS) if p.name == name), None)
        if index is None:
            return self._say(f"{name}: no such parameter")
        error = self.params.set(fc, name, float(msg.param_value))
        frames = [self._param_value(fc, index)]  # the value in force: new, or the old one
        return frames + (self._say(error) if error else [])

    def _offboard_setpoint(self, fc, msg, t: float) -> list[bytes]:
        if fc.reference is None:
            return []
        home_enu = _home_enu(fc)
        try:
            sp = offboard.setpoint(
                msg, fc.reference.position, fc.reference.yaw, self.home, home_enu, self.volume
            )
        except SchemaError as exc:
            return self._say(f"offboard setpoint refused: {exc}")
        verdict = fc.commander.offboard_setpoint(sp, t)
        if verdict.plan is not None and verdict.plan != self._offboard:
            self._offboard = verdict.plan
            fc.request(verdict, "offboard")
        return []

    # --- out -----------------------------------------------------------------------------

    def tick(self, fc, t: float, state) -> list[bytes]:
        """The periodic telemetry due at simulated time t (`state`: what to report)."""
        if t < self.next_due:
            return []
        due = [ident for ident, at in self._due.items() if t >= at]
        for ident in due:
            self._due[ident] = t + self.intervals[ident]
        self.next_due = min(self._due.values())
        frames = []
        if any(i in _KINEMATICS for i in due):
            packed = wire.encode_telemetry(self.mav, self.ltp, state)
            kinematics = dict(zip(_KINEMATICS, packed, strict=True))
            frames += [kinematics[i] for i in due if i in kinematics]
        for ident in due:
            if ident not in _KINEMATICS:
                frames += self._message(fc, ident, state)
        return frames

    def _message(self, fc, ident: int, state=None) -> list[bytes]:
        """One message `ident` now (on request, or due)."""
        state = state or fc.seen or fc.estimate
        c, mav = fc.commander, self.mav
        if ident == m2.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return [telemetry.autopilot_version(mav, self.system)]
        if ident == m2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return [telemetry.extended_sys_state(mav, c.landed_state)]
        if ident == m2.MAVLINK_MSG_ID_MISSION_CURRENT:
            return [self._mission_current(fc)]
        if ident == m2.MAVLINK_MSG_ID_HOME_POSITION:
            return [] if c.home is None else [telemetry.home_position(mav, self.ltp, c.home)]
        if state is None:
            return []
        if ident == m2.MAVLINK_MSG_ID_GPS_RAW_INT:
            return [telemetry.gps_raw_int(mav, self.ltp, state)]
        frames = wire.encode_telemetry(mav, self.ltp, state)
        return [frames[_KINEMATICS.index(ident)]]

    def _mission_current(self, fc) -> bytes:
        c = fc.commander
        return telemetry.mission_current(self.mav, c.mission_current, len(c.mission))

    def on_event(self, fc, event: dict) -> list[bytes]:
        """A flight event (the reference manager's) a GCS should hear of."""
        if event["event"] == Event.MISSION_ITEM_REACHED:
            return [
                telemetry.mission_item_reached(self.mav, event["index"]),
                self._mission_current(fc),
            ]
        return []

    def statustext(self, text: str, severity: str = "info") -> list[bytes]:
        return telemetry.statustext(self.mav, text, severity)

    def _say(self, text: str) -> list[bytes]:
        return telemetry.statustext(self.mav, text, "warning")


def _home_enu(fc):
    """The vehicle's home in the world frame (where it first stood; the origin before)."""
    return fc.commander.home or (0.0, 0.0, 0.0)


def _same(a: tuple, b: tuple) -> bool:
    """Two command keys alike (NaN equal to NaN: a resent command's NaNs are the same)."""
    return len(a) == len(b) and all(
        x == y or (isinstance(x, float) and isinstance(y, float) and x != x and y != y)
        for x, y in zip(a, b, strict=True)
    )
