"""Zenoh setpoint latency (issue 4): setpoint sent → first control step that flies it.

    python bench/bench_zenoh.py [--count 200] [--lockstep]

Plant and controller run as processes on loopback (real time at 500 Hz by default, hover
at the origin); this process is a zenoh peer that sends `--count` setpoints as queries, one
every 50 ms, alternating between two points. Two numbers per setpoint:
- in the controller: from the query's arrival in its zenoh callback to the control step
  that first uses the new reference (the controller's summary, `command_latency_*`);
- here: the sender's round trip, query sent → acknowledgement received (the controller
  acknowledges at that same control step, so this adds the two zenoh transits).
"""

from __future__ import annotations

import argparse
import re
import signal
import socket
import subprocess
import sys
import time

import numpy as np

from bridge import schemas
from bridge.zenoh_link import make_config, open_session

CLI = [sys.executable, "-m", "quadctl"]


def free_port(kind) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=200)
    parser.add_argument("--lockstep", action="store_true", help="lockstep instead of real time")
    args = parser.parse_args()
    udp, tcp = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_STREAM)
    endpoint = f"tcp/127.0.0.1:{tcp}"
    mode = [] if args.lockstep else ["--realtime"]
    plant = subprocess.Popen(
        [*CLI, "plant", "--listen", f"udpin:127.0.0.1:{udp}", *mode], stderr=subprocess.DEVNULL
    )
    time.sleep(1.0)
    controller = subprocess.Popen(
        [
            *CLI,
            "controller",
            "--plant",
            f"udpout:127.0.0.1:{udp}",
            "--gcs",
            "none",
            "--zenoh-endpoint",
            endpoint,
            *mode,
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    session = None
    round_trips = []
    try:
        time.sleep(2.0)
        session = open_session(make_config(None, connect=endpoint))
        key = schemas.keys("uav1").setpoint
        for i in range(args.count):
            payload = schemas.encode_setpoint((0.2 * (i % 2), 0.0, 1.0))
            start = time.perf_counter()
            replies = list(session.get(key, payload=payload, timeout=5.0))
            took = time.perf_counter() - start
            if replies and replies[0].ok is not None:
                ok, _ = schemas.decode_ack(replies[0].ok.payload.to_bytes())
                if ok:
                    round_trips.append(took)
            time.sleep(0.05)
    finally:
        if session is not None:
            session.close()
        controller.send_signal(signal.SIGINT)
        _, err = controller.communicate(timeout=30)
        plant.send_signal(signal.SIGINT)
        plant.wait(timeout=30)
    summary = next(line for line in err.splitlines() if "controller: summary" in line)
    fields = dict(re.findall(r"(\w+)=(\S+)", summary))
    rt = np.array(round_trips) * 1e6
    print(
        f"{'lockstep' if args.lockstep else 'real time'} at 500 Hz, {len(rt)} of "
        f"{args.count} setpoints taken"
    )
    print(
        f"in the controller, arrival -> first control step using it: "
        f"p50 {fields['command_latency_p50_us']} us, p99 {fields['command_latency_p99_us']} us"
    )
    print(
        f"at the sender, query -> acknowledgement: p50 {np.percentile(rt, 50):.0f} us, "
        f"p99 {np.percentile(rt, 99):.0f} us"
    )


if __name__ == "__main__":
    main()
