"""The zenoh interface of SPEC §5 against the real daemons in lockstep, on loopback."""

from __future__ import annotations

import itertools
import json
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import zenoh
from sitl_harness import (
    CLI,
    Client,
    free_tcp_port,
    free_udp_port,
    start_controller,
    start_plant,
)

from bridge import schemas
from quadctl.record import load

VEHICLE = "uav1"
KEYS = schemas.keys(VEHICLE)


@dataclass
class Flight:
    controller: object  # sitl_harness.Daemon
    client: Client
    endpoint: str
    out: Path

    def finish(self) -> dict:
        """Stop the controller (SIGINT); its record."""
        self.controller.stop(signal.SIGINT)
        return load(self.out)


@pytest.fixture
def flight(daemons, tmp_path):
    """Plant (lockstep, open-ended) + controller hovering at the origin, zenoh on a free
    port, and a zenoh client of it."""
    port, endpoint = free_udp_port(), f"tcp/127.0.0.1:{free_tcp_port()}"
    start_plant(daemons, port)
    out = tmp_path / "run"
    controller = start_controller(
        daemons,
        port,
        "--zenoh-endpoint",
        endpoint,
        "--out",
        str(out),
        "--vehicle",
        VEHICLE,
    )
    controller.wait_line("controller: zenoh on")
    controller.wait_line("controller: plant")
    client = Client(endpoint)
    try:
        client.latest_state()  # flying
        yield Flight(controller, client, endpoint, out)
    finally:
        client.close()


def send(endpoint: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*CLI, "send", *args, "--zenoh-endpoint", endpoint],
        capture_output=True,
        text=True,
        timeout=60,
    )


