"""SITL benchmarks (issue 3): lockstep speed, real-time timing, end-to-end latency.

    python bench/bench_sitl.py                      # lockstep 30 s, real time 60 s
    python bench/bench_sitl.py --realtime-seconds 10 --spin-ms 0.3

1. Lockstep, plant and controller as two processes at 500 Hz: mean step time (wall time of
   the run / steps), next to the bare UDP round trip between two Python processes measured
   in the same run (before and after the flight), and their ratio. The round trip is
   measured twice: with blocking sockets (the plain number) and with quadctl's link
   (poll `LOCKSTEP_SPIN_S`, then block), the like-for-like comparison. Then the step's
   floor (issue 14), all from this run: the plant's model step and the controller's law
   step (p50, in process, bench_offline.py's loop) and two polled one-way datagrams (the
   polled round trip), and step / floor.
2. Real time at 500 Hz: period jitter p50/p99 (|actual period − nominal|) and missed
   deadlines (ticks more than half a period late), from the plant's summary.
3. At the plant: in lockstep the latency, state sent -> its command received, p50/p99; in
   real time whether each command acted in the period it was stamped for.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import time

import numpy as np
from bench_offline import per_step_times

from bridge.link import LOCKSTEP_SPIN_S, Link
from quadctl.reports import PLANT, parse_summary

CLI = [sys.executable, "-m", "quadctl"]
PINGS = 20000

_ECHO = """
import socket, sys
from bridge.link import Link
spin = float(sys.argv[1])
if spin < 0:  # plain blocking socket
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    print(s.getsockname()[1], flush=True)
    while True:
        data, address = s.recvfrom(512)
        if data == b"stop":
            break
        s.sendto(data, address)
else:
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    link = Link(f"udpin:127.0.0.1:{port}", 1.0, spin=spin)
    print(port, flush=True)
    while True:
        data = link.recv()
        if data is None:
            continue
        if data == b"stop":
            break
        link.reply_to(link.last_address)
        link.send(data)
