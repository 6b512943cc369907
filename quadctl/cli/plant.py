"""`quadctl plant`: the simulated vehicle(s) as a MAVLink SITL daemon (SPEC §6)."""

from __future__ import annotations

import math
import os
import sys
import tomllib
from pathlib import Path

from quadctl.cli.daemon_options import (
    STATE_MESSAGE_CHOICES,
    add_cpu,
    add_home,
    add_rate,
    add_realtime,
    add_signing,
    check_exposure,
    home_of,
    signing_of,
    speed_factor,
    spin_of,
)
from quadctl.cli.options import (
    UsageError,
    add_scenario,
    add_substeps,
    add_vehicle_file,
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
)


def cmd_plant(args) -> int:
    from quadctl import compiled

    compiled.load(lambda text: print(f"plant: {text}", file=sys.stderr, flush=True))
    from bridge.link import LOCKSTEP_SPIN_S, Link, LinkError
    from plant.daemon import (
        RECV_TIMEOUT_S,
        PlantDaemon,
        PlantSettings,
        SimulatedVehicle,
        default_listen,
        fleet_url,
    )
    from quadctl.params import load_vehicle
    from quadctl.processes import pin_to_cpu

    vehicle = load_vehicle(args.vehicle_file)
    settings = PlantSettings(
        listen=args.listen or default_listen(args.instance),
        rate=args.rate or 500.0,
        scenario=args.scenario,
        seed=args.seed,
        duration=args.duration,
        realtime=args.realtime,
        speed_factor=speed_factor(args),
        state_message=args.state_message,
        substeps=args.substeps,
        home=home_of(args),
        system=1 + args.instance,
        spin=spin_of(args),
        out=args.out,
        accelerometer=not args.no_accelerometer,
    )
    check_exposure(settings.listen, args.signing_key is not None, args.allow_unsigned)
    count = args.vehicles
    starts = _starts(args, count)
    fleet = count > 1
    if args.rt_priority is not None:
        _check_real_time_priority(settings)
    spin = 0.0 if settings.realtime else LOCKSTEP_SPIN_S
    links = []
    try:
        for i in range(count):
            url = fleet_url(settings.listen, i)
            signing = signing_of(args.signing_key)
            links.append(Link(url, RECV_TIMEOUT_S, settings.system + i, spin=spin, signing=signing))
    except (LinkError, ValueError) as exc:
        for link in links:
            link.close()
        raise UsageError(str(exc)) from None
    vehicles = [
        SimulatedVehicle(vehicle, settings, link, i, starts[i], fleet)
        for i, link in enumerate(links)
    ]
    if args.rt_priority is not None:
        _real_time_priority(args.rt_priority)
    if args.cpu is not None:
        pin_to_cpu(args.cpu)
    return PlantDaemon(vehicles, settings).run()


def _check_real_time_priority(settings) -> None:
    """--rt-priority only where SCHED_FIFO cannot take a whole core."""
    if not settings.realtime:
        raise UsageError("--rt-priority is for --realtime")
    if settings.spin > 0.5 / (settings.rate * settings.speed_factor):
        raise UsageError(
            f"--rt-priority with --spin-ms {settings.spin * 1e3:g}: a real-time busy-wait of "
            "more than half the period starves the rest of its core; give --spin-ms 0.3"
        )


