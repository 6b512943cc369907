"""Where a lockstep SITL step's time goes, on both sides (issue 14).

    python bench/profile_lockstep.py [--seconds 20] [--side controller|plant|both|warm]

One side runs in this process with a timer around each piece of its step (the real daemon,
its methods wrapped: perf_counter_ns before and after, ≈ 0.3 µs a wrap); the other side is
an ordinary `quadctl` process. Scenario I helix at 500 Hz, GCS off, zenoh on (the
controller's default). Prints µs per step for every piece (inclusive: a piece's time holds
the pieces listed under it) and the mean step, both over the flight only: from the side's
first step to its last (the start-up and the end's waits left out). The wraps cost a little:
the mean step here is above bench_sitl.py's.

`--side warm` (also printed after `both`): the same pieces of work in one process, in a
loop that does nothing else (a 10 s helix: plant, flight computer, codec), median µs a call:
what a step must do at the least, against which the daemons' figures show what the loops,
the sockets and cold caches add.
"""

from __future__ import annotations

import argparse
import collections
import functools
import socket
import statistics
import subprocess
import sys
import time

CLI = [sys.executable, "-m", "quadctl"]
CALLS: collections.defaultdict[str, list[tuple[int, int]]] = collections.defaultdict(list)


def timed(owner, name: str, label: str) -> None:
    """Wrap owner.name so each call's (start, end) in ns is kept under CALLS[label]."""
    inner = getattr(owner, name)
    clock = time.perf_counter_ns
    calls = CALLS[label]

    @functools.wraps(inner)
    def wrapper(*args, **kwargs):
        start = clock()
        try:
            return inner(*args, **kwargs)
        finally:
            calls.append((start, clock()))

    setattr(owner, name, wrapper)


CONTROLLER_PIECES = [  # (module, owner, attribute, label); indentation = inside the one above
    ("bridge.link", "Link", "recv", "wait for the state (poll, then block) + recvfrom"),
    ("quadctl.flight.daemon", "ControllerDaemon", "_handle", "handle the datagram"),
    ("bridge.mavlink", "Decoder", "feed", "  MAVLink parse (CRC, unpack)"),
    ("quadctl.flight.intake", "PlantIntake", "_judge_state", "  judge the state (intake)"),
    ("quadctl.flight.daemon", "ControllerDaemon", "_on_state", "  on_state (act on the verdict)"),
    ("bridge.mavlink", None, "state_from_hil_state", "    HIL_STATE -> VehicleState (frames)"),
    ("quadctl.flight.link_clock", "LinkHealth", "on_state", "    link health"),
    ("quadctl.flight.computer", "FlightComputer", "measure", "    measure (estimator)"),
    ("quadctl.flight.daemon", "ControllerDaemon", "_send", "    send (the step's output)"),
    ("quadctl.flight.computer", "FlightComputer", "command", "      command (mode, law, mixer)"),
    ("quadctl.control.cascade", "CascadedController", "step", "        the law's step"),
    ("bridge.wire_kernels", "CommandEncoder", "encode", "      encode HIL_ACTUATOR_CONTROLS"),
    ("bridge.link", "Link", "send", "      sendto (+ tlog/signing)"),
    ("quadctl.flight.daemon", "ControllerDaemon", "_after_step", "      after the send"),
    ("quadctl.record", "Recorder", "append", "        record"),
    ("quadctl.flight.outbox", "Outbox", "publish_state", "        zenoh state (50 Hz)"),
    ("quadctl.flight.outbox", "Outbox", "link_health", "          link health snapshot"),
    ("quadctl.control.cascade", "CascadedController", "sliding", "          sliding internals"),
    ("bridge.schemas", None, "encode_state", "          encode the state (JSON)"),
    ("bridge.zenoh_link", "ControllerLink", "publish_state", "          zenoh put"),
    ("quadctl.flight.daemon", "ControllerDaemon", "service", "periodic service"),
]
PLANT_PIECES = [
    ("bridge.link", "Link", "recv", "wait for the command (poll, then block) + recvfrom"),
    ("plant.daemon", "SimulatedVehicle", "handle", "handle the datagram"),
    ("plant.daemon", None, "read_actuator_controls", "  the command read (kernel)"),
    ("bridge.mavlink", "Decoder", "feed", "  MAVLink parse (frames the kernel leaves)"),
    ("plant.daemon", "SimulatedVehicle", "_on_command", "  on_command"),
    ("plant.daemon", "SimulatedVehicle", "step", "step"),
    ("quadctl.model.dynamics", "Quadrotor", "step", "  model (RK4)"),
    ("plant.daemon", "SimulatedVehicle", "send_state", "send the state"),
    ("quadctl.model.dynamics", "Quadrotor", "specific_force", "  specific force (kernel)"),
    ("bridge.wire_kernels", "StateEncoder", "encode", "  encode HIL_STATE"),
    ("bridge.wire_kernels", None, "write_hil_state", "    the kernel (fields, frame, CRC)"),
    ("bridge.mavlink", None, "encode_hil_state", "    Python (states the kernel refuses)"),
    ("bridge.link", "Link", "send", "  sendto"),
    ("plant.daemon", "PlantDaemon", "_heartbeat", "heartbeat check"),
]


