"""`quadctl up --json` (issue 24), from real lockstep runs: one vehicle and a fleet of two,
each report judged by its published JSON Schema (docs/schemas/up_report.json,
up_fleet_report.json) — no key it does not name, every number a number — with each
vehicle's controller summary beside its metrics; and the report of a flight flown by hand
(issue 26), in real time."""

from __future__ import annotations

import json
import signal
import subprocess
import time

import numpy as np
import pytest
from sitl_harness import CLI, Client, Daemon, free_tcp_port, report_violations

STEPS = 1000  # 2 s at 500 Hz


def up_json(out, *extra: str) -> dict:
    done = subprocess.run(
        [*CLI, "up", "--duration", "2", "--gcs", "none", "--json", "--out", str(out), *extra],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout)


def keys_with_text(value, key: str | None = None) -> set[str]:
    """The keys, at any depth, whose values are strings."""
    if isinstance(value, dict):
        return set().union(*(keys_with_text(v, k) for k, v in value.items()))
    if isinstance(value, list):
        return set().union(*(keys_with_text(v, key) for v in value))
    return {key} if isinstance(value, str) else set()


def test_the_single_vehicle_json_is_typed_and_as_published(tmp_path):
    """The metrics at the top (as before), the plant's and the controller's summaries
    beside them, typed: only the estimator's source is a word."""
    report = up_json(tmp_path / "run")
    assert report_violations(report, "up_report") == []
    assert keys_with_text(report) == {"report", "estimator"} and report["report"] == "paper"
    assert report["settle_time_s"] < 1.0
    plant, controller = report["plant"], report["controller"]
    assert plant["steps"] == controller["steps"] == STEPS and plant["sim_s"] == 2.0
    assert plant["commands"] >= STEPS and plant["latency_p50_us"] > 0
    assert controller["states"] >= STEPS and controller["lost"] == 0


def test_the_fleet_json_is_typed_and_as_published(tmp_path):
    """Two vehicles: each one's metrics, its controller's summary (the periods it
    commanded, its failsafes, its link) and the plant's summary of its link; the plant's
    clock at the top."""
    report = up_json(tmp_path / "fleet", "--vehicles", "2")
    assert report_violations(report, "up_fleet_report") == []
    assert keys_with_text(report) == {"name", "report", "estimator"}
    assert report["plant"]["steps"] == STEPS and report["plant"]["vehicles"] == 2
    for name, vehicle in zip(("uav1", "uav2"), report["vehicles"], strict=True):
        assert vehicle["name"] == name and vehicle["report"] == "paper"
        assert vehicle["settle_time_s"] < 1.0
        assert vehicle["controller"]["steps"] == STEPS and vehicle["controller"]["lost"] == 0
        assert vehicle["plant"]["commands"] >= STEPS


def test_a_hovering_fleets_json_has_a_flight_report_per_vehicle(tmp_path):
    """Two vehicles hovering (no command): each one's flight report, typed as published,
    its one segment the start; no settle time, no overshoot of a zero offset."""
    report = up_json(tmp_path / "fleet", "--vehicles", "2", "--trajectory", "hover")
    assert report_violations(report, "up_fleet_report") == []
    for vehicle in report["vehicles"]:
        assert vehicle["report"] == "flight" and "overshoot_z" not in vehicle
        (start,) = vehicle["segments"]
        assert (start["command"], start["route"], start["waypoints"]) == ("hover", "start", [])
        assert start["t_start_s"] == 0.0 and start["t_end_s"] == pytest.approx(2.0 - 0.002)
        assert vehicle["tracking_error_m"] == start["tracking_error_m"]
        assert vehicle["tracking_error_m"]["peak_m"] < 0.01


WAYPOINTS = ((2.0, 0.0, 2.0), (2.0, 2.0, 3.0), (0.0, 2.0, 2.0))


def send(endpoint: str, *command: str) -> None:
    sent = subprocess.run([*CLI, "send", *command, "--zenoh-endpoint", endpoint, "--timeout",
                           "15"], capture_output=True, text=True, timeout=60)  # fmt: skip
    assert sent.returncode == 0, sent.stderr


