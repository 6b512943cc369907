"""The JSON of a run's report: the daemons' summary lines typed key by key, and the shape of
`quadctl up --json` (one vehicle, and a fleet), published as JSON Schema.

A daemon ends with a line `WHO: summary key=value ...`. Every key it prints has a row in the
tables below (`PLANT_CLOCK`, `PLANT_FLEET`, `PLANT_LINK`, `CONTROLLER`): its type, its
meaning and unit, and whether every line has it. `parse_summary` reads a line by its table:
numbers as numbers, words as words. A key with no row stays a string, and the published
schemas allow no key they do not name, so the tests that judge real reports against them
fail until the new key has its row here.
"""

from __future__ import annotations

import json
import math
from typing import Annotated, Any, Literal, NamedTuple

import msgspec
from msgspec import UNSET, Meta, UnsetType


class Key(NamedTuple):
    """A summary or report key: its type, its meaning (with its unit), whether every
    report of its kind has it (required in the schema)."""

    type: Any
    description: str
    always: bool = False


def _always(type_: Any, description: str) -> Key:
    return Key(type_, description, True)


DECODER = {
    "garbage": _always(int, "datagrams holding bytes that are not MAVLink frames"),
    "bad_crc": _always(int, "frames whose checksum is wrong"),
    "unknown": _always(int, "frames of messages outside the common dialect"),
}
SIGNING = {  # with --signing-key
    "unsigned": Key(int, "frames refused as unsigned"),
    "bad_signature": Key(int, "frames refused as badly signed"),
    "replayed": Key(int, "frames refused as replayed"),
}
PLANT_CLOCK = {
    "steps": _always(int, "periods simulated"),
    "sim_s": _always(float, "simulated time, s"),
    "wall_s": _always(float, "wall-clock time from the first command to the end, s"),
    "missed_deadlines": Key(int, "real time: ticks more than half a period late"),
    "reanchored": Key(int, "real time: ticks so late the clock was restarted from them"),
    "jitter_p50_us": Key(float, "real time: tick-to-tick jitter, median, µs"),
    "jitter_p99_us": Key(float, "real time: tick-to-tick jitter, 99th percentile, µs"),
}
PLANT_FLEET = {
    "vehicles": _always(int, "vehicles simulated"),
    "commands": _always(int, "commands received, all vehicles"),
    "resent": _always(int, "states sent again, all vehicles"),
}
PLANT_LINK = {
    "commands": _always(int, "commands received"),
    "unmatched": _always(int, "lockstep: commands answering no state being waited on"),
    "resent": _always(int, "lockstep: states sent again, their command overdue"),
    "resend_ms": _always(float, "lockstep: the resend timeout at the end, ms"),
    "timesyncs": _always(int, "TIMESYNC requests answered"),
    "encoded_in_python": Key(
        int,
        "states the compiled encoder did not take whole (outside the tangent plane, "
        "not finite in float32), encoded by bridge/mavlink.py",
    ),
    **DECODER,
    "ignored": _always(int, "messages neither a command nor a request the plant answers"),
    **SIGNING,
    "latency_p50_us": Key(float, "lockstep: state sent to its command received, median, µs"),
    "latency_p90_us": Key(float, "lockstep: the same, 90th percentile, µs"),
    "latency_p99_us": Key(float, "lockstep: the same, 99th percentile, µs"),
    "commands_early": Key(int, "real time: commands stamped for a later period than they met"),
    "commands_on_time": Key(int, "real time: commands that acted in the period stamped"),
    "commands_late": Key(int, "real time: commands stamped for an earlier period"),
    "old_commands": Key(int, "real time: commands older than the one in force, ignored"),
    "motors_off": Key(int, "real time: periods flown with motors off (no or stale command)"),
}
CONTROLLER = {
    "steps": _always(int, "periods commanded"),
    "sim_s": _always(float, "simulated time flown, s"),
    "states": _always(int, "states received, duplicates included"),
    "lost": _always(int, "states lost on the way"),
    "loss": _always(float, "fraction of the states lost"),
    "reordered": _always(int, "states that arrived after a newer one"),
    "duplicates": _always(int, "states received again (resent or duplicated)"),
    "age_p50_ms": Key(float, "real time: a state's age on arrival, median, ms"),
    "age_p99_ms": Key(float, "real time: a state's age on arrival, 99th percentile, ms"),
    "invalid": _always(int, "states with non-finite or impossible values"),
    "failsafes": _always(int, "failsafes entered (no state for 100 ms)"),
    "restarts": _always(int, "plant restarts seen, each the start of a new flight"),
    **DECODER,
    "ignored": _always(int, "plant messages neither a state nor an answer to a TIMESYNC"),
    **SIGNING,
    "beyond_horizon": Key(int, "real time: periods not commanded, the state too old"),
    "horizon_p50_ms": Key(float, "real time: prediction horizon, median, ms"),
    "horizon_p99_ms": Key(float, "real time: prediction horizon, 99th percentile, ms"),
    "uplink_ms": Key(float, "real time: the estimated delay of a command to the plant, ms"),
    "clock": Key(Literal["timesync", "arrivals"], "real time: how the plant's clock is known"),
    "estimator": _always(
        Literal["auto", "accelerometer", "model", "none"], "the state estimator's source"
    ),
    "tlog_frames": Key(int, "frames written to the tlog"),
    "commands_accepted": Key(int, "zenoh commands accepted"),
    "commands_rejected": Key(int, "zenoh commands refused"),
    "command_latency_p50_us": Key(float, "zenoh command to its first use, median, µs"),
    "command_latency_p99_us": Key(float, "zenoh command to its first use, 99th percentile, µs"),
}
PLANT = {**PLANT_CLOCK, **PLANT_FLEET, **PLANT_LINK}  # every key of a `plant: summary` line
LINE_NAMES = {"missed": "missed_deadlines"}  # a line's key -> the report's


