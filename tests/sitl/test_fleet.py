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
    Listener,
    free_tcp_port,
    free_udp_port,
    report_violations,
    start_controller,
    start_plant,
)

from bridge import schemas
from plant.daemon import fleet_url, grid_starts
from quadctl.cli.up import arrangement, placement
from quadctl.processes import usable_cpus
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
    assert report["plant"]["steps"] == 1000 and report["plant"]["vehicles"] == 3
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


def test_one_controller_process_flies_the_fleet_as_a_process_each_does(tmp_path):
    """The fleet's controllers in one process (`up`'s default: `controller --vehicles 2`)
    and as a process each fly bit-identical truths (lockstep, scenario II); the one
    process writes each vehicle's tlog and record under OUT/uav<i>/ and its GCS telemetry
    reaches one 14550-style link under system ids 1 and 2; `up` says which arrangement
    it flies."""
    gcs = Listener()
    truths = {}
    try:
        for processes in ("one", "each"):
            out = tmp_path / processes
            up = subprocess.run(
                [*CLI, "up", "--vehicles", "2", "--scenario", "2", "--seed", "3", "--duration",
                 SECONDS, "--gcs", f"udpout:127.0.0.1:{gcs.port}", "--json", "--out", str(out),
                 "--controller-processes", processes],
                capture_output=True, text=True, timeout=180,
            )  # fmt: skip
            assert up.returncode == 0, up.stderr[-3000:]
            assert f"up: {arrangement(processes, 2)}" in up.stderr  # said, as run
            assert [v["name"] for v in json.loads(up.stdout)["vehicles"]] == ["uav1", "uav2"]
            truths[processes] = [np.load(out / f"uav{k}" / TRUTH_FILE) for k in (1, 2)]
            for k in (1, 2):
                assert (out / f"uav{k}" / "flight.tlog").stat().st_size > 100_000
                assert len(load(out / f"uav{k}")["t"]) == 1000
    finally:
        messages = gcs.close()
    for one, each in zip(truths["one"], truths["each"], strict=True):
        assert np.array_equal(one["position"], each["position"])
        assert np.array_equal(one["attitude"], each["attitude"])
    beats = {m.get_srcSystem() for m in messages if m.get_type() == "HEARTBEAT"}
    assert beats == {1, 2}


def test_a_fleet_controller_refuses_options_of_one_vehicle():
    """`controller --vehicles N`: --vehicle, a --tlog without {vehicle} and a listening
    --gcs name one vehicle: each is one line and exit 2, before any link is opened."""
    for extra, words in (
        (("--vehicle", "uav7"), "--vehicle names one vehicle"),
        (("--tlog", "flight.tlog"), "{vehicle}"),
        (("--gcs", "udpin:127.0.0.1:14550"), "must be a destination"),
    ):
        done = subprocess.run(
            [*CLI, "controller", "--vehicles", "3", "--no-zenoh", *extra],
            capture_output=True, text=True, timeout=30,
        )  # fmt: skip
        assert done.returncode == 2 and words in done.stderr, done.stderr
        assert len(done.stderr.strip().splitlines()) == 1