def off_the_legs(points: np.ndarray, vertices) -> np.ndarray:
    """Each point's distance from the polyline through `vertices`."""
    best = np.full(len(points), np.inf)
    for a, b in itertools.pairwise(np.asarray(vertices, dtype=float)):
        u = np.clip((points - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(points - (a + u[:, None] * (b - a)), axis=1))
    return best


def test_waypoints_from_quadctl_send_are_each_passed(flight):
    f = flight
    points = [(2.0, 0.0, 2.0), (2.0, 2.0, 3.0), (0.0, 2.0, 2.0)]
    args = [a for p in points for a in ("--point", *map(str, p))]
    r = send(f.endpoint, "waypoints", *args, "--speed", "1.5")
    assert r.returncode == 0, r.stderr
    assert "taken" in r.stdout
    f.client.wait_status("trajectory_finished", mode="waypoints")
    reached = [s["index"] for s in f.client.status if s["event"] == "waypoint_reached"]
    assert reached == [0, 1, 2]
    time.sleep(0.5)  # a few simulated seconds of hover at the last point
    rec = f.finish()
    p = rec["position"]
    for wp in points:  # corners are cut within the acceptance radius (0.2 m), the end is not
        assert np.linalg.norm(p - wp, axis=1).min() <= 0.2, wp
    assert np.linalg.norm(p[-1] - points[-1]) <= 0.05
    ref = rec["position_d"]  # the reference keeps to the legs from where it hovered
    assert off_the_legs(ref, [ref[0], *points]).max() <= 0.2
    assert f.controller.summary()["commands_accepted"] == "1"


def test_a_setpoint_changes_course_without_a_jump(flight):
    f = flight
    assert f.client.ask(
        "waypoints", schemas.encode_waypoints([((5.0, 0.0, 3.0), 0.0), ((5.0, 5.0, 3.0), 0.0)], 2.0)
    ) == (True, None)
    time.sleep(0.1)  # well into the first leg (lockstep runs ≈ 25× real time)
    assert f.client.ask("setpoint", schemas.encode_setpoint((-2.0, 1.0, 1.0), yaw=0.5)) == (
        True,
        None,
    )
    f.client.wait_status("trajectory_finished", mode="setpoint")
    time.sleep(0.3)
    rec = f.finish()
    dt = float(rec["meta_dt"])
    dp = np.abs(np.diff(rec["position_d"], axis=0)).max()
    dv = np.abs(np.diff(rec["velocity_d"], axis=0)).max()
    assert dp <= 5.0 * dt * 1.05  # never faster than the 5 m/s limit: no jump
    assert dv <= 4.0 * dt * 1.5  # acceleration bounded by the 4 m/s² limit
    assert np.linalg.norm(rec["position"][-1] - (-2.0, 1.0, 1.0)) <= 0.05


BAD = [
    ("setpoint", b"not json", "<payload>"),
    ("setpoint", b'{"position":[1,2]}', "position"),
    ("setpoint", b'{"position":[1,2,3],"colour":1}', "colour"),
    ("setpoint", b'{"position":[1,2,NaN]}', "position[2]"),
    ("setpoint", b'{"position":[1,2,"3"]}', "position[2]"),
    ("setpoint", b'{"yaw":0}', "position"),
    ("setpoint", b'{"position":[1,2,-1]}', "position[2]"),
    ("setpoint", b'{"position":[101,0,5]}', "position[0]"),
    ("waypoints", b'{"waypoints":[]}', "waypoints"),
    ("waypoints", schemas.encode_waypoints([((0.0, 0.0, 1.0), 0.0)] * 1001, 1.0), "waypoints"),
    ("waypoints", b'{"waypoints":[{"position":[1,1,1]}],"speed":0}', "speed"),
    ("waypoints", b'{"waypoints":[{"position":[1,1,1e999]}]}', "waypoints[0].position[2]"),
    ("trajectory", b'{"type":"loop"}', "type"),
    ("trajectory", b'{"type":"hover","position":[0,0,200]}', "position[2]"),
]


def test_bad_payloads_are_refused_by_field_and_the_vehicle_keeps_tracking(flight):
    f = flight
    assert f.client.ask("setpoint", schemas.encode_setpoint((1.0, 1.0, 2.0))) == (True, None)
    f.client.wait_status("trajectory_finished", mode="setpoint")
    for kind, payload, field in BAD:
        ok, error = f.client.ask(kind, payload)
        assert not ok and error.startswith(f"{field}:"), (payload, error)
    f.client.session.put(KEYS.setpoint, b'{"position":"up"}')  # a put: no answer, a status
    f.client.wait_status(
        "rejected", kind="setpoint", error="position: expected an array of 3 numbers, got string"
    )
    state = f.client.latest_state()
    assert state["mode"] == "setpoint"
    assert np.linalg.norm(np.array(state["position"]) - (1.0, 1.0, 2.0)) < 0.05
    sliding = state["sliding"]  # the law's internals (issue 12), hovering in scenario I
    print(f"\nsliding: {sliding}")
    assert sliding["beta_outer"] == 2.5 and sliding["boundary_outer"] == 0.5
    assert sliding["reaching_outer"] and sliding["reaching_inner"]
    assert max(map(abs, sliding["disturbance_outer"])) < 0.5
    assert max(map(abs, sliding["surface"])) < 0.5 and 0.5 < sliding["inside_outer"] <= 1.0
    f.finish()
    assert int(f.controller.summary()["commands_rejected"]) == len(BAD) + 1


def test_waypoints_from_a_file(flight, tmp_path):
    f = flight
    good = tmp_path / "mission.json"
    good.write_text(
        json.dumps(
            {
                "waypoints": [{"position": [1, 1, 1], "yaw": 0.5}, {"position": [0, 1, 1]}],
                "speed": 2.0,
            }
        )
    )
    r = send(f.endpoint, "waypoints", str(good))
    assert r.returncode == 0, r.stderr
    bad = tmp_path / "bad.json"
    bad.write_text('{"waypoints":[{"position":[1,1,1]},{"position":[0,1]}]}')
    r = send(f.endpoint, "waypoints", str(bad))
    assert r.returncode == 1
    assert "waypoints[1].position: expected 3 numbers, got 2" in r.stderr
    f.client.wait_status("trajectory_finished", mode="waypoints")


def test_refusal_from_the_command_line_exits_1(flight):
    f = flight
    r = send(f.endpoint, "setpoint", "0", "0", "-3")
    assert r.returncode == 1
    assert "position[2]" in r.stderr


def test_a_second_senders_command_is_taken(flight):
    f = flight
    assert f.client.ask("setpoint", schemas.encode_setpoint((0.0, 0.0, 1.0))) == (True, None)
    r = send(f.endpoint, "trajectory", "hover", "--position", "1", "-1", "1.5")  # another peer
    assert r.returncode == 0, r.stderr
    f.client.wait_status("trajectory_finished", mode="hover")
    time.sleep(0.3)
    rec = f.finish()
    assert np.linalg.norm(rec["position"][-1] - (1.0, -1.0, 1.5)) <= 0.05


def test_a_late_subscriber_receives_state(flight):
    f = flight
    time.sleep(1.0)
    late = Client(f.endpoint)
    try:
        state = late.latest_state()
        assert set(schemas.STATE_KEYS) <= set(state)
        assert state["mode"] == "hover" and len(state["attitude"]) == 3
    finally:
        late.close()
    r = subprocess.run(
        [*CLI, "watch", "--count", "3", "--zenoh-endpoint", f.endpoint],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("hover") == 3


def test_state_is_published_at_20_hz_or_more(flight):
    f = flight
    n0 = len(f.client.states)
    time.sleep(2.0)
    assert (len(f.client.states) - n0) / 2.0 >= 20.0


def test_the_alive_token_goes_when_the_controller_stops(flight):
    f = flight
    events = []
    sub = f.client.session.liveliness().declare_subscriber(
        KEYS.alive, lambda s: events.append(s.kind), history=True
    )
    try:
        deadline = time.monotonic() + 10
        while zenoh.SampleKind.PUT not in events and time.monotonic() < deadline:
            time.sleep(0.02)
        assert zenoh.SampleKind.PUT in events
        f.controller.stop(signal.SIGTERM)
        deadline = time.monotonic() + 10
        while zenoh.SampleKind.DELETE not in events and time.monotonic() < deadline:
            time.sleep(0.02)
        assert events[-1] == zenoh.SampleKind.DELETE
    finally:
        sub.undeclare()


def test_send_without_a_controller_exits_2():
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    r = send(endpoint, "setpoint", "0", "0", "1", "--timeout", "1")
    assert r.returncode == 2
    assert "no controller answered" in r.stderr


def test_the_controller_publishes_its_schemas_with_its_flight_volume(daemons):
    """quadctl/<v>/schema answers with the JSON Schema of every payload, its positions
    bounded by this controller's --flight-volume, and the controller judges as it says."""
    from jsonschema import Draft202012Validator

    port, endpoint = free_udp_port(), f"tcp/127.0.0.1:{free_tcp_port()}"
    start_plant(daemons, port)
    controller = start_controller(
        daemons, port, "--zenoh-endpoint", endpoint, "--flight-volume", "5,5,0.5,10"
    )
    controller.wait_line("controller: zenoh on")
    volume = schemas.FlightVolume(5, 5, 0.5, 10)
    client = Client(endpoint)
    try:
        client.latest_state()
        replies = [r.ok for r in client.session.get(KEYS.schema, timeout=5.0) if r.ok]
        assert len(replies) == 1 and str(replies[0].key_expr) == KEYS.schema
        published = json.loads(replies[0].payload.to_bytes())
        assert published == schemas.json_schemas(volume)
        setpoint = Draft202012Validator(published["setpoint"])
        inside, above = (1.0, -1.0, 9.0), (1.0, -1.0, 20.0)  # 20 m: inside the default volume
        for position, taken in ((inside, True), (above, False)):
            payload = schemas.encode_setpoint(position)
            assert setpoint.is_valid(json.loads(payload)) is taken
            ok, error = client.ask("setpoint", payload)
            assert ok is taken, error
    finally:
        client.close()
    r = subprocess.run(
        [*CLI, "schema", "setpoint", "--live", "--zenoh-endpoint", endpoint, "--timeout", "10"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == schemas.json_schemas(volume)["setpoint"]