def instrument(pieces) -> list[str]:
    import importlib

    labels = []
    for module, owner, attribute, label in pieces:
        target = importlib.import_module(module)
        timed(getattr(target, owner) if owner else target, attribute, label)
        labels.append(label)
    return labels


def report(side: str, labels: list[str], step_label: str) -> None:
    """µs a step of each piece, counting the calls that start within the flight: from the
    first call of `step_label` (once a step) to the end of its last."""
    steps = CALLS[step_label]
    first, last = steps[0][0], steps[-1][1]
    n = len(steps)
    print(f"{side}: {n} steps, mean step {(last - first) / n / 1e3:.1f} µs (the flight / steps)")
    for label in labels:
        inside = [end - start for start, end in CALLS[label] if first <= start <= last]
        print(
            f"   {label:<56} {sum(inside) / n / 1e3:7.2f} µs  ({len(inside) / n:.2f} calls a step)"
        )


def profile(side: str, seconds: float) -> None:
    from quadctl.cli.main import main as quadctl_main
    from quadctl.cli.up import free_port

    CALLS.clear()
    port = free_port(0)  # any UDP port the kernel hands out
    duration = ["--duration", str(seconds)]
    plant_args = ["plant", "--listen", f"udpin:127.0.0.1:{port}", *duration]
    zenoh = free_port(7447, kind=socket.SOCK_STREAM)  # not the default's, if it is taken
    controller_args = [
        "controller",
        "--plant",
        f"udpout:127.0.0.1:{port}",
        "--gcs",
        "none",
        "--zenoh-endpoint",
        f"tcp/127.0.0.1:{zenoh}",
    ]
    controller_args += ["--trajectory", "helix", *duration]
    if side == "controller":
        other = subprocess.Popen([*CLI, *plant_args], stderr=subprocess.PIPE, text=True)
        other.stderr.readline()  # listening
        labels = instrument(CONTROLLER_PIECES)
    else:
        labels = instrument(PLANT_PIECES)
        other = None
    try:
        if other is None:
            other = subprocess.Popen(
                [*CLI, *controller_args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
            )
        quadctl_main(controller_args if side == "controller" else plant_args)
        other.wait(timeout=60)
    finally:
        if other.poll() is None:
            other.kill()
            other.wait()
    report(side, labels, "handle the datagram" if side == "controller" else "step")


def warm(seconds: float = 10.0) -> None:
    """Median µs of each necessary piece of a step, in a loop doing nothing else."""
    import os

    os.environ.setdefault("MAVLINK20", "1")
    import numpy as np

    from bridge import mavlink as wire
    from bridge.frames import DEFAULT_HOME, LocalTangentPlane
    from bridge.wire_kernels import (
        COMMAND_SIZE,
        CommandEncoder,
        StateEncoder,
        command_values,
        read_actuator_controls,
    )
    from quadctl.flight.computer import EstimatorSettings, FlightComputer
    from quadctl.model.dynamics import Quadrotor
    from quadctl.params import load_gains, load_vehicle

    vehicle = load_vehicle()
    fc = FlightComputer(vehicle, load_gains("tuned", 1), "helix", estimator=EstimatorSettings())
    plant, ltp, omega_max = Quadrotor(vehicle, fc.dt), LocalTangentPlane(DEFAULT_HOME), 1100.0
    encoder, commands, read = StateEncoder(ltp), CommandEncoder(), np.empty(COMMAND_SIZE)
    plant_mav, ctrl_mav = wire.new_mavlink(1, 1), wire.new_mavlink(1, 1)
    decoder = wire.Decoder(ctrl_mav)
    times: dict[str, list[int]] = collections.defaultdict(list)
    clock = time.perf_counter_ns
    law_step = fc.law.step

    def timed_law(state, ref):
        start = clock()
        out = law_step(state, ref)
        times["controller: the law's step (floor)"].append(clock() - start)
        return out

    fc.law.step = timed_law
    try:
        for _ in range(round(seconds / fc.dt)):
            t1 = clock()
            force = plant.specific_force()
            t2 = clock()
            frame = encoder.encode(plant_mav, plant.t, plant.state_array, force)
            t3 = clock()
            ((_, values, _),) = decoder.feed(frame)
            t4 = clock()
            seen = wire.state_from_hil_state(values, ltp)
            t5 = clock()
            fc.measure(seen, wire.specific_force_from(values))
            t6 = clock()
            out = fc.command(seen.t)
            t7 = clock()
            command = commands.encode(ctrl_mav, values[0], out.omega, omega_max, True, True)
            t8 = clock()
            read_actuator_controls(command, omega_max, read)
            omega = command_values(read.tolist())[2]
            t9 = clock()
            plant.step(omega)
            t10 = clock()
            for label, ns in (
                ("plant: specific force", t2 - t1),
                ("plant: encode HIL_STATE", t3 - t2),
                ("controller: MAVLink parse", t4 - t3),
                ("controller: HIL_STATE -> VehicleState", t5 - t4),
                ("controller: measure (estimator, checks)", t6 - t5),
                ("controller: command (mode, reference, law)", t7 - t6),
                ("controller: encode HIL_ACTUATOR_CONTROLS", t8 - t7),
                ("plant: parse the command", t9 - t8),
                ("plant: model step (floor)", t10 - t9),
            ):
                times[label].append(ns)
    finally:
        fc.close()
    median = {label: statistics.median(ns) / 1e3 for label, ns in times.items()}
    median["controller: command, beyond the law"] = (
        median.pop("controller: command (mode, reference, law)")
        - median["controller: the law's step (floor)"]
    )
    floor = median["plant: model step (floor)"] + median["controller: the law's step (floor)"]
    rest = sum(us for label, us in median.items() if "(floor)" not in label)
    print(f"warm, one process, {len(times['plant: specific force'])} steps: median µs a call")
    for label, us in sorted(median.items()):
        print(f"   {label:<56} {us:7.2f}")
    print(f"   the floor's two computations {floor:.1f} µs; the rest of the work {rest:.1f} µs")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated (default 20)")
    sides = ("controller", "plant", "both", "warm")
    parser.add_argument("--side", choices=sides, default="both")
    args = parser.parse_args()
    if args.side == "warm":
        warm()
        return
    for side in ("controller", "plant") if args.side == "both" else (args.side,):
        if args.side == "both":  # one side per process: the wraps stay on one side
            subprocess.run(
                [sys.executable, __file__, "--side", side, "--seconds", str(args.seconds)],
                check=True,
            )
        else:
            profile(side, args.seconds)
    if args.side == "both":
        warm()


if __name__ == "__main__":
    main()
