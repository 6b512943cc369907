"""Ground stations (issue 8): the real daemons in real time, on the ground, flown by MAVSDK
(the native C++ library in `pip install mavsdk`) and by MAVProxy headless, over UDP on
loopback, judged by the plant's true states and MAVSDK's own telemetry.

Each test starts a plant and a controller with `--on-ground` (disarmed, waiting), and a
MAVSDK ground station listening where the controller sends its telemetry.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from sitl_harness import (
    Client,
    Daemon,
    Listener,
    free_tcp_port,
    free_udp_port,
    start_controller,
    start_plant,
)

from bridge import schemas
from bridge.frames import LocalTangentPlane, geodetic_to_enu
from bridge.mavlink import mavlink2 as m2
from quadctl.flight.gcs.params import PARAMETERS
from quadctl.record import TRUTH_FILE

mavsdk = pytest.importorskip("mavsdk", reason="pip install mavsdk (in the test extra)")
from mavsdk.plugins.action.action import Action, ActionError  # noqa: E402
from mavsdk.plugins.mission.mission import (  # noqa: E402
    Mission,
    MissionError,
    MissionItem,
    MissionPlan,
)
from mavsdk.plugins.offboard.offboard import Offboard, PositionNedYaw  # noqa: E402
from mavsdk.plugins.param.param import Param  # noqa: E402
from mavsdk.plugins.telemetry.telemetry import LandedState, Telemetry  # noqa: E402

LTP = LocalTangentPlane()
HOME = LTP.home


def wait_for(what: str, check, timeout: float, every: float = 0.05):
    """Poll `check()` until it returns something true (returned), or fail saying `what`."""
    deadline = time.monotonic() + timeout
    while True:
        value = check()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"not within {timeout:g} s: {what} (last: {value!r})")
        time.sleep(every)


class Vehicle:
    """A plant and a controller on the ground, and MAVSDK connected to them."""

    def __init__(self, daemons, tmp_path, *controller_args: str):
        gcs_port, plant_port = free_udp_port(), free_udp_port()
        self.zenoh = f"tcp/127.0.0.1:{free_tcp_port()}"
        self.plant = start_plant(daemons, plant_port, "--realtime", "--out", str(tmp_path))
        self.controller = start_controller(
            daemons,
            plant_port,
            "--realtime",
            "--on-ground",
            "--zenoh-endpoint",
            self.zenoh,
            "--out",
            str(tmp_path),
            *controller_args,
            gcs=f"udpout:127.0.0.1:{gcs_port}",
        )
        config = mavsdk.Configuration.create_with_component_type(
            mavsdk.ComponentType.GROUND_STATION
        )
        self.sdk = mavsdk.Mavsdk(config)
        self.sdk.add_any_connection(f"udpin://127.0.0.1:{gcs_port}")
        self.system = self.sdk.first_autopilot(20.0)
        assert self.system is not None, self.controller.lines
        self.action = Action(self.system)
        self.telemetry = Telemetry(self.system)
        self.texts: list[str] = []
        self.telemetry.subscribe_status_text(lambda s, _ud: self.texts.append(s.text))
        wait_for("a position from the vehicle", lambda: self.position_ok(), 10.0)

    def position_ok(self) -> bool:
        return math.isfinite(self.telemetry.position().relative_altitude_m)

    def enu(self) -> np.ndarray:
        """Where MAVSDK sees the vehicle, in the world frame (ENU around home)."""
        p = self.telemetry.position()
        enu = geodetic_to_enu(p.latitude_deg, p.longitude_deg, p.absolute_altitude_m, HOME)
        return np.array(enu)

    def speed(self) -> float:
        vel = self.telemetry.velocity_ned()
        return math.sqrt(vel.north_m_s**2 + vel.east_m_s**2 + vel.down_m_s**2)

    def altitude(self) -> float:
        return self.telemetry.position().relative_altitude_m

    def take_off(self, height: float = 3.0) -> None:
        self.action.set_takeoff_altitude(height)
        self.action.arm()
        self.action.takeoff()
        wait_for("in the air", lambda: self.telemetry.in_air(), 5.0)
        wait_for(f"at {height} m", lambda: abs(self.altitude() - height) < 0.05, 3.0 + 2.0 * height)

    def said(self, words: str) -> bool:
        return any(words in t for t in self.texts)

    def close(self) -> None:
        self.sdk.destroy()


@pytest.fixture
def vehicle(daemons, tmp_path):
    made: list[Vehicle] = []

    def make(*controller_args: str) -> Vehicle:
        v = Vehicle(daemons, tmp_path, *controller_args)
        made.append(v)
        return v

    yield make
    for v in made:
        v.close()


def test_takeoff_goto_hold_land_and_auto_disarm(vehicle):
    """Refused while disarmed (with the reason); armed, to 3 m, 6 m north-east, hold, land:
    on the ground and disarmed on its own 2 s later, MAVSDK's in_air and armed agreeing."""
    v = vehicle()
    t = v.telemetry
    assert not t.armed() and t.landed_state() == LandedState.ON_GROUND
    with pytest.raises(ActionError):
        v.action.takeoff()
    wait_for("the refusal's reason", lambda: v.said("not armed"), 2.0)
    v.take_off(3.0)
    wait_for("hold after the takeoff (as PX4)", lambda: t.flight_mode().name == "HOLD", 2.0)
    goal = np.array((6.0, 6.0, 3.0))
    target = LTP.to_geodetic(*goal)
    v.action.goto_location(target[0], target[1], target[2], float("nan"))
    wait_for("half way", lambda: np.linalg.norm(v.enu() - goal) < 4.0, 10.0)
    v.action.hold()  # stops where it is (braking), short of the goto
    wait_for("stopped", lambda: v.speed() < 0.03, 5.0)
    held = v.enu()
    assert np.linalg.norm(held - goal) > 1.0
    time.sleep(1.0)
    assert np.linalg.norm(v.enu() - held) < 0.02  # holding, not drifting
    v.action.goto_location(target[0], target[1], target[2], float("nan"))
    wait_for("at the goto", lambda: np.linalg.norm(v.enu() - goal) < 0.05, 20.0)
    wait_for("stopped there", lambda: v.speed() < 0.03, 5.0)
    v.action.land()
    wait_for("landed", lambda: not t.in_air(), 15.0)
    landed_at = time.monotonic()
    wait_for("disarmed by itself", lambda: not t.armed(), 4.0)
    assert 1.5 < time.monotonic() - landed_at < 3.5  # auto-disarm after 2 s on the ground
    rest = v.enu()
    assert abs(rest[2]) < 0.05 and np.linalg.norm(rest[:2] - goal[:2]) < 0.05  # straight down


