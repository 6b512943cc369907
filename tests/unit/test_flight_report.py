"""The report that fits the flight (issue 26): the paper's table for the paper's flight;
for any other the tracking error against the reference flown, per command, each command's
latency and the time to each point it flew to — and no metric where it does not apply."""

from __future__ import annotations

import numpy as np
import pytest

from quadctl.flight_report import fitting_report, flight_report, is_papers
from quadctl.metrics import flight_metrics, format_fleet, format_metrics

DT = 0.002
START = {"kind": "hover", "route": "start", "mode": "hover", "t_start": 0.0}


def command(t_received: float, t_start: float, *targets, kind="waypoints") -> dict:
    points = [{"position": list(p), "t": t, "radius": 0.2} for p, t in targets]
    return {"kind": kind, "route": "zenoh", "mode": kind, "t_received": t_received,
            "t_start": t_start, "latency_s": 0.02, "targets": points}  # fmt: skip


def hand_flown(seconds: float = 20.0) -> dict:
    """A record: hover at the origin (1 cm off in x) until 5 s, then along x at 1 m/s to
    (2, 0, 0), lagging 10 cm in x, then still there (3 cm off in y)."""
    t = np.round(np.arange(0.0, seconds, DT), 6)
    p_d = np.zeros((len(t), 3))
    p_d[:, 0] = np.clip(t - 5.0, 0.0, 2.0)
    p = p_d.copy()
    p[t < 5.0, 0] += 0.01
    moving = (t >= 5.0) & (t < 7.0)
    p[moving, 0] -= 0.1
    p[t >= 7.0, 1] += 0.03
    return {"t": t, "position": p, "position_d": p_d}


COMMANDS = [START, command(4.98, 5.0, ((2.0, 0.0, 0.0), 7.0))]


def test_each_command_is_a_segment_with_its_own_tracking_error():
    report = flight_report(hand_flown(), COMMANDS)
    start, moving = report["segments"]
    assert start["t_start_s"] == 0.0 and start["t_end_s"] == 5.0
    assert start["tracking_error_m"] == pytest.approx({"rms_m": 0.01, "p95_m": 0.01,
                                                       "peak_m": 0.01})  # fmt: skip
    assert moving["t_end_s"] == pytest.approx(20.0 - DT)
    err = moving["tracking_error_m"]  # 2 s at 0.1 m, 13 s at 0.03 m
    assert err["rms_m"] == pytest.approx(np.sqrt((2 * 0.01 + 13 * 0.0009) / 15), rel=1e-3)
    assert err["p95_m"] == pytest.approx(0.1) and err["peak_m"] == pytest.approx(0.1)
    assert report["tracking_error_m"]["peak_m"] == pytest.approx(0.1)
    assert moving["latency_s"] == 0.02 and moving["t_received_s"] == 4.98
    assert "latency_s" not in start and "t_received_s" not in start  # the start: no arrival


def test_the_time_to_each_point_is_from_the_commands_arrival():
    """(2, 0, 0) is reached within its 0.2 m at 6.9 s (the vehicle 10 cm behind, the
    reference there at 7 s): 1.92 s after the command arrived at 4.98 s."""
    (point,) = flight_report(hand_flown(), COMMANDS)["segments"][1]["waypoints"]
    assert point["t_reached_s"] == pytest.approx(6.9, abs=DT)
    assert point["time_to_s"] == pytest.approx(1.92, abs=DT)
    assert point["t_reference_s"] == 7.0 and point["closest_m"] == pytest.approx(0.03)


def test_points_are_reached_in_order_and_one_never_reached_says_how_close():
    """The vehicle passes the origin on its way to (2, 0, 0), but the origin is the second
    point: looked for only after (2, 0, 0) was reached, it never is; (0, 0, 1) is never
    within its radius either. Neither has a time; each has its closest approach."""
    points = ((2.0, 0.0, 0.0), 7.0), ((0.0, 0.0, 0.0), 9.0), ((0.0, 0.0, 1.0), 10.0)
    (segment,) = flight_report(hand_flown(), [command(0.0, 0.0, *points)])["segments"]
    first, origin, above = segment["waypoints"]
    assert first["t_reached_s"] == pytest.approx(6.9, abs=DT)
    assert "t_reached_s" not in origin and "time_to_s" not in origin
    assert origin["closest_m"] < 1e-9
    assert "t_reached_s" not in above and above["closest_m"] == pytest.approx(1.0, abs=1e-4)


