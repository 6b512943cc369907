"""The mission microservice (SPEC §7): upload, download, clear and set current, in the INT
variant for mission_type 0 (the plan), and MISSION_ITEM_INT ↔ `MissionItem`.

- Upload: MISSION_COUNT, then the vehicle asks for each item (MISSION_REQUEST_INT, asked
  again after `RETRY_S`, given up after `RETRIES`), the GCS answers MISSION_ITEM_INT
  (MISSION_ITEM, with float degrees, is taken too), and once the last has come the whole
  mission is checked: every position inside the flight volume, every item one that can be
  flown. MISSION_ACK ACCEPTED makes it the mission; DENIED (or UNSUPPORTED) with a
  STATUSTEXT saying which item and why keeps the old one.
- Download: MISSION_REQUEST_LIST → MISSION_COUNT → each requested item as it came.
- MISSION_CLEAR_ALL; MISSION_SET_CURRENT → MISSION_CURRENT.
- Items: NAV_WAYPOINT (hold time, acceptance radius, yaw), NAV_TAKEOFF, NAV_LAND,
  NAV_RETURN_TO_LAUNCH, DO_CHANGE_SPEED, in GLOBAL(_INT), GLOBAL_RELATIVE_ALT(_INT)
  (relative to home) and LOCAL_NED frames.

`MissionServer` keeps the protocol's state; it is given messages and returns the frames to
send. The commander (`quadctl.flight.modes`) holds the mission that is flown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from bridge import mavlink as wire
from bridge.frames import Home, geodetic_to_enu
from quadctl.commands import FlightVolume, SchemaError
from quadctl.flight.gcs import telemetry
from quadctl.flight.mission import MissionItem

m2 = wire.mavlink2
RETRY_S = 0.25
RETRIES = 8
MAX_ITEMS = 1000
GLOBAL_FRAMES = {m2.MAV_FRAME_GLOBAL, m2.MAV_FRAME_GLOBAL_INT}
RELATIVE_FRAMES = {m2.MAV_FRAME_GLOBAL_RELATIVE_ALT, m2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
COMMANDS = {
    m2.MAV_CMD_NAV_WAYPOINT: "waypoint",
    m2.MAV_CMD_NAV_TAKEOFF: "takeoff",
    m2.MAV_CMD_NAV_LAND: "land",
    m2.MAV_CMD_NAV_RETURN_TO_LAUNCH: "rtl",
    m2.MAV_CMD_DO_CHANGE_SPEED: "speed",
}


class MissionError(ValueError):
    """An item that cannot be flown; `result` is the MAV_MISSION_RESULT to answer with."""

    def __init__(self, text: str, result: int = m2.MAV_MISSION_DENIED):
        super().__init__(text)
        self.result = result


@dataclass(frozen=True)
class RawItem:
    """A mission item as it came on the wire (kept for download): x, y as degE7 for the
    global frames, metres for LOCAL_NED."""

    seq: int
    frame: int
    command: int
    params: tuple[float, float, float, float]
    x: float
    y: float
    z: float
    autocontinue: int = 1


def raw_item(msg) -> RawItem:
    """A RawItem of MISSION_ITEM_INT or MISSION_ITEM (float degrees, local metres)."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":
        if msg.frame in GLOBAL_FRAMES | RELATIVE_FRAMES:
            x, y = round(x * 1e7), round(y * 1e7)
    elif msg.frame == m2.MAV_FRAME_LOCAL_NED:
        x, y = x * 1e-4, y * 1e-4  # MISSION_ITEM_INT: local metres × 10⁴
    params = (msg.param1, msg.param2, msg.param3, msg.param4)
    return RawItem(msg.seq, msg.frame, msg.command, params, x, y, msg.z, msg.autocontinue)


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def to_item(raw: RawItem, home: Home, home_enu, volume: FlightVolume) -> MissionItem:
    """The world-frame item of `raw` (SPEC §1: ENU around `home`); MissionError if it
    cannot be flown inside `volume`. `home_enu` is the vehicle's home in that frame (what
    relative altitudes are relative to)."""
    kind = COMMANDS.get(raw.command)
    where = f"mission item {raw.seq}"
    if kind is None:
        raise MissionError(
            f"{where}: command {raw.command} is not supported", m2.MAV_MISSION_UNSUPPORTED
        )
    if kind == "speed":
        speed = raw.params[1]
        if not (math.isfinite(speed) and speed > 0.0):
            raise MissionError(f"{where}: a speed change needs a speed > 0 in param2")
        return MissionItem("speed", speed=speed)
    if kind == "rtl":
        return MissionItem("rtl")
    here = raw.x == 0 and raw.y == 0 and kind in ("land", "takeoff")  # no place: here
    if raw.frame == m2.MAV_FRAME_LOCAL_NED:
        position = (raw.y, raw.x, -raw.z)
    elif raw.frame in GLOBAL_FRAMES | RELATIVE_FRAMES:
        # a relative altitude is above home; home's altitude is home.alt_m + home_enu z
        alt = raw.z + (home.alt_m + home_enu[2] if raw.frame in RELATIVE_FRAMES else 0.0)
        lat, lon = (home.lat_deg, home.lon_deg) if here else (raw.x * 1e-7, raw.y * 1e-7)
        position = geodetic_to_enu(lat, lon, alt, home)
    else:
        raise MissionError(
            f"{where}: frame {raw.frame} is not supported", m2.MAV_MISSION_UNSUPPORTED_FRAME
        )
    if kind == "land" and here:
        return MissionItem("land")
    check = (home_enu[0], home_enu[1], position[2]) if here else position
    try:
        volume.check(check, field=where)
    except SchemaError as exc:
        raise MissionError(str(exc)) from None
    yaw = _finite(raw.params[3])
    yaw_enu = None if yaw is None else math.pi / 2 - math.radians(yaw)  # NED heading → ENU
    if kind == "waypoint":
        hold, radius = max(0.0, raw.params[0]), max(0.0, raw.params[1])
        return MissionItem("waypoint", position, yaw_enu, hold, radius)
    return MissionItem(kind, position, yaw_enu)