def wait_near(client: Client, point, within: float = 0.1, timeout: float = 15.0) -> None:
    """Until the vehicle's published position is within `within` of `point`."""
    deadline = time.monotonic() + timeout
    while np.linalg.norm(np.array(client.latest_state()["position"]) - point) > within:
        assert time.monotonic() < deadline, f"not near {point}: {client.latest_state()}"
        time.sleep(0.05)


def fly_by_hand(out) -> dict:
    """README's "Flying by hand", stopped with Ctrl-C once the vehicle is at the setpoint:
    its `up --json` report."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    up = Daemon("up", "--trajectory", "hover", "--gcs", "none", "--json", "--zenoh-endpoint",
                endpoint, "--out", str(out))  # fmt: skip
    client = None
    try:
        up.wait_line(r"plant: controller at", timeout=60)
        client = Client(endpoint)
        client.latest_state()  # flying, and published
        points = [a for p in WAYPOINTS for a in ("--point", *map(str, p))]
        send(endpoint, "waypoints", *points, "--speed", "1.5")
        client.wait_status("trajectory_finished", mode="waypoints")
        wait_near(client, WAYPOINTS[-1])
        send(endpoint, "setpoint", "0", "0", "1", "--yaw", "7")
        client.wait_status("trajectory_finished", mode="setpoint")
        wait_near(client, (0.0, 0.0, 1.0))
        up.proc.send_signal(signal.SIGINT)
        status, stdout = up.finish(timeout=60)
        assert status == 130, up.lines[-20:]
        return json.loads(stdout)
    finally:
        if client is not None:
            client.close()
        up.close()


def test_a_flight_flown_by_hand_gets_the_flight_report(tmp_path):
    """Hover, three waypoints, a setpoint turning 7 rad, Ctrl-C: no settle time, no
    overshoot, no error "after 10 s"; a segment per command with its arrival, latency and
    tracking error, the points reached in order, after the command arrived. How well it
    flew is not judged: on a loaded machine the controller stalls (0.8 s has been seen,
    the vehicle down to the ground), and the report is to say so."""
    report = fly_by_hand(tmp_path / "hand")
    assert report_violations(report, "up_report") == []
    assert report["report"] == "flight"
    assert {"settle_time_s", "overshoot_z", "rms_error_m", "peak_error_m"}.isdisjoint(report)
    assert keys_with_text(report) == {"report", "estimator", "clock", "command", "route", "mode"}
    start, waypoints, setpoint = report["segments"]
    assert (start["command"], start["route"]) == ("hover", "start")
    assert "latency_s" not in start and start["waypoints"] == []
    for seg, kind in ((waypoints, "waypoints"), (setpoint, "setpoint")):
        assert (seg["command"], seg["route"]) == (kind, "zenoh")
        assert seg["t_received_s"] < seg["t_start_s"] < seg["t_received_s"] + 2.0
        assert 0.0 < seg["latency_s"] < 2.0
        error = seg["tracking_error_m"]
        assert 0.0 < error["rms_m"] <= error["peak_m"] and error["p95_m"] <= error["peak_m"]
        print(kind, seg["waypoints"])  # shown if it fails
        reached = [w for w in seg["waypoints"] if "t_reached_s" in w]
        assert reached[-1] is seg["waypoints"][-1]  # the vehicle was waited for there
        times = [w["t_reached_s"] for w in reached]  # a corner may be cut wider, under load
        assert times == sorted(times) and seg["t_start_s"] < times[0] <= seg["t_end_s"]
        assert all(w["time_to_s"] > 0 and w["closest_m"] <= w["radius_m"] for w in reached)
    assert [w["position"] for w in waypoints["waypoints"]] == [list(p) for p in WAYPOINTS]
    assert np.allclose(setpoint["waypoints"][0]["position"], (0.0, 0.0, 1.0))
    assert waypoints["t_end_s"] == setpoint["t_start_s"]
    assert report["tracking_error_m"]["peak_m"] >= waypoints["tracking_error_m"]["peak_m"]