def test_a_mission_flown_to_completion_and_one_outside_the_volume_refused(vehicle):
    """A 4-item mission (MAVSDK uploads it as MISSION_ITEM_INT): downloaded as sent,
    started from the ground (PX4's mission takeoff), flown to `is_mission_finished`, every
    waypoint passed within its acceptance radius. A mission with an item 200 m up is
    refused and the old one kept."""
    v = vehicle()
    mission = Mission(v.system)
    corners = [(0.0, 0.0, 3.0), (5.0, 0.0, 4.0), (5.0, 5.0, 4.0), (0.0, 5.0, 3.0)]
    items = []
    for x, y, z in corners:
        lat, lon, _ = LTP.to_geodetic(x, y, 0.0)
        items.append(
            MissionItem(
                latitude_deg=lat,
                longitude_deg=lon,
                relative_altitude_m=z,
                speed_m_s=2.0,
                is_fly_through=True,
                acceptance_radius_m=0.3,
            )
        )
    mission.upload_mission(MissionPlan(items))
    back = mission.download_mission().mission_items
    assert len(back) == 4
    for sent, got in zip(items, back, strict=True):
        assert got.latitude_deg == pytest.approx(sent.latitude_deg, abs=1e-7)
        assert got.relative_altitude_m == pytest.approx(sent.relative_altitude_m, abs=1e-3)
    high = MissionItem(
        latitude_deg=items[2].latitude_deg,
        longitude_deg=items[2].longitude_deg,
        relative_altitude_m=200.0,
        speed_m_s=2.0,
        is_fly_through=True,
    )
    far = [*items[:2], high]
    with pytest.raises(MissionError):
        mission.upload_mission(MissionPlan(far))
    wait_for("why", lambda: v.said("flight volume"), 2.0)
    assert len(mission.download_mission().mission_items) == 4  # the old one stands

    v.action.arm()
    mission.start_mission()
    reached = []
    deadline = time.monotonic() + 40.0
    while not mission.is_mission_finished():
        assert time.monotonic() < deadline, "mission not finished in 40 s"
        reached.append(v.enu())
        time.sleep(0.05)
    path = np.array(reached)
    for corner in corners:
        assert np.linalg.norm(path - corner, axis=1).min() < 0.3, corner
    assert mission.mission_progress().current == 4


