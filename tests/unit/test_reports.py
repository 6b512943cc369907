"""The reports' types (issue 24): a summary line typed key by key by `quadctl.reports`, and
the published schemas of `up --json` refusing what the report must not hold."""

from __future__ import annotations

import json
import math

import pytest
from jsonschema import Draft202012Validator

from quadctl import reports
from quadctl.reports import CONTROLLER, PLANT, parse_summary

PLANT_LINE = (
    "plant: summary steps=1000 sim_s=2.000 wall_s=4.917 commands=1109 unmatched=109 "
    "resent=109 resend_ms=24.16 timesyncs=0 garbage=0 bad_crc=0 unknown=0 ignored=0 "
    "latency_p50_us=2266.6 latency_p90_us=4734.9 latency_p99_us=8159.9 missed=3"
)
CONTROLLER_LINE = (
    "controller uav2: summary steps=1000 sim_s=2.000 states=1109 lost=0 loss=0.0000 "
    "reordered=0 duplicates=109 invalid=0 failsafes=1 restarts=0 garbage=0 bad_crc=0 "
    "unknown=0 ignored=5 estimator=auto tlog_frames=2004 clock=timesync"
)
METRICS = {
    "report": "paper", "settle_time_s": 0.834, "overshoot_z": 0.005, "rms_error_m": None,
    "peak_error_m": None,
    "peak_motor_speed": 1100.0, "motor_saturation_s": 0.938, "torque_effort_Nms": 0.98,
    "wall_time_s": 4.9, "realtime_factor": 0.41, "failsafes": [],
}  # fmt: skip
VALIDATORS = {name: Draft202012Validator(s) for name, s in reports.json_schemas().items()}


def test_the_report_schemas_are_valid_draft_2020_12():
    for schema in reports.json_schemas().values():
        Draft202012Validator.check_schema(schema)


def test_a_summary_line_is_typed_by_its_table():
    plant = parse_summary(PLANT_LINE, PLANT)
    assert plant["steps"] == 1000 and type(plant["steps"]) is int
    assert plant["sim_s"] == 2.0 and type(plant["sim_s"]) is float
    assert plant["missed_deadlines"] == 3 and "missed" not in plant
    controller = parse_summary(CONTROLLER_LINE, CONTROLLER)
    assert controller["loss"] == 0.0 and controller["failsafes"] == 1
    assert controller["estimator"] == "auto" and controller["clock"] == "timesync"


def test_a_key_without_a_row_stays_text_and_breaks_the_schema():
    controller = parse_summary(CONTROLLER_LINE, CONTROLLER)

    def report(plant_line: str) -> dict:
        return {**METRICS, "plant": parse_summary(plant_line, PLANT), "controller": controller}

    valid = VALIDATORS["up_report"].is_valid
    assert valid(report(PLANT_LINE))
    new_key = report(PLANT_LINE + " new_counter=7")
    assert new_key["plant"]["new_counter"] == "7" and not valid(new_key)
    not_a_number = report(PLANT_LINE.replace("steps=1000", "steps=lots"))
    assert not_a_number["plant"]["steps"] == "lots" and not valid(not_a_number)


def test_a_fleet_vehicle_has_its_metrics_or_an_error():
    controller = parse_summary(CONTROLLER_LINE, CONTROLLER)
    flown = {"name": "uav1", **METRICS, "controller": controller, "plant": None}
    lost = {"name": "uav2", "report": "none", "error": "no metrics", "plant": None}
    valid = VALIDATORS["up_fleet_report"].is_valid
    assert valid({"vehicles": [flown, lost], "plant": None})
    assert not valid({"vehicles": [{**flown, "error": "no metrics"}], "plant": None})
    assert not valid({"vehicles": [{"name": "uav3", "plant": None}], "plant": None})
    assert not valid({"vehicles": [{**lost, "report": "paper"}], "plant": None})
    without_summary = {k: v for k, v in flown.items() if k != "controller"}
    assert not valid({"vehicles": [without_summary], "plant": None})


def test_keys_in_several_tables_have_one_type():
    tables = (reports.PLANT_CLOCK, reports.PLANT_FLEET, reports.PLANT_LINK, CONTROLLER)
    types: dict[str, set] = {}
    for table in tables:
        for name, key in table.items():
            types.setdefault(name, set()).add(key.type)
    assert {name: t for name, t in types.items() if len(t) > 1} == {}


