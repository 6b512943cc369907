"""Ground-station services (issue 8): command → COMMAND_ACK latency and mission upload time.

    python bench/bench_gcs.py [--commands 300] [--items 100]

Plant and controller run as processes on loopback (real time at 500 Hz, `--on-ground`:
disarmed on the ground); this process is a pymavlink ground station on a UDP socket.
- Commands: `--commands` COMMAND_LONGs, one every 20 ms, each a new request (alternately
  SET_MESSAGE_INTERVAL of two messages, which the vehicle executes and acknowledges, and a
  refused NAV_TAKEOFF: DENIED with its STATUSTEXT), timed from send to its COMMAND_ACK.
- Mission upload: `--items` waypoints, MISSION_COUNT → every MISSION_REQUEST_INT answered
  at once → MISSION_ACK, timed whole, five times; then the same mission by MAVSDK's
  `upload_mission` (its own protocol engine, with its own pacing), if installed.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as m2

from bridge.frames import LocalTangentPlane

CLI = [sys.executable, "-m", "quadctl"]
LTP = LocalTangentPlane()


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Station:
    """A GCS socket: frames out to the vehicle, messages in."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.5)
        self.mav = m2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parser = m2.MAVLink(None)
        self.vehicle: tuple | None = None

    def wait_vehicle(self, timeout: float = 20.0) -> None:
        deadline = time.monotonic() + timeout
        while self.vehicle is None:
            if time.monotonic() > deadline:
                raise SystemExit("bench_gcs: no heartbeat from the controller")
            self.receive(lambda m: m.get_type() == "HEARTBEAT", 1.0)

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.vehicle)

    def receive(self, match, timeout: float):
        """The first message `match` accepts within `timeout`, or None."""
        deadline = time.perf_counter() + timeout
        while time.perf_counter() < deadline:
            try:
                data, address = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            if self.vehicle is None:
                self.vehicle = address
            for msg in self.parser.parse_buffer(data) or []:
                if match(msg):
                    return msg
        return None


def commands(station: Station, count: int) -> np.ndarray:
    waits = []
    for k in range(count):
        if k % 2 == 0:
            ident = (m2.MAVLINK_MSG_ID_GPS_RAW_INT, m2.MAVLINK_MSG_ID_HOME_POSITION)[k % 4 // 2]
            cmd = m2.MAV_CMD_SET_MESSAGE_INTERVAL
            params = (ident, 200_000 + k, 0, 0, 0, 0, 0)  # a new interval: a new request
        else:
            cmd = m2.MAV_CMD_NAV_TAKEOFF
            params = (0, 0, 0, 0, 0, 0, 2.0 + 0.001 * k)  # refused: not armed
        start = time.perf_counter()
        station.send(station.mav.command_long_encode(1, 1, cmd, 0, *params))
        ack = station.receive(lambda m, c=cmd: m.get_type() == "COMMAND_ACK" and m.command == c, 1)
        if ack is None:
            print(f"  command {k}: no ACK within 1 s", file=sys.stderr)
            continue
        waits.append(time.perf_counter() - start)
        time.sleep(0.02)
    return np.array(waits)


def upload(station: Station, items: int) -> float:
    points = [
        LTP.to_geodetic(10.0 * np.cos(0.1 * k), 10.0 * np.sin(0.1 * k), 0.0) for k in range(items)
    ]
    start = time.perf_counter()
    station.send(station.mav.mission_count_encode(1, 1, items, 0))
    while True:
        msg = station.receive(
            lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), 2
        )
        if msg is None:
            raise SystemExit("bench_gcs: the upload stalled")
        if msg.get_type() == "MISSION_ACK":
            if msg.type != m2.MAV_MISSION_ACCEPTED:
                raise SystemExit(f"bench_gcs: upload refused ({msg.type})")
            return time.perf_counter() - start
        lat, lon, _ = points[msg.seq]
        station.send(
            station.mav.mission_item_int_encode(
                1, 1, msg.seq, m2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, m2.MAV_CMD_NAV_WAYPOINT,
                0, 1, 0, 0.5, 0, float("nan"), round(lat * 1e7), round(lon * 1e7), 3.0, 0,
            )
        )  # fmt: skip


def mavsdk_upload(port: int, items: int) -> float | None:
    try:
        import mavsdk
        from mavsdk.plugins.mission.mission import Mission, MissionItem, MissionPlan
    except ImportError:
        return None
    sdk = mavsdk.Mavsdk(
        mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    )
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = sdk.first_autopilot(20.0)
        plan = []
        for k in range(items):
            lat, lon, _ = LTP.to_geodetic(10.0 * np.cos(0.1 * k), 10.0 * np.sin(0.1 * k), 0.0)
            plan.append(
                MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=3.0,
                            speed_m_s=2.0, is_fly_through=True)
            )  # fmt: skip
        mission = Mission(system)
        start = time.perf_counter()
        mission.upload_mission(MissionPlan(plan))
        return time.perf_counter() - start
    finally:
        sdk.destroy()


def start(port: int, *args: str) -> subprocess.Popen:
    return subprocess.Popen([*CLI, *args], stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--commands", type=int, default=300)
    parser.add_argument("--items", type=int, default=100)
    args = parser.parse_args()
    plant_port, gcs_port = free_udp_port(), free_udp_port()
    station_port, sdk_port = free_udp_port(), free_udp_port()
    plant = start(plant_port, "plant", "--listen", f"udpin:127.0.0.1:{plant_port}", "--realtime")
    time.sleep(1.0)
    controller = start(
        gcs_port, "controller", "--plant", f"udpout:127.0.0.1:{plant_port}", "--realtime",
        "--on-ground", "--no-zenoh", "--gcs", f"udpin:127.0.0.1:{gcs_port}",
    )  # fmt: skip
    station = Station(station_port)
    try:
        station.vehicle = ("127.0.0.1", gcs_port)
        station.send(station.mav.heartbeat_encode(6, 8, 0, 0, 0))  # the server learns us
        station.wait_vehicle()
        time.sleep(1.0)
        waits = commands(station, args.commands) * 1e3
        p50, p99 = np.percentile(waits, [50, 99])
        print(
            f"command → ACK: {len(waits)}/{args.commands} acknowledged, p50 {p50:.2f} ms, "
            f"p99 {p99:.2f} ms, max {waits.max():.2f} ms"
        )
        uploads = [upload(station, args.items) for _ in range(5)]
        print(
            f"mission upload, {args.items} items (pymavlink, answered at once): median "
            f"{np.median(uploads) * 1e3:.0f} ms, best {min(uploads) * 1e3:.0f} ms"
        )
    finally:
        station.sock.close()
        controller.send_signal(signal.SIGINT)
        controller.wait(10)
    # MAVSDK needs the vehicle to send to it: a second controller whose GCS is MAVSDK's port.
    controller = start(
        sdk_port, "controller", "--plant", f"udpout:127.0.0.1:{plant_port}", "--realtime",
        "--on-ground", "--no-zenoh", "--gcs", f"udpout:127.0.0.1:{sdk_port}",
    )  # fmt: skip
    try:
        took = mavsdk_upload(sdk_port, args.items)
        if took is not None:
            print(
                f"mission upload, {args.items} items (MAVSDK upload_mission): {took * 1e3:.0f} ms"
            )
    finally:
        for p in (controller, plant):
            p.send_signal(signal.SIGINT)
            p.wait(10)


if __name__ == "__main__":
    main()
