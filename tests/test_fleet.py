"""Fleets (issue 10): one plant simulating several vehicles on one clock, a controller per
vehicle, real processes on loopback."""

from __future__ import annotations

import json
import signal
import subprocess
import time

import numpy as np
import pytest
from sitl_harness import (
    CLI,
    Client,
    Daemon,
    free_tcp_port,
    free_udp_port,
    start_controller,
    start_plant,
)

from plant.daemon import fleet_url, grid_starts
from quadctl.record import TRUTH_FILE, load

SECONDS = "2"


def test_grid_and_endpoints():
    assert grid_starts(1, 3.0) == [(0.0, 0.0, 0.0)]
    assert grid_starts(5, 3.0) == [
        (0.0, 0.0, 0.0), (3.0, 0.0, 0.0), (6.0, 0.0, 0.0), (0.0, 3.0, 0.0), (3.0, 3.0, 0.0),
    ]  # fmt: skip
    assert fleet_url("udpin:127.0.0.1:4560", 2) == "udpin:127.0.0.1:4562"
    with pytest.raises(ValueError, match="HOST:PORT"):
        fleet_url("/dev/ttyUSB0", 1)


def test_a_lockstep_fleet_of_three_flies_each_vehicle_as_it_flies_alone(daemons, tmp_path):
    """`up --vehicles 3` (scenario II: seeded white-noise disturbances): each vehicle's true
    trajectory is bit-identical to a single-vehicle plant started at the same grid point
    with seed + i, flown by a controller of its own; the JSON report has a row per vehicle
    and the plant's clock."""
    out = tmp_path / "fleet"
    up = subprocess.run(
        [*CLI, "up", "--vehicles", "3", "--scenario", "2", "--seed", "5", "--duration", SECONDS,
         "--gcs", "none", "--json", "--out", str(out)],
        capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert up.returncode == 0, up.stderr[-3000:]
    report = json.loads(up.stdout)
    assert [v["name"] for v in report["vehicles"]] == ["uav1", "uav2", "uav3"]
    assert all(v["settle_time_s"] < 1.0 for v in report["vehicles"])
    assert report["plant"]["steps"] == "1000" and report["plant"]["vehicles"] == "3"
    assert (out / "fleet.png").is_file() and (out / "uav3" / "position.png").is_file()
    starts = grid_starts(3, 3.0)
    for i in (1, 2):
        alone = tmp_path / f"alone{i}"
        starts_file = tmp_path / f"start{i}.toml"
        starts_file.write_text(f"positions = [{list(starts[i])}]\n")
        port = free_udp_port()
        plant = start_plant(
            daemons, port, "--scenario", "2", "--seed", str(5 + i), "--starts",
            str(starts_file), "--duration", SECONDS, "--out", str(alone),
        )  # fmt: skip
        controller = start_controller(
            daemons, port, "--scenario", "2", "--trajectory", "helix", "--duration", SECONDS,
            "--no-zenoh", "--out", str(alone),
        )  # fmt: skip
        assert controller.finish(timeout=60)[0] == 0 and plant.finish(timeout=10)[0] == 0
        mine = np.load(out / f"uav{i + 1}" / TRUTH_FILE)
        single = np.load(alone / TRUTH_FILE)
        assert np.array_equal(mine["position"], single["position"])
        assert np.array_equal(mine["attitude"], single["attitude"])
        assert np.abs(mine["position"][0] - starts[i]).max() < 1e-12  # it started there


def test_a_realtime_fleet_of_three_stays_on_its_paths(tmp_path):
    """Real time, three vehicles, 6 s: every vehicle's helix (from its own start) flown
    within 2 mm RMS after 3 s, by the plant's truth."""
    out = tmp_path / "fleet"
    up = subprocess.run(
        [*CLI, "up", "--vehicles", "3", "--realtime", "--duration", "6", "--gcs", "none",
         "--json", "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert up.returncode == 0, up.stderr[-3000:]
    report = json.loads(up.stdout)
    print(f"\nplant: {report['plant']}")
    for k, start in enumerate(grid_starts(3, 3.0)):
        rec = load(out / f"uav{k + 1}")
        err = rec["position_d"] - rec["position"]
        rms = np.sqrt(np.mean(err[rec["t"] >= 3.0] ** 2, axis=0))
        print(f"uav{k + 1}: RMS after 3 s {np.round(rms * 1e3, 2).tolist()} mm")
        assert rms.max() < 0.002
        assert np.abs(rec["position_d"][0] - (start[0] + 1.0, start[1], 1.0)).max() < 0.01


def test_send_addresses_one_vehicle_of_the_fleet(tmp_path):
    """`up --vehicles 3 --trajectory hover`: `quadctl send setpoint ... --vehicle uav3`
    through the fleet's router moves uav3 only."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    up = Daemon("up", "--vehicles", "3", "--trajectory", "hover", "--realtime", "--gcs", "none",
                "--zenoh-endpoint", endpoint, "--out", str(tmp_path / "fleet"))  # fmt: skip
    watchers: list[Client] = []
    try:
        up.wait_line(r"plant: uav3: controller at", timeout=30)
        time.sleep(2.0)  # flying
        watchers = [Client(endpoint, vehicle=f"uav{k}") for k in (1, 3)]
        sent = subprocess.run(
            [*CLI, "send", "setpoint", "6", "1", "2", "--vehicle", "uav3", "--zenoh-endpoint",
             endpoint, "--timeout", "5"],
            capture_output=True, text=True, timeout=30,
        )  # fmt: skip
        assert sent.returncode == 0, sent.stderr
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline:
            p = watchers[1].latest_state()["position"]
            if np.linalg.norm(np.array(p) - (6.0, 1.0, 2.0)) < 0.05:
                break
            time.sleep(0.1)
        else:
            raise AssertionError(f"uav3 not at the setpoint: {p}")
        first = watchers[0].latest_state()["position"]
        assert np.linalg.norm(np.array(first) - (0.0, 0.0, 0.0)) < 0.05  # uav1 stayed
    finally:
        for w in watchers:
            w.close()
        up.proc.send_signal(signal.SIGINT)
        try:
            up.proc.wait(60)  # stopped, then every vehicle's metrics and plots
        finally:
            up.kill()