def test_parameters_listed_set_with_effect_refused_and_saved(vehicle, tmp_path):
    """All parameters listed (REAL32, MAVSDK finds every index); a set is read back and
    changes the flight (MPC_XY_CRUISE: the goto's speed); an impossible value is refused
    (the old one stays, a STATUSTEXT says why); the file given with --params keeps them."""
    params_file = tmp_path / "params.toml"
    v = vehicle("--params", str(params_file))
    param = Param(v.system)
    every = param.get_all_params()
    names = {p.name for p in every.float_params}
    assert {"ATT_GAMMA_R", "POS_ALPHA1", "MPC_XY_CRUISE", "MIS_TAKEOFF_ALT"} <= names
    assert len(every.float_params) == len(PARAMETERS) and not every.int_params
    param.set_param_float("MPC_XY_CRUISE", 1.5)
    assert param.get_param_float("MPC_XY_CRUISE") == pytest.approx(1.5)
    with pytest.raises(Exception):  # noqa: B017 - MAVSDK's ParamError, whatever its result
        param.set_param_float("MPC_TILTMAX_AIR", 120.0)
    assert param.get_param_float("MPC_TILTMAX_AIR") == pytest.approx(35.0, abs=30.0)
    wait_for("why", lambda: v.said("MPC_TILTMAX_AIR"), 2.0)
    assert "MPC_XY_CRUISE = 1.5" in params_file.read_text()
    assert "MPC_TILTMAX_AIR" not in params_file.read_text()

    v.take_off(2.0)
    target = LTP.to_geodetic(10.0, 0.0, 2.0)
    speeds = []
    v.action.goto_location(target[0], target[1], target[2], float("nan"))
    deadline = time.monotonic() + 20.0
    while np.linalg.norm(v.enu() - (10.0, 0.0, 2.0)) > 0.1:
        assert time.monotonic() < deadline
        vel = v.telemetry.velocity_ned()
        speeds.append(math.hypot(vel.north_m_s, vel.east_m_s))
        time.sleep(0.05)
    assert max(speeds) == pytest.approx(1.5, abs=0.1)  # cruise: 1.5 m/s, not the default

    # In flight, a gain set bumplessly: no jump in the position (once the vehicle has
    # settled at the waypoint: still arriving, it drifts by a few cm on a busy machine).
    wait_for("stopped there", lambda: v.speed() < 0.03, 5.0)
    time.sleep(1.0)
    wait_for("settled there", lambda: v.speed() < 0.01, 5.0)
    before = v.enu()
    param.set_param_float("POS_ALPHA1", 2.0 * param.get_param_float("POS_ALPHA1"))
    time.sleep(1.0)
    assert np.linalg.norm(v.enu() - before) < 0.02


