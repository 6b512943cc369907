"""Fleets (issues 10, 24): how many vehicles this machine flies, real time and lockstep.

    python bench/bench_fleet.py [--realtime 5,10,20,50] [--lockstep 1,5,20] [--seconds 30]
                                [--processes one|each] [--no-floor]

First the CPU one vehicle costs per control period on each side (the real code, piece by
piece, in one process) and the vehicles one core could carry. Then each run is `quadctl up
--vehicles N --json` (one plant for the fleet, the controllers in one process or, with
`--processes each`, a process per vehicle; the helix from each vehicle's grid point).
Real time (issue 24's table): the plant's missed deadlines and period jitter p50/p99, the
share of the periods the worst vehicle's controller commanded, every vehicle's RMS error
after 5 s by the plant's truth (the worst vehicle, worst axis), the CPU the plant and the
controllers took per vehicle (from /proc, over the middle of the flight), and whether N
holds all four goals; then the largest N that did. Lockstep: the fleet's simulated seconds
per wall-clock second.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from sitl_harness import descendants

from quadctl.record import load

CLI = [sys.executable, "-m", "quadctl"]


def fly(
    n: int, seconds: float, realtime: bool, processes: str = "one"
) -> tuple[dict, float, float]:
    """One fleet flight: its report, its worst RMS after 5 s (m), and the CPU its plant and
    controllers took per vehicle (cores), from /proc over the middle of the flight."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "fleet"
        mode = ["--realtime"] if realtime else []
        logs = {name: open(Path(tmp) / name, "w+") for name in ("stdout", "stderr")}  # noqa: SIM115
        # files, not pipes: a fleet's stderr outgrows a pipe nobody reads while it flies
        up = subprocess.Popen(
            [*CLI, "up", "--vehicles", str(n), *mode, "--duration", repr(seconds), "--gcs",
             "none", "--json", "--out", str(out), "--controller-processes", processes],
            stdout=logs["stdout"], stderr=logs["stderr"], text=True,
        )  # fmt: skip
        samples = []  # (wall, CPU seconds of each plant and controller process)
        while up.poll() is None:
            samples.append((time.monotonic(), _flight_cpu(up.pid)))
            time.sleep(0.5)
        stdout, stderr = (Path(f.name).read_text() for f in logs.values())
        for f in logs.values():
            f.close()
        if up.returncode != 0:
            raise SystemExit(f"bench_fleet: up --vehicles {n} failed:\n{stderr[-2000:]}")
        report = json.loads(stdout)
        if n == 1:  # one vehicle: its metrics and summaries at the top
            report = {"vehicles": [report], "plant": report["plant"]}
        worst = 0.0
        for k in range(n):
            rec = load(out / f"uav{k + 1}" if n > 1 else out)
            err = rec["position_d"] - rec["position"]
            judged = err[rec["t"] >= 5.0]
            if len(judged) == 0:  # a flight of 5 s or less: nothing to judge
                worst = math.nan
                continue
            worst = max(worst, float(np.sqrt(np.mean(judged**2, axis=0)).max()))
        return report, worst, _cpu_per_vehicle(samples, n)


FLIGHT_ROLES = (b"plant", b"controller")