def test_the_paper_flight_keeps_the_papers_table_and_any_other_gets_the_flight_report():
    rec = hand_flown()
    flown = {**rec, "omega": np.full((len(rec["t"]), 4), 600.0),
             "saturated": np.zeros(len(rec["t"]), bool),
             "torque": np.zeros((len(rec["t"]), 3))}  # fmt: skip
    metrics = flight_metrics(flown, DT) | {"wall_time_s": 20.0, "realtime_factor": 1.0}
    assert is_papers("helix", [START | {"kind": "helix"}])
    assert not is_papers("helix", COMMANDS) and not is_papers("hover", [START])

    def never():
        raise AssertionError("the paper's report needs no record")

    paper = fitting_report(metrics, [START], "helix", never)
    assert paper["report"] == "paper" and "settle_time_s" in paper and "segments" not in paper
    report = fitting_report(metrics, COMMANDS, "hover", lambda: rec)
    assert report["report"] == "flight" and len(report["segments"]) == 2
    paper_only = {"settle_time_s", "overshoot_z", "rms_error_m", "peak_error_m"}
    assert paper_only.isdisjoint(report)
    assert report["motor_saturation_s"] == 0.0 and report["peak_motor_speed"] == 600.0


def test_without_a_record_the_report_keeps_the_commands_and_claims_no_error():
    report = flight_report(None, COMMANDS)
    assert report["tracking_error_m"] is None
    first, second = report["segments"]
    assert (first["command"], second["command"]) == ("hover", "waypoints")
    assert second["latency_s"] == 0.02 and second["t_received_s"] == 4.98
    assert all("tracking_error_m" not in seg and seg["waypoints"] == [] for seg in (first, second))
    assert second["t_end_s"] == second["t_start_s"] == 5.0


def test_a_hover_has_no_overshoot_of_a_zero_offset():
    """The paper's table of a flight starting on its reference: no percentage of a zero
    initial z error (today's 221457578.6 %)."""
    rec = hand_flown()
    rec["position"][:, 2] += 1e-9
    flown = {**rec, "omega": np.full((len(rec["t"]), 4), 600.0),
             "saturated": np.zeros(len(rec["t"]), bool),
             "torque": np.zeros((len(rec["t"]), 3))}  # fmt: skip
    m = flight_metrics(flown, DT)
    assert m["overshoot_z"] is None
    assert "n/a (no initial z offset)" in format_metrics(m, "hover")


def test_the_flight_reports_text_has_no_settle_time_nor_percentage():
    rec = hand_flown()
    report = {"report": "flight", **flight_report(rec, COMMANDS), "peak_motor_speed": 600.0,
              "motor_saturation_s": 0.0, "torque_effort_Nms": 1.0, "wall_time_s": 20.0,
              "realtime_factor": 1.0}  # fmt: skip
    text = format_metrics(report, "hover, by hand")
    assert "settle" not in text and "%" not in text and "after 10 s" not in text
    assert "failsafes" not in text  # a report without the key (offline) has no such row
    failsafes = [{"t_s": 12.3, "duration_s": 0.52, "t_resumed_s": 12.302},
                 {"t_s": 19.9, "duration_s": None}]  # fmt: skip
    named = format_metrics({**report, "failsafes": failsafes}, "hover, by hand")
    assert "2: at 12.300 s for 0.52 s, at 19.900 s for the rest of the flight" in named
    none = format_metrics({**report, "failsafes": []}, "hover").splitlines()
    assert any(line.startswith("failsafes") and line.endswith("  none") for line in none)
    lines = text.splitlines()
    row = next(line for line in lines if line.startswith("waypoints"))
    assert row.split()[1:5] == ["zenoh", "5.000", "4.980", "20.0"]
    assert any("→ [2.00, 0.00, 0.00]: reached at 6.900 s, 1.920 s after it arrived" in line
               for line in lines)  # fmt: skip


def test_a_fleets_table_keeps_the_papers_flights_apart_from_the_others():
    """A row per vehicle: the paper's columns for the paper's flights, the flight report's
    (commands, RMS, p95, peak, the largest latency) for the others; no settle time there."""
    rec = hand_flown()
    paper = {"name": "uav1", "report": "paper", "settle_time_s": 0.834, "overshoot_z": 0.005,
             "rms_error_m": [0.001, 0.002, 0.003], "peak_error_m": [0.01, 0.02, 0.03],
             "motor_saturation_s": 0.9}  # fmt: skip
    flown = {"name": "uav2", "report": "flight", **flight_report(rec, COMMANDS),
             "motor_saturation_s": 0.0}  # fmt: skip
    lost = {"name": "uav3", "report": "none", "error": "no metrics"}
    text = format_fleet({"vehicles": [paper, flown, lost], "plant": {}}, "3 vehicles")
    first, second = text.split("\n\n")
    assert "settle s" in first and "uav1" in first
    assert first.splitlines()[-1].split() == ["uav3", "no", "metrics"]
    assert "uav2" not in first and "settle" not in second
    header, row = second.splitlines()
    assert header.split()[:2] == ["vehicle", "commands"]
    assert row.split() == ["uav2", "1", "0.0401", "0.1000", "0.1000", "20.0", "0.000"]