def parse_summary(line: str, keys: dict[str, Key]) -> dict:
    """The key=value pairs of `WHO: summary k=v ...`, each value of its type in `keys`; a
    key not in `keys`, or a value not of its type, as the string it was."""
    out = {}
    for pair in line.split(" summary ", 1)[1].split():
        name, text = pair.split("=", 1)
        name = LINE_NAMES.get(name, name)
        out[name] = _typed(text, keys.get(name))
    return out


def _typed(text: str, key: Key | None):
    """`text` as `key`'s type; as it is with no key, or when it is not of that type."""
    if key is None:
        return text
    try:
        return msgspec.convert(text, key.type, strict=False)
    except msgspec.ValidationError:
        return text


Vec3 = tuple[float, float, float]
NOT_FINITE = "null: not finite (the flight diverged)"
PAPER_METRICS = {  # the paper's flight's (`report: paper`)
    "settle_time_s": _always(float | None, "settle time (‖p^e‖ < 10 % of initial), s; null: never"),
    "overshoot_z": _always(
        float | None, "overshoot in z, fraction of the initial z error; null: no initial z error"
    ),
    "rms_error_m": _always(
        Vec3 | None, "RMS error after 10 s [x, y, z], m; null: shorter, or not finite"
    ),
    "peak_error_m": _always(
        Vec3 | None, "peak error after 10 s [x, y, z], m; null: shorter, or not finite"
    ),
}
COMMON_METRICS = {  # every flight's
    "peak_motor_speed": _always(float | None, f"fastest motor command, rad/s; {NOT_FINITE}"),
    "motor_saturation_s": _always(float, "time with a motor at a limit, s"),
    "torque_effort_Nms": _always(float | None, f"∫‖τ‖ dt over the flight, N m s; {NOT_FINITE}"),
    "wall_time_s": _always(float | None, "wall-clock time of the flight, s"),
    "realtime_factor": _always(float | None, "simulated seconds per wall-clock second"),
}
METRICS = {**PAPER_METRICS, **COMMON_METRICS}