"""


def round_trip_us(spin: float | None) -> float:
    """Mean UDP round trip (µs) of a 67-byte datagram (a HIL_STATE's size) to an echo
    process: blocking sockets when `spin` is None, else quadctl's Link with that spin."""
    echo = subprocess.Popen(
        [sys.executable, "-c", _ECHO, str(-1.0 if spin is None else spin)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        port = int(echo.stdout.readline())
        msg = b"x" * 67
        if spin is None:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.settimeout(2.0)

            def ping() -> None:
                s.sendto(msg, ("127.0.0.1", port))
                s.recvfrom(512)

        else:
            link = Link(f"udpout:127.0.0.1:{port}", 2.0, spin=spin)

            def ping() -> None:
                link.send(msg)
                while link.recv() is None:
                    pass

        for _ in range(500):
            ping()
        start = time.perf_counter()
        for _ in range(PINGS):
            ping()
        took = time.perf_counter() - start
        if spin is None:
            s.sendto(b"stop", ("127.0.0.1", port))
            s.close()
        else:
            link.send(b"stop")
            link.close()
        echo.wait(5.0)
        return took / PINGS * 1e6
    finally:
        if echo.poll() is None:
            echo.kill()
            echo.wait()


def fly(seconds: float, realtime: bool, spin_ms: float | None) -> dict:
    """Plant and controller processes for `seconds` of simulated time; the plant summary,
    typed (`quadctl.reports`)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mode = ["--realtime"] if realtime else []
    spin = ["--spin-ms", str(spin_ms)] if realtime and spin_ms is not None else []
    duration = ["--duration", str(seconds)]
    plant = subprocess.Popen(
        [*CLI, "plant", "--listen", f"udpin:127.0.0.1:{port}", *mode, *spin, *duration],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert "listening" in plant.stderr.readline()
        controller = subprocess.run(
            [
                *CLI,
                "controller",
                "--plant",
                f"udpout:127.0.0.1:{port}",
                "--gcs",
                "none",
                "--trajectory",
                "helix",
                "--json",
                *mode,
                *duration,
            ],
            capture_output=True,
            text=True,
            timeout=seconds * 10 + 60,
        )
        if controller.returncode != 0:
            raise SystemExit(f"controller failed:\n{controller.stderr}")
        err = plant.communicate(timeout=30)[1]
    finally:
        if plant.poll() is None:
            plant.kill()
            plant.wait()
    line = next(x for x in err.splitlines() if x.startswith("plant: summary"))
    return parse_summary(line, PLANT)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lockstep-seconds", type=float, default=30.0, help="default 30")
    ap.add_argument(
        "--realtime-seconds", type=float, default=60.0, help="default 60; 0: lockstep only"
    )
    ap.add_argument("--spin-ms", type=float, help="the real-time plant's --spin-ms")
    args = ap.parse_args()

    print("1. lockstep SITL, two processes, 500 Hz")
    ctrl_us, plant_us = (float(np.median(us)) for us in per_step_times(1))
    before = round_trip_us(None), round_trip_us(LOCKSTEP_SPIN_S)
    lock = fly(args.lockstep_seconds, False, None)
    after = round_trip_us(None), round_trip_us(LOCKSTEP_SPIN_S)
    step_us = lock["wall_s"] / lock["steps"] * 1e6
    rtt_block = 0.5 * (before[0] + after[0])
    rtt_spin = 0.5 * (before[1] + after[1])
    print(
        f"   mean step            {step_us:7.1f} µs  ({lock['sim_s'] / lock['wall_s']:.1f}x "
        f"real time, {lock['steps']} steps)"
    )
    print(
        f"   bare UDP round trip  {rtt_block:7.1f} µs  blocking sockets "
        f"(before {before[0]:.1f}, after {after[0]:.1f})"
    )
    print(f"   step / round trip    {step_us / rtt_block:7.2f}")
    print(
        f"   round trip, quadctl link (spin {LOCKSTEP_SPIN_S * 1e3:g} ms) {rtt_spin:.1f} µs: "
        f"step / that = {step_us / rtt_spin:.2f}"
    )
    floor = plant_us + ctrl_us + rtt_spin
    print(
        f"   floor                {floor:7.1f} µs  = plant step {plant_us:.1f} + controller "
        f"step {ctrl_us:.1f} + 2 × polled one-way {0.5 * rtt_spin:.1f} (p50s, this run)"
    )
    print(f"   step / floor         {step_us / floor:7.2f}  (aim ≤ 1.5)")
    if args.realtime_seconds <= 0:
        print(
            f"   at the plant, state -> command: p50 {lock['latency_p50_us']} µs, "
            f"p99 {lock['latency_p99_us']} µs"
        )
        return

    spin = f", --spin-ms {args.spin_ms:g}" if args.spin_ms is not None else ""
    print(f"2. real time, 500 Hz, {args.realtime_seconds:g} s{spin}")
    rt = fly(args.realtime_seconds, True, args.spin_ms)
    steps, missed = rt["steps"], rt["missed_deadlines"]
    print(f"   period jitter        p50 {rt['jitter_p50_us']} µs, p99 {rt['jitter_p99_us']} µs")
    print(f"   missed deadlines     {missed} of {steps} ({100.0 * missed / steps:.3f} %)")
    print(f"   motors off (stale)   {rt['motors_off']}")

    print("3. at the plant: lockstep, state sent -> its command received; real time, the")
    print("   period each command acted in (the controller aims at the middle of its own)")
    print(
        f"   lockstep             p50 {lock['latency_p50_us']} µs, p99 {lock['latency_p99_us']} µs"
    )
    taken = sum(rt[f"commands_{k}"] for k in ("early", "on_time", "late"))
    print(
        f"   real time            {rt['commands_on_time'] / taken:.2%} on time, "
        f"{rt['commands_early']} early, {rt['commands_late']} late, "
        f"{rt['old_commands']} overtaken"
    )


if __name__ == "__main__":
    main()