def test_offboard_position_setpoints(vehicle):
    """Offboard (6, 0) with position setpoints streamed by MAVSDK (it resends the last one
    at 20 Hz): flown there; refused before any setpoint is streaming, and on the ground."""
    v = vehicle()
    offboard = Offboard(v.system)
    v.take_off(2.0)
    with pytest.raises(Exception):  # noqa: B017 - OffboardError: nothing streaming yet
        offboard.start()
    offboard.set_position_ned(PositionNedYaw(north_m=3.0, east_m=-2.0, down_m=-4.0, yaw_deg=90.0))
    offboard.start()
    wait_for("offboard", lambda: v.telemetry.flight_mode().name == "OFFBOARD", 2.0)
    wait_for("at the setpoint", lambda: np.linalg.norm(v.enu() - (-2.0, 3.0, 4.0)) < 0.1, 15.0)
    heading = v.telemetry.heading().heading_deg
    assert heading == pytest.approx(90.0, abs=2.0)
    offboard.set_position_ned(PositionNedYaw(north_m=0.0, east_m=0.0, down_m=-2.0, yaw_deg=0.0))
    wait_for("back over home", lambda: np.linalg.norm(v.enu() - (0.0, 0.0, 2.0)) < 0.1, 15.0)
    offboard.stop()
    wait_for("holding", lambda: v.telemetry.flight_mode().name == "HOLD", 3.0)


def test_a_zenoh_command_to_a_disarmed_vehicle_is_refused_and_status_names_the_route(vehicle):
    """Zenoh and MAVLink end in the same commander: disarmed, a zenoh setpoint is refused
    with that reason; armed and in the air, it is flown, and zenoh's status says the
    command came over zenoh, while the takeoff came over MAVLink."""
    v = vehicle()
    client = Client(v.zenoh)
    try:
        ok, error = client.ask("setpoint", schemas.encode_setpoint((1.0, 0.0, 2.0)))
        assert not ok and "not armed" in error
        v.take_off(2.0)
        ok, error = client.ask("setpoint", schemas.encode_setpoint((1.0, 1.0, 2.5)))
        assert ok, error
        wait_for("at the zenoh setpoint", lambda: np.linalg.norm(v.enu() - (1, 1, 2.5)) < 0.1, 10)
        routes = [s.get("route") for s in client.status if s["event"] == "accepted"]
        assert routes[-1] == "zenoh" and "mavlink" in routes, client.status
        wait_for("posctl", lambda: v.telemetry.flight_mode().name == "POSCTL", 2.0)
    finally:
        client.close()


# --- MAVProxy -----------------------------------------------------------------------------

WAYPOINTS = [(0.0, 0.0, 3.0), (4.0, 0.0, 3.0), (4.0, 4.0, 3.0), (0.0, 4.0, 3.0)]