def _struct(name: str, doc: str, keys: dict[str, Key], **options) -> type[msgspec.Struct]:
    """A Struct of `keys`: the always-present required, no other key allowed; `options`:
    its tag (msgspec's tagged unions)."""
    fields = []
    for key, (type_, description, always) in keys.items():
        if always:
            fields.append((key, Annotated[type_, Meta(description=description)]))
        else:
            fields.append((key, Annotated[type_ | UnsetType, Meta(description=description)], UNSET))
    return msgspec.defstruct(name, fields, kw_only=True, forbid_unknown_fields=True,
                             namespace={"__doc__": doc}, **options)  # fmt: skip


ErrorStats = _struct("ErrorStats", "The tracking error ‖p^d − p‖ against the reference "
                     "actually flown.", {
    "rms_m": _always(float | None, f"RMS, m; {NOT_FINITE}"),
    "p95_m": _always(float | None, f"95th percentile, m; {NOT_FINITE}"),
    "peak_m": _always(float | None, f"largest, m; {NOT_FINITE}"),
})  # fmt: skip
PointReached = _struct("PointReached", "A point a command flew to (a waypoint, a setpoint's "
                       "end) and when the vehicle reached it.", {
    "position": _always(Vec3, "the point, m (ENU)"),
    "radius_m": _always(float, "reached within this: its acceptance radius, at least 0.05 m"),
    "t_reference_s": _always(float, "when the reference passes it (a corner's middle), s"),
    "closest_m": _always(float | None, f"the vehicle's closest approach in the command, m; "
                         f"{NOT_FINITE}"),
    "t_reached_s": Key(float, "when the vehicle first came within radius_m, s; absent: never"),
    "time_to_s": Key(float, "t_reached_s after the command arrived (the start's: after it "
                     "began), s"),
})  # fmt: skip
Segment = _struct("Segment", "One command flown, from its first control step to the next "
                  "one's.", {
    "command": _always(str, "the start's trajectory (hover, helix), or the command's kind: "
                       "setpoint, waypoints, trajectory; a ground station's takeoff, goto, "
                       "land, hold, returnhome, missionplan, offboard"),
    "route": _always(str, "where it came from: start, zenoh, mavlink, commander"),
    "mode": _always(str, "the trajectory it flew (its name)"),
    "t_start_s": _always(float, "its first control step, s of flight time"),
    "t_end_s": _always(float, "the next command's first step, or the flight's end, s"),
    "t_received_s": Key(float, "the flight's time when it arrived (the last control step's), "
                        "s; absent for the start"),
    "latency_s": Key(float, "wall-clock time from its arrival to the first control step "
                     "flying it, s; absent for the start"),
    "tracking_error_m": Key(ErrorStats, "over its steps; absent: none recorded"),
    "waypoints": _always(list[PointReached], "the points it flew to, in order"),
})  # fmt: skip
FLIGHT = {  # the flight report's (`report: flight`)
    "tracking_error_m": _always(ErrorStats, "the whole flight's"),
    "segments": _always(
        list[Segment], "a command each, in the order flown; the first is the start"
    ),
}
Failsafe = _struct("Failsafe", "A time the controller stopped commanding: no state from "
                   "the plant for 0.1 s (wall clock).", {
    "t_s": _always(float, "the flight's time of the last state before it, s"),
    "duration_s": _always(float | None, "wall-clock time without states, s; null: the flight "
                          "ended in it"),
    "t_resumed_s": Key(float, "the flight's time of the state that ended it, s; absent: none "
                       "came"),
})  # fmt: skip
FAILSAFES = {
    "failsafes": _always(list[Failsafe], "each failsafe, in order (the first 100); empty: none")
}
_PAPER = {"tag": "paper", "tag_field": "report"}
_FLIGHT = {"tag": "flight", "tag_field": "report"}


PlantSummary = _struct("PlantSummary", "The plant's summary: its clock and its link.",
                       {**PLANT_CLOCK, **PLANT_LINK})  # fmt: skip