class MissionServer:
    """The protocol's state for one GCS link; `handle` a mission message, `poll` for the
    re-requests of an upload. Both return frames to send."""

    def __init__(self, mav, system: int):
        self.mav, self.system = mav, system
        self.items: list[RawItem] = []  # the mission as uploaded (for download)
        self._upload: dict | None = None  # count, received, target, asked_at, tries

    def handle(self, msg, now: float, accept) -> list[bytes]:
        """`accept(raw_items)` turns a complete upload into the mission: None, or the
        MissionError that refuses it."""
        kind = msg.get_type()
        mission_type = getattr(msg, "mission_type", 0)
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "MISSION_COUNT":
            if mission_type != 0:
                return [self._ack(target, m2.MAV_MISSION_UNSUPPORTED, mission_type)]
            if msg.count == 0:
                return self._finish(target, [], accept)
            if msg.count > MAX_ITEMS:
                return [self._ack(target, m2.MAV_MISSION_NO_SPACE)]
            self._upload = {"count": msg.count, "items": [], "target": target, "tries": 0}
            return [self._request(0, now)]
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            up = self._upload
            if up is None or mission_type != 0:
                return []
            if msg.seq != len(up["items"]):  # an old or early one: ask again for ours
                return [self._request(len(up["items"]), now)]
            up["items"].append(raw_item(msg))
            up["tries"] = 0
            if len(up["items"]) < up["count"]:
                return [self._request(len(up["items"]), now)]
            items, self._upload = up["items"], None
            return self._finish(target, items, accept)
        if kind == "MISSION_REQUEST_LIST":
            count = len(self.items) if mission_type == 0 else 0
            return [self._pack(m2.MAVLink_mission_count_message(*target, count, mission_type))]
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if mission_type != 0 or not 0 <= msg.seq < len(self.items):
                return [self._ack(target, m2.MAV_MISSION_INVALID_SEQUENCE, mission_type)]
            return [self._item(self.items[msg.seq], target)]
        if kind == "MISSION_CLEAR_ALL":
            if mission_type == 0:
                refusal = accept(())
                if refusal is not None:
                    return [self._ack(target, refusal.result), *self._say(str(refusal))]
                self.items = []
            return [self._ack(target, m2.MAV_MISSION_ACCEPTED, mission_type)]
        return []  # MISSION_ACK of a download: nothing to do

    def poll(self, now: float) -> list[bytes]:
        up = self._upload
        if up is None or now - up["asked_at"] < RETRY_S:
            return []
        up["tries"] += 1
        if up["tries"] > RETRIES:
            self._upload = None
            return [self._ack(up["target"], m2.MAV_MISSION_OPERATION_CANCELLED)]
        return [self._request(len(up["items"]), now)]

    def _finish(self, target, items: list[RawItem], accept) -> list[bytes]:
        refusal = accept(tuple(items))
        if refusal is not None:
            return [self._ack(target, refusal.result), *self._say(str(refusal))]
        self.items = items
        return [self._ack(target, m2.MAV_MISSION_ACCEPTED)]

    def _request(self, seq: int, now: float) -> bytes:
        up = self._upload
        up["asked_at"] = now
        return self._pack(m2.MAVLink_mission_request_int_message(*up["target"], seq, 0))

    def _item(self, raw: RawItem, target) -> bytes:
        x, y = raw.x, raw.y
        if raw.frame == m2.MAV_FRAME_LOCAL_NED:
            x, y = round(x * 1e4), round(y * 1e4)
        msg = m2.MAVLink_mission_item_int_message(
            *target, raw.seq, raw.frame, raw.command, 0, raw.autocontinue, *raw.params,
            int(x), int(y), raw.z, 0,
        )  # fmt: skip
        return self._pack(msg)

    def _ack(self, target, result: int, mission_type: int = 0) -> bytes:
        return self._pack(m2.MAVLink_mission_ack_message(*target, result, mission_type))

    def _say(self, text: str) -> list[bytes]:
        return telemetry.statustext(self.mav, text, "warning")

    def _pack(self, msg) -> bytes:
        return wire.pack_frame(self.mav, msg)