def _flight_cpu(pid: int) -> dict[int, float]:
    """CPU seconds (user + system) so far of each plant and controller process below pid."""
    tick = os.sysconf("SC_CLK_TCK")
    cpu = {}
    for child in descendants(pid):
        try:
            cmdline = Path(f"/proc/{child}/cmdline").read_bytes().split(b"\0")
            if not any(role in cmdline for role in FLIGHT_ROLES):
                continue
            fields = Path(f"/proc/{child}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        cpu[child] = (int(fields[11]) + int(fields[12])) / tick  # utime, stime
    return cpu


def _cpu_per_vehicle(samples: list[tuple[float, dict[int, float]]], n: int) -> float:
    """Cores per vehicle over the middle of the flight: the samples taken while all of its
    plant and controller processes ran (before start-up is done and after the stop some
    are missing), their first and last fifth left out."""
    full = max((len(cpu) for _, cpu in samples), default=0)
    flying = [(wall, cpu) for wall, cpu in samples if full and len(cpu) == full]
    if len(flying) < 5:
        return float("nan")
    (w0, c0), (w1, c1) = flying[len(flying) // 5], flying[-1 - len(flying) // 5]
    used = sum(c1[pid] - c0[pid] for pid in c0.keys() & c1.keys())
    return used / (w1 - w0) / n if w1 > w0 else float("nan")


def _per_call(fn, calls: int) -> float:
    """Median over 5 rounds of the wall time per call of fn(), µs."""
    rounds = []
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        rounds.append((time.perf_counter() - start) / calls * 1e6)
    return float(np.median(rounds))


def _closed_loop_states(vehicle, gains, count: int) -> list:
    """`count` (state, specific force) of the helix flown in closed loop from its start,
    so the flight computer is timed on what it meets in flight (not saturated, on path)."""
    from quadctl.flight.computer import FlightComputer
    from quadctl.model.dynamics import Quadrotor

    dt = 1.0 / gains.control_rate
    plant = Quadrotor(vehicle, dt, 1)
    fc = FlightComputer(vehicle, gains, "helix", lockstep=False)
    out = []
    for _ in range(count):
        state, force = plant.state(), plant.specific_force()
        out.append((state, force))
        fc.measure(state, force)
        plant.step(fc.command(state.t).omega)
    return out


def floor(calls: int = 3000) -> None:
    """The CPU one vehicle costs each control period on each side, measured piece by piece
    in one process with the real code (its own UDP socket pair on loopback, the real
    codec, flight computer and model), and the vehicles one core could carry at 500 Hz."""
    from bridge import mavlink as wire
    from bridge.frames import DEFAULT_HOME, LocalTangentPlane
    from bridge.wire_kernels import StateEncoder
    from quadctl.flight.computer import FlightComputer
    from quadctl.model.disturbances import for_scenario
    from quadctl.model.dynamics import Quadrotor
    from quadctl.params import load_gains, load_vehicle

    vehicle, gains = load_vehicle(), load_gains()
    dt = 1.0 / gains.control_rate
    ltp = LocalTangentPlane(DEFAULT_HOME)
    a, b = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    for s in (a, b):
        s.bind(("127.0.0.1", 0))
    to_b = b.getsockname()
    plant = Quadrotor(vehicle, dt, 1)
    x = [0.0] * len(plant.x)
    x[8] = 1.0
    plant.reset(x)
    disturbance = for_scenario(3, dt, 0)
    mav = wire.new_mavlink(1, 1)
    decoder = wire.Decoder(wire.new_mavlink(1, 1), True)
    state_frame = wire.encode_hil_state(mav, ltp, plant.state(), plant.specific_force())
    omega = (400.0, 400.0, 400.0, 400.0)
    command_frame = wire.encode_actuator_controls(mav, 0, omega, 1000.0, True, False)
    flown = _closed_loop_states(vehicle, gains, calls)
    replay = {"fc": None, "k": 0}

    def fly():  # one period: its state measured, the command a period ahead predicted
        k = replay["k"] % len(flown)
        if k == 0:
            replay["fc"] = FlightComputer(vehicle, gains, "helix", lockstep=False)
        replay["k"] += 1
        state, force = flown[k]
        replay["fc"].measure(state, force)
        replay["fc"].command(state.t + dt)

    def udp(frame):
        def go():
            a.sendto(frame, to_b)
            b.recvfrom(512)

        return go

    def decode_state():
        for _kind, v, _frame in decoder.feed(state_frame):
            wire.state_from_hil_state(v, ltp)

    def decode_command():
        decoder.feed(command_frame)

    def simulate():
        plant.step(omega, *disturbance.sample())

    encoder = StateEncoder(ltp)

    def encode_state():  # as the plant does: the compiled kernel
        encoder.encode(mav, plant.t, plant.state_array, plant.specific_force())

    def encode_command():
        wire.encode_actuator_controls(mav, 0, omega, 1000.0, True, False)

    parts = {
        "controller": {
            "UDP state in (sendto + recvfrom)": udp(state_frame),
            "decode HIL_STATE": decode_state,
            "flight computer (measure + command, 1 period predicted)": fly,
            "encode HIL_ACTUATOR_CONTROLS": encode_command,
        },
        "plant": {
            "UDP command in (sendto + recvfrom)": udp(command_frame),
            "decode HIL_ACTUATOR_CONTROLS": decode_command,
            "model step (RK4, scenario III disturbance)": simulate,
            "encode HIL_STATE": encode_state,
        },
    }
    period_us = dt * 1e6
    print(f"per vehicle and control period ({period_us:g} µs), one process, median of 5 rounds")
    for side, pieces in parts.items():
        total = 0.0
        for what, fn in pieces.items():
            us = _per_call(fn, calls)
            total += us
            print(f"  {side:10s} {what:58s} {us:7.1f} µs")
        print(f"  {side:10s} {'total':58s} {total:7.1f} µs -> one core carries "
              f"{period_us / total:.1f} vehicles at 100 %")  # fmt: skip
    a.close()
    b.close()


def counts(text: str) -> list[int]:
    return [int(v) for v in text.split(",") if v]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--realtime", type=counts, default=[5, 10, 20, 50])
    parser.add_argument("--lockstep", type=counts, default=[1, 5, 20])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument(
        "--processes", choices=("one", "each"), default="one",
        help="the fleet's controllers: one process (up's default) or a process each",
    )  # fmt: skip
    parser.add_argument("--no-floor", action="store_true", help="skip the per-vehicle costs")
    args = parser.parse_args()
    if args.seconds <= 5.0:
        parser.error("--seconds must be more than 5: the RMS is judged after 5 s")
    if 1 in args.realtime:
        parser.error("--realtime counts from N = 2 (one vehicle: bench_sitl.py)")
    if not args.no_floor:
        floor()
    print(f"real time, {args.seconds:g} s helix per vehicle, 500 Hz, controllers: "
          f"{'one process' if args.processes == 'one' else 'a process each'}")  # fmt: skip
    print(
        "   N  missed deadlines  jitter p50/p99 ms  periods commanded (worst vehicle)  "
        "worst RMS after 5 s  CPU per vehicle  holds"
    )
    held = []
    for n in args.realtime:
        report, worst, cpu = fly(n, args.seconds, True, args.processes)
        plant = report["plant"]
        steps, missed = plant["steps"], plant.get("missed_deadlines", 0)
        commanded = min(v["controller"]["steps"] for v in report["vehicles"]) / steps
        p50, p99 = plant.get("jitter_p50_us", 0) / 1e3, plant.get("jitter_p99_us", 0) / 1e3
        holds = missed <= 0.001 * steps and commanded >= 0.99 and p99 <= 0.5 and worst <= 1e-3
        held += [n] if holds else []
        print(f"  {n:2d}  {missed:6d} ({100 * missed / steps:5.2f} %)  {p50:7.3f} / {p99:6.2f}"
              f"  {100 * commanded:30.1f} %  {worst * 1e3:16.2f} mm  {cpu:12.2f} core"
              f"  {'yes' if holds else 'no'}")  # fmt: skip
    print(f"largest N holding all four (≤ 0.1 % missed, ≥ 99 % commanded, p99 ≤ 0.5 ms, "
          f"≤ 1 mm): {max(held) if held else 'none'}")  # fmt: skip
    print("lockstep")
    for n in args.lockstep:
        report, worst, _ = fly(n, args.seconds, False, args.processes)
        wall = report["plant"]["wall_s"]
        print(
            f"  N = {n:2d}: {args.seconds / wall:.2f} simulated s per wall s "
            f"({wall:.1f} s for {args.seconds:g} s), worst RMS after 5 s {worst * 1e3:.2f} mm"
        )


if __name__ == "__main__":
    main()