SEGMENT = {
    "command": "waypoints",
    "route": "zenoh",
    "mode": "waypoints",
    "t_start_s": 5.03,
    "t_end_s": 15.02,
    "t_received_s": 5.01,
    "latency_s": 0.024,
    "tracking_error_m": {"rms_m": 0.01, "p95_m": 0.03, "peak_m": 0.16},
    "waypoints": [
        {
            "position": [2.0, 0.0, 2.0],
            "radius_m": 0.2,
            "t_reference_s": 7.1,
            "closest_m": 0.01,
            "t_reached_s": 6.9,
            "time_to_s": 1.89,
        },
        {"position": [0.0, 2.0, 2.0], "radius_m": 0.2, "t_reference_s": 14.0, "closest_m": 0.4},
    ],
}
START = {
    "command": "hover",
    "route": "start",
    "mode": "hover",
    "t_start_s": 0.0,
    "t_end_s": 5.03,
    "tracking_error_m": {"rms_m": 0.001, "p95_m": 0.002, "peak_m": 0.003},
    "waypoints": [],
}
FLIGHT = {
    "report": "flight", "tracking_error_m": {"rms_m": 0.01, "p95_m": 0.03, "peak_m": 0.16},
    "segments": [START, SEGMENT], "peak_motor_speed": 1100.0, "motor_saturation_s": 0.0,
    "torque_effort_Nms": 0.98, "wall_time_s": 20.0, "realtime_factor": 1.0,
    "failsafes": [{"t_s": 12.3, "duration_s": 0.52, "t_resumed_s": 12.302},
                  {"t_s": 19.9, "duration_s": None}],
}  # fmt: skip


def test_a_flight_report_holds_no_metric_of_the_papers_and_the_papers_none_of_its():
    """One vehicle's report is the paper's metrics or the flight report, by its `report`:
    the flight report refuses the paper's settle time and overshoot (of an initial offset
    it has not got), the paper's refuses the segments; the start has no arrival."""
    controller = parse_summary(CONTROLLER_LINE, CONTROLLER)
    valid = VALIDATORS["up_report"].is_valid
    summaries = {"plant": None, "controller": controller}
    assert valid({**FLIGHT, **summaries}) and valid({**METRICS, **summaries})
    assert not valid({**FLIGHT, **summaries, "overshoot_z": None})
    assert not valid({**FLIGHT, **summaries, "settle_time_s": None})
    assert not valid({**METRICS, **summaries, "segments": []})
    assert not valid({**FLIGHT, **summaries, "report": "paper"})
    late_start = {**START, "latency_s": 0.0}
    assert valid({**FLIGHT, **summaries, "segments": [late_start, SEGMENT]})  # optional
    unknown = {**SEGMENT, "settle_time_s": 1.0}
    assert not valid({**FLIGHT, **summaries, "segments": [START, unknown]})
    fleet = {"name": "uav1", **FLIGHT, "controller": controller, "plant": None}
    assert VALIDATORS["up_fleet_report"].is_valid({"vehicles": [fleet], "plant": None})


def test_each_failsafe_is_named_with_its_times():
    valid = VALIDATORS["up_report"].is_valid
    summaries = {"plant": None, "controller": parse_summary(CONTROLLER_LINE, CONTROLLER)}
    assert valid({**FLIGHT, **summaries})
    unnamed = {k: v for k, v in FLIGHT.items() if k != "failsafes"}
    assert not valid({**unnamed, **summaries})
    assert not valid({**FLIGHT, **summaries, "failsafes": [{"duration_s": 0.5}]})
    assert not valid({**FLIGHT, **summaries, "failsafes": [{"t_s": "12.3", "duration_s": 0.5}]})


def _no_constants(name: str):
    raise ValueError(f"{name} is not JSON")


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_diverged_flights_json_is_json_with_null_for_what_is_not_finite(bad):
    """JSON has no NaN: a non-finite number is null, a vector holding one null too, and
    the report stays valid by its schema."""
    controller = parse_summary(CONTROLLER_LINE, CONTROLLER)
    diverged = {**METRICS, "rms_error_m": [bad, bad, 0.1], "peak_error_m": [bad] * 3,
                "peak_motor_speed": bad, "torque_effort_Nms": bad, "plant": None,
                "controller": controller}  # fmt: skip
    text = reports.json_text(diverged)
    back = json.loads(text, parse_constant=_no_constants)
    assert back["rms_error_m"] is None and back["peak_error_m"] is None
    assert back["peak_motor_speed"] is None and back["torque_effort_Nms"] is None
    assert back["settle_time_s"] == 0.834 and back["controller"] == controller
    assert VALIDATORS["up_report"].is_valid(back)