def test_a_realtime_fleet_of_five_stays_on_its_paths(tmp_path):
    """Real time, five vehicles (their controllers in one process) at 250 Hz, 6 s: every
    vehicle's helix (from its own start) flown within 1 cm RMS after 3 s, by the plant's
    truth (0.8-0.9 mm here, 50-63 % of the periods commanded). At 500 Hz five are this
    2-core machine's margin (11-44 % of the periods commanded, one run in six over 1 cm:
    README, bench_fleet); the rate halves both processes' work."""
    out = tmp_path / "fleet"
    up = subprocess.run(
        [*CLI, "up", "--vehicles", "5", "--realtime", "--rate", "250", "--duration", "6",
         "--gcs", "none", "--json", "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert up.returncode == 0, up.stderr[-3000:]
    cpus = usable_cpus()
    if len(cpus) >= 2:  # the plant kept apart from the controllers, and said
        assert f"up: {placement((cpus[0], cpus[1:]))}" in up.stderr
    report = json.loads(up.stdout)
    assert report_violations(report, "up_fleet_report") == []  # the real-time keys typed too
    print(f"\nplant: {report['plant']}")
    for k, start in enumerate(grid_starts(5, 3.0)):
        rec = load(out / f"uav{k + 1}")
        err = rec["position_d"] - rec["position"]
        rms = np.sqrt(np.mean(err[rec["t"] >= 3.0] ** 2, axis=0))
        print(f"uav{k + 1}: RMS after 3 s {np.round(rms * 1e3, 2).tolist()} mm")
        assert rms.max() < 0.01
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
        table = subprocess.run(
            [*CLI, "watch", "--fleet", "--count", "2", "--zenoh-endpoint", endpoint],
            capture_output=True, text=True, timeout=30,
        )  # fmt: skip
        assert table.returncode == 0, table.stderr
        rows = [r for r in table.stdout.splitlines() if r.startswith("uav")]
        assert {r.split()[0] for r in rows} == {"uav1", "uav2", "uav3"}
        first_row = next(r for r in rows if r.startswith("uav1"))
        assert first_row.endswith("uav2 3.00 m")  # its nearest neighbour on the grid
    finally:
        for w in watchers:
            w.close()
        up.close()  # stopped, then every vehicle's metrics and plots


def send(endpoint: str, vehicle: str, *point: float) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*CLI, "send", "setpoint", *map(str, point), "--vehicle", vehicle, "--zenoh-endpoint",
         endpoint, "--timeout", "5"],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip


def test_separation_events_conflicting_plans_and_a_router_restart(daemons, tmp_path):
    """A fleet of 2 at its own router. A plan that would bring uav1 within 1 m of uav2's
    is refused naming uav2 and the time; a vehicle seen within 1 m (a third one, published
    here) is a `separation` event naming it, and its plan blocks a command too; the router
    restarted mid-flight: the fleet keeps flying and `send` is acknowledged again."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = daemons("router", "--listen", endpoint)
    router.wait_line("router: .* listening")
    up = Daemon("up", "--vehicles", "2", "--trajectory", "hover", "--realtime", "--gcs", "none",
                "--zenoh-connect", endpoint, "--out", str(tmp_path / "fleet"))  # fmt: skip
    watcher = None
    try:
        up.wait_line(r"plant: uav2: controller at", timeout=30)
        time.sleep(2.0)
        watcher = Client(endpoint, vehicle="uav1")
        assert send(endpoint, "uav2", 3, 0, 2).returncode == 0  # up from its grid point
        time.sleep(1.5)  # its plan published
        mate = watcher.latest_state()  # its fleet-mate, flown by the same process
        assert mate["nearest"]["vehicle"] == "uav2", mate.get("nearest")
        refused = send(endpoint, "uav1", 3, 0.5, 2)
        assert refused.returncode == 1 and "uav2" in refused.stderr, refused.stderr
        assert "t = " in refused.stderr
        assert send(endpoint, "uav1", 0, 0, 2).returncode == 0  # straight up: clear

        # a third vehicle, "ghost", as its controller would publish it
        pub_state = watcher.session.declare_publisher("quadctl/ghost/state")
        pub_plan = watcher.session.declare_publisher("quadctl/ghost/plan")
        ghost = (0.5, 0.0, 2.0)
        for _ in range(20):
            pub_state.put(schemas.encode_state(0.0, ghost, (0,) * 3, (0,) * 3, ghost, (0,) * 3,
                                               "hover"))  # fmt: skip
            pub_plan.put(schemas.encode_plan([(0.0, 0.0, -3.0, 2.0), (1e6, 0.0, -3.0, 2.0)]))
            time.sleep(0.05)
        event = watcher.wait_status("separation", timeout=5.0)
        assert event["vehicle"] == "ghost" and event["distance_m"] < 1.0
        state = watcher.latest_state()
        assert state["nearest"]["vehicle"] == "ghost"
        blocked = send(endpoint, "uav1", 0, -3, 2)
        assert blocked.returncode == 1 and "ghost" in blocked.stderr, blocked.stderr
        pub_state.undeclare()
        pub_plan.undeclare()
        watcher.close()
        watcher = None

        router.stop(signal.SIGINT)
        time.sleep(1.0)
        router = daemons("router", "--listen", endpoint)
        router.wait_line("router: .* listening")
        restarted = time.monotonic()
        while True:
            answer = send(endpoint, "uav2", 3, 0, 3)
            if answer.returncode == 0:
                break
            assert time.monotonic() - restarted < 5.0, answer.stderr
        assert time.monotonic() - restarted < 5.0
        assert not any("failsafe" in line for line in up.lines)  # flying all along
    finally:
        if watcher is not None:
            watcher.close()
        up.close()  # stopped, then every vehicle's metrics and plots


def test_real_time_priority_is_refused_where_it_would_starve_a_core():
    """--rt-priority: only in real time, and only with a short busy-wait (SCHED_FIFO
    spinning the whole period would take the core from the controllers)."""
    for extra, words in (
        ((), "--rt-priority is for --realtime"),
        (("--realtime",), "starves the rest of its core"),
    ):
        done = subprocess.run(
            [*CLI, "plant", "--listen", f"udpin:127.0.0.1:{free_udp_port()}", "--rt-priority",
             "10", *extra],
            capture_output=True, text=True, timeout=30,
        )  # fmt: skip
        assert done.returncode == 2 and words in done.stderr, done.stderr
        assert len(done.stderr.strip().splitlines()) == 1