def test_mavproxy_loads_and_flies_the_mission(daemons, tmp_path):
    """MAVProxy headless as the second real client: `wp load` (QGC WPL 110: a takeoff,
    three waypoints, a land), `arm throttle`, `mode 4` (PX4's AUTO: the mission); the plant's
    truth passes every waypoint and ends on the ground, disarmed."""
    pytest.importorskip("MAVProxy", reason="pip install --no-deps mavproxy (the README says)")
    lines = ["QGC WPL 110", "0\t1\t3\t22\t0\t0\t0\t0\t0\t0\t3.0\t1"]  # take off to 3 m
    for k, (x, y, z) in enumerate(WAYPOINTS[1:], start=1):
        lat, lon, _ = LTP.to_geodetic(x, y, 0.0)
        lines.append(f"{k}\t0\t3\t16\t0\t0.3\t0\t0\t{lat:.8f}\t{lon:.8f}\t{z:.2f}\t1")
    lines.append(f"{len(WAYPOINTS)}\t0\t3\t21\t0\t0\t0\t0\t0\t0\t0\t1")  # land here
    plan = tmp_path / "square.txt"
    plan.write_text("\n".join(lines) + "\n")

    gcs_port, plant_port = free_udp_port(), free_udp_port()
    proxy = subprocess.Popen(
        [sys.executable, "-m", "MAVProxy.mavproxy", "--master", f"udpin:127.0.0.1:{gcs_port}",
         "--default-modules=", "--source-system", "255"],
        cwd=tmp_path, env={**os.environ, "HOME": str(tmp_path)}, text=True,
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
    )  # fmt: skip
    said: list[str] = []
    reader = threading.Thread(target=lambda: said.extend(proxy.stdout), daemon=True)
    reader.start()
    try:
        plant = start_plant(daemons, plant_port, "--realtime", "--out", str(tmp_path))
        controller = start_controller(
            daemons, plant_port, "--realtime", "--on-ground", "--no-zenoh", "--out",
            str(tmp_path), gcs=f"udpout:127.0.0.1:{gcs_port}",
        )  # fmt: skip

        def type_(command: str) -> None:
            proxy.stdin.write(command + "\n")
            proxy.stdin.flush()

        wait_for("MAVProxy sees the vehicle", lambda: any("online" in s for s in said), 20.0)
        for command in ("module load wp", "module load mode", "module load arm"):
            type_(command)
        time.sleep(1.0)
        type_(f"wp load {plan}")
        wait_for("the mission sent", lambda: any("Sent all" in s or "sent all" in s.lower()
                                                  for s in said), 15.0)  # fmt: skip
        type_("arm throttle")
        wait_for("armed", lambda: any("ARMED" in s for s in said), 5.0)
        type_("mode 4")
        wait_for("landed at the end", lambda: any("DISARMED" in s for s in said), 60.0)
        type_("exit")
        plant.stop(signal.SIGINT)  # writes the true states
        controller.stop(signal.SIGINT)
    finally:
        proxy.terminate()
        try:
            proxy.wait(5)
        except subprocess.TimeoutExpired:
            proxy.kill()
    truth = np.load(tmp_path / TRUTH_FILE)
    path = truth["position"]
    for corner in WAYPOINTS[1:]:
        assert np.linalg.norm(path - corner, axis=1).min() < 0.3, corner
    assert path[:, 2].max() == pytest.approx(3.0, abs=0.1)
    end = path[-1]
    assert abs(end[2]) < 0.01 and np.linalg.norm(end[:2] - WAYPOINTS[-1][:2]) < 0.1


def test_up_on_ground_waits_disarmed_for_a_ground_station(tmp_path):
    """`quadctl up --on-ground`: real time, on the ground, disarmed, in HOLD, telling the
    GCS so (landed state ON_GROUND, STANDBY, a 3-D fix, home where it stands)."""
    gcs = Listener()
    up = Daemon("up", "--on-ground", "--gcs", f"udpout:127.0.0.1:{gcs.port}", "--out",
                str(tmp_path / "run"))  # fmt: skip
    try:
        wait_for("telemetry", lambda: any(m.get_type() == "HOME_POSITION" for m in gcs.messages),
                 20.0)  # fmt: skip
        time.sleep(1.5)
        up.stop(signal.SIGINT)
    finally:
        up.kill()
        seen = gcs.close()
    heartbeats = [m for m in seen if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1]
    assert heartbeats and all(not m.base_mode & m2.MAV_MODE_FLAG_SAFETY_ARMED for m in heartbeats)
    assert {m.custom_mode for m in heartbeats} == {4 << 16 | 3 << 24}  # AUTO.LOITER (hold)
    assert {m.system_status for m in heartbeats} == {m2.MAV_STATE_STANDBY}
    landed = {m.landed_state for m in seen if m.get_type() == "EXTENDED_SYS_STATE"}
    assert landed == {m2.MAV_LANDED_STATE_ON_GROUND}
    fixes = [m for m in seen if m.get_type() == "GPS_RAW_INT"]
    assert fixes and all(m.fix_type == m2.GPS_FIX_TYPE_3D_FIX for m in fixes)
    home = next(m for m in seen if m.get_type() == "HOME_POSITION")
    assert (home.latitude, home.longitude) == (round(HOME.lat_deg * 1e7), round(HOME.lon_deg * 1e7))
    positions = [m for m in seen if m.get_type() == "LOCAL_POSITION_NED"]
    assert max(abs(m.z) for m in positions) < 1e-3  # resting on the ground, not sinking