FleetPlantSummary = _struct("FleetPlantSummary", "A fleet plant's summary: its clock.",
                            {**PLANT_CLOCK, **PLANT_FLEET})  # fmt: skip
PlantLinkSummary = _struct("PlantLinkSummary", "The plant's link to one vehicle.", PLANT_LINK)
ControllerSummary = _struct("ControllerSummary", "The controller's summary.", CONTROLLER)
NO_SUMMARY = "null: the process ended without its summary"
SUMMARIES = {
    "plant": _always(PlantSummary | None, f"the plant's summary line, typed; {NO_SUMMARY}"),
    "controller": _always(ControllerSummary, "the controller's summary line, typed"),
}
PaperReport = _struct("PaperReport", "`quadctl up --json` of the paper's flight (its helix, "
                      "no command): the paper's metrics by the plant's truth, and the two "
                      "processes' summaries.", {**METRICS, **FAILSAFES, **SUMMARIES},
                      **_PAPER)  # fmt: skip
FlightReport = _struct("FlightReport", "`quadctl up --json` of any other flight (hover, "
                       "flown by hand, missions, offboard): the tracking error against the "
                       "reference flown, per command, by the plant's truth, and the two "
                       "processes' summaries.",
                       {**FLIGHT, **COMMON_METRICS, **FAILSAFES, **SUMMARIES},
                       **_FLIGHT)  # fmt: skip
UpReport = PaperReport | FlightReport
VEHICLE = {
    "name": _always(str, "the vehicle: uav<i>, its zenoh keys quadctl/uav<i>/"),
    "controller": _always(ControllerSummary, "its controller's summary line, typed"),
    "plant": _always(PlantLinkSummary | None, f"the plant's summary of its link; {NO_SUMMARY}"),
}
FleetPaperVehicle = _struct("FleetPaperVehicle", "A vehicle of a fleet flying the paper's "
                            "flight: its paper's metrics by the plant's truth.",
                            {**VEHICLE, **METRICS, **FAILSAFES}, **_PAPER)  # fmt: skip
FleetFlightVehicle = _struct("FleetFlightVehicle", "A vehicle of a fleet flying any other "
                             "flight: its flight report by the plant's truth.",
                             {**VEHICLE, **FLIGHT, **COMMON_METRICS, **FAILSAFES},
                             **_FLIGHT)  # fmt: skip
FleetLostVehicle = _struct("FleetLostVehicle", "A vehicle of a fleet with no metrics.", {
    **VEHICLE,
    "controller": Key(ControllerSummary, "its controller's summary line, typed"),
    "error": _always(str, "why the vehicle has no metrics"),
}, tag="none", tag_field="report")  # fmt: skip
UpFleetReport = _struct("UpFleetReport", "`quadctl up --vehicles N --json`: a row per "
                        "vehicle and the plant's clock.", {
    "vehicles": _always(list[FleetPaperVehicle | FleetFlightVehicle | FleetLostVehicle],
                        "a row per vehicle, uav1 first"),
    "plant": _always(FleetPlantSummary | None, f"the plant's summary line, typed; {NO_SUMMARY}"),
})  # fmt: skip
REPORTS = {"up_report": UpReport, "up_fleet_report": UpFleetReport}


def json_schemas() -> dict[str, dict[str, Any]]:
    """The JSON Schema (draft 2020-12) of each report, by name (REPORTS)."""
    out = {}
    for name, struct in REPORTS.items():
        schema = msgspec.json.schema(struct)
        out[name] = {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": f"quadctl {name}",
            **schema,
        }
    return out


def json_text(report: Any) -> str:
    """`report` as JSON text, which has no NaN: a non-finite number (a diverged flight's)
    is null, and so is a vector holding one."""
    return json.dumps(_finite(report), allow_nan=False)


def _finite(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        if any(isinstance(v, float) and not math.isfinite(v) for v in value):
            return None
        return [_finite(v) for v in value]
    return value