def _real_time_priority(priority: int) -> None:
    """SCHED_FIFO at `priority` for this process (the plant's loop), or say why not."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(min(priority, 99)))
    except (OSError, AttributeError) as exc:
        print(
            f"plant: warning: cannot run under SCHED_FIFO {priority} ({exc}; it needs root or "
            "CAP_SYS_NICE): at normal priority, deadlines may slip when the cores are busy",
            file=sys.stderr,
            flush=True,
        )
    else:
        print(f"plant: real-time priority SCHED_FIFO {priority}", file=sys.stderr, flush=True)


def _starts(args, count: int) -> list[tuple[float, float, float]]:
    """Each vehicle's start position: `--starts FILE` (TOML `positions = [[x, y, z], ...]`,
    one per vehicle) or the grid of `--spacing`; one vehicle alone starts at the origin."""
    from plant.daemon import grid_starts

    if args.starts is None:
        return grid_starts(count, args.spacing)
    try:
        table = tomllib.loads(Path(args.starts).read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise UsageError(f"{args.starts}: not a starts file: {exc}") from None
    positions = table.get("positions")
    if not isinstance(positions, list) or len(positions) != count:
        raise UsageError(
            f"{args.starts}: positions: expected a list of {count} [x, y, z] "
            f"(one per vehicle, --vehicles {count})"
        )
    out = []
    for k, p in enumerate(positions):
        if not (
            isinstance(p, list)
            and len(p) == 3
            and all(isinstance(c, int | float) and not isinstance(c, bool) for c in p)
            and all(math.isfinite(c) for c in p)
        ):
            raise UsageError(f"{args.starts}: positions[{k}]: expected [x, y, z] in metres")
        out.append((float(p[0]), float(p[1]), float(p[2])))
    return out


def add_parser(sub) -> None:
    p = sub.add_parser(
        "plant",
        help="the vehicle model as a MAVLink SITL daemon",
        description="Simulate the quadrotor of SPEC §1 and serve it over MAVLink: HIL_STATE "
        "out, HIL_ACTUATOR_CONTROLS in (SPEC §4). Runs until SIGINT/SIGTERM or --duration.",
    )
    p.add_argument(
        "--listen",
        metavar="URL",
        help="pymavlink connection string (default udpin:127.0.0.1:4560 + instance)",
    )
    p.add_argument(
        "--instance",
        type=non_negative_int,
        default=0,
        metavar="N",
        help="vehicle N: port 4560 + N, system id 1 + N (default 0)",
    )
    p.add_argument(
        "--vehicles",
        type=positive_int,
        default=1,
        metavar="N",
        help="simulate N vehicles on one clock, vehicle i on the --listen port + i with system "
        "id 1 + instance + i and seed + i (default 1)",
    )
    p.add_argument(
        "--rt-priority",
        type=positive_int,
        metavar="P",
        help="with --realtime: run the plant's loop under SCHED_FIFO priority P (1-99; root "
        "or CAP_SYS_NICE), so controllers sharing the cores cannot delay its deadlines; "
        "only with a short --spin-ms (a real-time busy-wait starves the rest of a core)",
    )
    p.add_argument(
        "--spacing",
        type=positive_float,
        default=3.0,
        metavar="M",
        help="a fleet starts on a grid this many metres apart, row by row (default 3)",
    )
    p.add_argument(
        "--starts",
        metavar="FILE",
        help="start positions instead of the grid: TOML `positions = [[x, y, z], ...]`, one "
        "per vehicle (m, world ENU)",
    )
    add_rate(p, "500 Hz")
    add_realtime(p)
    add_cpu(p, "the plant's loop")
    p.add_argument(
        "--spin-ms",
        type=non_negative_float,
        metavar="MS",
        help="with --realtime: busy-wait this long before each deadline instead of "
        "sleeping (default 2: the whole period at 500 Hz, a core for the tightest timing; "
        "0.3 frees the core at the cost of late ticks)",
    )
    p.add_argument(
        "--state-message",
        choices=STATE_MESSAGE_CHOICES,
        default="euler",
        help="euler = HIL_STATE (default), quaternion = HIL_STATE_QUATERNION",
    )
    add_scenario(p, "its disturbances")
    p.add_argument("--seed", type=int, default=0, help="disturbance seed (default 0)")
    p.add_argument(
        "--duration",
        type=positive_float,
        metavar="S",
        help="stop after S simulated seconds (default: run until signalled)",
    )
    add_vehicle_file(p)
    add_substeps(p)
    add_home(p)
    p.add_argument(
        "--out", metavar="DIR", help="stream the true state of every step here (plant.npy)"
    )
    p.add_argument(
        "--no-accelerometer",
        action="store_true",
        help="leave xacc/yacc/zacc at 0, as a plant without an accelerometer does",
    )
    add_signing(p)
    p.add_argument(
        "--allow-unsigned",
        action="store_true",
        help="listen on a non-loopback address without --signing-key (anyone who can "
        "reach the port can then fly the vehicle)",
    )
    p.set_defaults(func=cmd_plant)
