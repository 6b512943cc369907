"""The SITL subcommands of SPEC §6: `plant`, `controller`, `up` and `router`.

Argument definitions only import the standard library, so `quadctl --help` stays fast;
each command imports its daemon when it runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

from quadctl.cli.options import (
    UsageError,
    add_controller,
    add_gains,
    add_scenario,
    add_substeps,
    add_vehicle_file,
    emit_metrics,
    flight_volume,
    load_flight_params,
    non_negative_float,
    non_negative_int,
    port_number,
    positive_float,
    positive_int,
    progress_printer,
)
from quadctl.flight.estimator import ESTIMATOR_SOURCES
from quadctl.record import RECORD_FILE

PLANT_PORT = 4560
GCS_URL = "udpout:127.0.0.1:14550"
FOXGLOVE_PORT = 8765  # the Foxglove app's default for a WebSocket connection
STATE_MESSAGE_CHOICES = ("euler", "quaternion")
TRAJECTORY_CHOICES = ("hover", "helix")
MCAP_CLOSE_S = 2.0  # a controller waits this long for its MCAP follower to end the file


def home_point(text: str):
    """`LAT,LON,ALT` in degrees and metres -> bridge.frames.Home."""
    from bridge.frames import Home

    parts = text.split(",")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT, got {text!r}") from None
    if not (-90.0 < lat < 90.0 and -180.0 <= lon <= 180.0 and abs(alt) < 1e5):
        raise argparse.ArgumentTypeError(f"home out of range: {text!r}")
    return Home(lat, lon, alt)


# --- shared option groups ---------------------------------------------------------------------


def _add_rate(p: argparse.ArgumentParser, default: str) -> None:
    p.add_argument(
        "--rate",
        type=positive_float,
        metavar="HZ",
        help=f"control rate; plant and controller must agree (default {default})",
    )


def _add_realtime(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--realtime",
        action="store_true",
        help="step on the wall clock with the latest command (default: lockstep)",
    )
    p.add_argument(
        "--speed-factor",
        type=positive_float,
        metavar="F",
        help="with --realtime: simulated seconds per wall-clock second (default 1)",
    )


def _add_home(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--home",
        type=home_point,
        metavar="LAT,LON,ALT",
        help="geodetic origin of the local frame (default 47.397742,8.545594,488)",
    )


def _add_zenoh(p: argparse.ArgumentParser) -> None:
    """The controller's zenoh side (SPEC §5); `up` passes the same options through."""
    p.add_argument(
        "--vehicle",
        metavar="NAME",
        help="vehicle name of the zenoh keys quadctl/NAME/... (default uav<1 + instance>: uav1)",
    )
    p.add_argument(
        "--zenoh-config",
        metavar="FILE.json5",
        help="zenoh configuration replacing the default session (router mode, TLS, ACL)",
    )
    p.add_argument(
        "--zenoh-endpoint",
        metavar="ENDPOINT",
        help="without --zenoh-config: listen here (default tcp/127.0.0.1:7447 + instance)",
    )
    p.add_argument(
        "--separation",
        type=positive_float,
        metavar="M",
        help="a fleet: each controller watches the others' zenoh states and plans; closer "
        "than M is a `separation` status event, a command whose plan would come closer to "
        "another's plan is refused (default 1)",
    )
    p.add_argument(
        "--zenoh-connect",
        metavar="ENDPOINT",
        help="without --zenoh-config: connect to a router there instead of listening (a "
        "fleet's controllers meet their senders at one router)",
    )
    p.add_argument(
        "--flight-volume",
        type=flight_volume,
        metavar="XMAX,YMAX,ZMIN,ZMAX",
        help="commands outside |x| <= XMAX, |y| <= YMAX, ZMIN <= z <= ZMAX are refused "
        "(default 100,100,0,100)",
    )


def vehicle_name(args) -> str:
    """--vehicle, or uav<1 + instance> (the system id's number); a name that cannot be a
    key is a usage error."""
    from bridge.schemas import keys

    name = args.vehicle or f"uav{1 + getattr(args, 'instance', 0)}"
    try:
        keys(name)
    except ValueError as exc:
        raise UsageError(f"--vehicle: {exc}") from None
    return name


def zenoh_endpoint(args) -> str:
    from bridge.zenoh_link import DEFAULT_PORT

    return args.zenoh_endpoint or f"tcp/127.0.0.1:{DEFAULT_PORT + getattr(args, 'instance', 0)}"


def _speed_factor(args) -> float:
    if args.speed_factor is not None and not args.realtime:
        raise UsageError("--speed-factor needs --realtime")
    return args.speed_factor or 1.0


def _spin(args) -> float:
    from plant.daemon import SPIN_S

    if args.spin_ms is None:
        return SPIN_S
    if not args.realtime:
        raise UsageError("--spin-ms needs --realtime")
    return args.spin_ms / 1000.0


def _home(args):
    from bridge.frames import DEFAULT_HOME

    return args.home or DEFAULT_HOME


def _add_signing(p: argparse.ArgumentParser, gcs: bool = False) -> None:
    p.add_argument(
        "--signing-key",
        metavar="FILE",
        help="MAVLink 2 signing on the plant link: FILE holds 32 raw bytes, 64 hex "
        "characters or a passphrase (the key is its SHA-256, as MAVProxy and QGroundControl "
        "derive it); every frame sent is signed, every frame received must verify. The file "
        "must not be readable by others (chmod 600); `quadctl secure init` makes one",
    )
    if gcs:
        p.add_argument(
            "--gcs-signing-key",
            metavar="FILE",
            help="signing on the GCS link, when its key differs (default: --signing-key)",
        )


def _signing(path: str | None):
    """The (Signer, Verifier) of a link keyed by the file `path`, or None."""
    if path is None:
        return None
    from bridge.signing import SigningKeyError, link_signing

    try:
        return link_signing(path)
    except SigningKeyError as exc:
        raise UsageError(str(exc)) from None


_LOOPBACK = ("127.", "localhost", "[::1]", "::1")


def _check_exposure(listen: str, signed: bool, allow_unsigned: bool) -> None:
    """A plant reachable from other hosts takes motor commands from any of them: only with
    a signing key, unless the user says otherwise."""
    host = listen.split(":", 1)[1] if ":" in listen else listen
    if signed or allow_unsigned or host.startswith(_LOOPBACK):
        return
    raise UsageError(
        f"--listen {listen} takes motor commands from any host that can reach it: give "
        "--signing-key FILE (`quadctl secure init DIR` makes one), or --allow-unsigned"
    )


# --- plant ----------------------------------------------------------------------------------


def cmd_plant(args) -> int:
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

    vehicle = load_vehicle(args.vehicle_file)
    settings = PlantSettings(
        listen=args.listen or default_listen(args.instance),
        rate=args.rate or 500.0,
        scenario=args.scenario,
        seed=args.seed,
        duration=args.duration,
        realtime=args.realtime,
        speed_factor=_speed_factor(args),
        state_message=args.state_message,
        substeps=args.substeps,
        home=_home(args),
        system=1 + args.instance,
        spin=_spin(args),
        out=args.out,
        accelerometer=not args.no_accelerometer,
    )
    _check_exposure(settings.listen, args.signing_key is not None, args.allow_unsigned)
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
            signing = _signing(args.signing_key)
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


def _add_plant(sub) -> None:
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
    _add_rate(p, "500 Hz")
    _add_realtime(p)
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
    _add_home(p)
    p.add_argument(
        "--out", metavar="DIR", help="stream the true state of every step here (plant.npy)"
    )
    p.add_argument(
        "--no-accelerometer",
        action="store_true",
        help="leave xacc/yacc/zacc at 0, as a plant without an accelerometer does",
    )
    _add_signing(p)
    p.add_argument(
        "--allow-unsigned",
        action="store_true",
        help="listen on a non-loopback address without --signing-key (anyone who can "
        "reach the port can then fly the vehicle)",
    )
    p.set_defaults(func=cmd_plant)


# --- controller ---------------------------------------------------------------------------------


def cmd_controller(args) -> int:
    from bridge.link import LinkError
    from quadctl.flight.daemon import ControllerDaemon, run_fleet

    _check_on_ground(args)
    names = _fleet_names(args)
    vehicle, gains = load_flight_params(args)
    if args.rate is not None:
        gains = dataclasses.replace(gains, control_rate=args.rate)
    params = _parameter_store(args.params)
    links = []
    try:
        opened = [_open_vehicle_links(args, i, name, links) for i, name in enumerate(names)]
    except LinkError as exc:
        for link in links:
            link.close()
        raise UsageError(str(exc)) from None
    session = _controller_session(args, names, links)
    fleet = len(names) > 1
    progress = progress_printer("controller") if args.duration else None
    daemons = []
    view = None
    try:
        if args.foxglove is not None:
            view = _live_view(args.foxglove)
        for i, (name, (plant, gcs, tlog)) in enumerate(zip(names, opened, strict=True)):
            daemons.append(
                ControllerDaemon(
                    vehicle,
                    gains,
                    _controller_settings(args, i, name),
                    plant,
                    gcs,
                    tlog,
                    progress if i == 0 else None,
                    session,
                    params,
                    tag=f"controller {name}" if fleet else "controller",
                    record_to=_record_path(args, name, fleet),
                    record_meta=_record_meta(args),
                )
            )
            if view is not None:
                daemons[-1].live = view.vehicle(f"/{name}" if fleet else "")
        followers = _mcap_followers(args, names, fleet)
        try:
            status = run_fleet(daemons, session) if fleet else daemons[0].run()
        finally:
            _finish_controllers(daemons, names, args, gains, followers)
    finally:
        if view is not None:
            view.close()
        if session is not None:
            session.close()
    return status


def _live_view(port: int):
    from quadctl.flight_log import LiveView

    try:
        view = LiveView(port)
    except Exception as exc:  # foxglove raises its own error types for a port in use
        raise UsageError(f"--foxglove {port}: cannot serve on it: {exc}") from None
    print(f"controller: Foxglove live view on ws://127.0.0.1:{view.port}", file=sys.stderr,
          flush=True)  # fmt: skip
    return view


def _fleet_names(args) -> list[str]:
    """The vehicles of this process: --vehicle (one), or uav<1 + instance + i> for i <
    --vehicles; the options that name one vehicle's file or port are refused for several."""
    n = args.vehicles
    if n == 1:
        return [vehicle_name(args)]
    if args.vehicle:
        raise UsageError(
            "--vehicle names one vehicle; --vehicles N names them uav<1 + instance + i>"
        )
    if args.tlog and "{vehicle}" not in args.tlog:
        raise UsageError("--tlog with --vehicles N: give a name with {vehicle} in it, e.g. "
                         "runs/{vehicle}/flight.tlog")  # fmt: skip
    if args.gcs.startswith(("udpin:", "udp:", "tcpin:")):
        raise UsageError("--gcs with --vehicles N must be a destination (udpout:, tcp:): "
                         "every vehicle sends to it under its own system id")  # fmt: skip
    return [f"uav{1 + args.instance + i}" for i in range(n)]


def _plant_url(args, i: int) -> str:
    """Vehicle i's plant link: --plant's port + i (`plant.daemon.fleet_url`, as the fleet
    plant numbers its endpoints), or udpout:127.0.0.1:4560 + instance + i."""
    from plant.daemon import fleet_url

    if args.plant is None:
        return f"udpout:127.0.0.1:{PLANT_PORT + args.instance + i}"
    try:
        return fleet_url(args.plant, i)
    except ValueError as exc:
        raise UsageError(f"--plant {exc}") from None


def _open_vehicle_links(args, i: int, name: str, links: list) -> tuple:
    """Vehicle i's plant and GCS links and its tlog (each link opened is added to `links`)."""
    from bridge.link import LOCKSTEP_SPIN_S, Link, TlogWriter
    from quadctl.flight.daemon import RECV_TIMEOUT_S

    system = 1 + args.instance + i
    spin = 0.0 if args.realtime or args.vehicles > 1 else LOCKSTEP_SPIN_S
    plant = Link(
        _plant_url(args, i), RECV_TIMEOUT_S, system, spin=spin, signing=_signing(args.signing_key)
    )
    links.append(plant)
    gcs = None
    if args.gcs != "none":
        gcs_signing = _signing(args.gcs_signing_key or args.signing_key)
        gcs = Link(args.gcs, RECV_TIMEOUT_S, system, signing=gcs_signing)
        links.append(gcs)
    tlog = None
    if args.tlog:
        path = Path(args.tlog.replace("{vehicle}", name))
        path.parent.mkdir(parents=True, exist_ok=True)
        tlog = TlogWriter(str(path))
        links.append(tlog)
    return plant, gcs, tlog


def _controller_settings(args, i: int, name: str):
    from quadctl.commands import DEFAULT_VOLUME
    from quadctl.fleet.separation import DEFAULT_THRESHOLD_M
    from quadctl.flight.computer import EstimatorSettings
    from quadctl.flight.daemon import ControllerSettings

    return ControllerSettings(
        trajectory=args.trajectory,
        duration=args.duration,
        lockstep=not args.realtime,
        speed_factor=_speed_factor(args),
        home=_home(args),
        system=1 + args.instance + i,
        vehicle_name=name,
        estimator=EstimatorSettings(args.estimator, args.estimator_time_constant),
        volume=args.flight_volume or DEFAULT_VOLUME,
        on_ground=args.on_ground,
        separation=args.separation or DEFAULT_THRESHOLD_M,
        law=args.controller,
    )


def _controller_session(args, names: list[str], links: list):
    """The zenoh session of every vehicle of this process (None with --no-zenoh); on a bad
    configuration the links are closed and it is a usage error."""
    from bridge.zenoh_link import ZenohConfigError, make_config, open_session

    if args.no_zenoh:
        return None
    try:
        connect = args.zenoh_connect
        endpoint = None if args.zenoh_config or connect else zenoh_endpoint(args)
        session = open_session(make_config(args.zenoh_config, listen=endpoint, connect=connect))
    except ZenohConfigError as exc:
        for link in links:
            link.close()
        raise UsageError(str(exc)) from None
    where = args.zenoh_config or endpoint or f"a router at {connect}"
    keys = f"quadctl/{names[0]}/*" if len(names) == 1 else f"quadctl/{{{','.join(names)}}}/*"
    print(f"controller: zenoh on {where}, keys {keys}", file=sys.stderr, flush=True)
    return session


def _parameter_store(path: str | None):
    """The store of `--params FILE` (loaded now: a bad file is one error line)."""
    from quadctl.flight.gcs import ParamError, ParameterStore

    try:
        return ParameterStore(path)
    except ParamError as exc:
        raise UsageError(str(exc)) from None


def _check_on_ground(args) -> None:
    if args.on_ground and args.trajectory == "helix":
        raise UsageError("--on-ground waits on the ground: it takes no --trajectory helix")


def _add_ground_station(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--on-ground",
        action="store_true",
        help="start on the ground, disarmed, waiting for a ground station (arm, takeoff, "
        "mission) or zenoh commands (refused until armed)",
    )
    p.add_argument(
        "--params",
        metavar="FILE",
        help="MAVLink parameters ([params] NAME = value) loaded at the start; a GCS's "
        "PARAM_SET is saved here (created if missing)",
    )


def _record_path(args, name: str, fleet: bool) -> Path | None:
    """Where a vehicle's record streams (--out DIR, or DIR/<vehicle>/ for several)."""
    if not args.out:
        return None
    return (Path(args.out) / name if fleet else Path(args.out)) / args.record_file


def _record_meta(args) -> dict:
    """The run's settings in the record's sidecar."""
    return {"scenario": args.scenario, "gains": args.gains or "shipped",
            "controller": args.controller, "source": "controller"}  # fmt: skip


def _mcap_followers(args, names: list[str], fleet: bool) -> list:
    """With --out (and not --no-mcap): a `python -m quadctl.flight_log` process per vehicle
    writing its flight.mcap from its record as it streams, off the control loop."""
    from quadctl.processes import spawn

    if not args.out or not args.mcap:
        return [None] * len(names)
    return [
        spawn(
            [sys.executable, "-m", "quadctl.flight_log", str(path.parent), path.name],
            stdin=subprocess.PIPE,
            text=True,
        )
        for path in (_record_path(args, name, fleet) for name in names)
    ]


def _close_follower(follower, metrics: dict | None, tag: str) -> None:
    """Hand a vehicle's MCAP follower the metrics and let it write the file's end (at most
    MCAP_CLOSE_S; a follower still writing then is stopped, the file readable to its last
    chunk)."""
    try:
        follower.stdin.write(json.dumps(metrics or {}) + "\n")
        follower.stdin.close()
        follower.wait(MCAP_CLOSE_S)
    except (OSError, subprocess.TimeoutExpired):
        follower.kill()
        print(f"{tag}: flight.mcap not finished in {MCAP_CLOSE_S:g} s: its summary is "
              "missing", file=sys.stderr, flush=True)  # fmt: skip


def _finish_controllers(daemons, names: list[str], args, gains, followers: list) -> None:
    """Each vehicle's summary on stderr, its record (streamed) and flight.mcap finished;
    the metrics on stdout: one vehicle's as today, several as {"vehicles": [{"name",
    ...}]} (--json) or a block per vehicle."""
    from quadctl.flight_log import MCAP_FILE

    fleet = len(daemons) > 1
    report = []
    for daemon, name, follower in zip(daemons, names, followers, strict=True):
        print(daemon.summary(), file=sys.stderr, flush=True)
        daemon.recorder.close()
        metrics = daemon.metrics()
        if follower is not None:
            _close_follower(follower, metrics, daemon.tag)
        if args.out and len(daemon.recorder):
            written = f"record and {MCAP_FILE}" if follower is not None else "record"
            where = _record_path(args, name, fleet).parent
            print(f"{daemon.tag}: {written} written to {where}", file=sys.stderr, flush=True)
        if metrics is None:
            print(f"{daemon.tag}: fewer than two steps flown: no metrics", file=sys.stderr)
        report.append((name, daemon, metrics))
    mode = "real time" if args.realtime else "lockstep"
    if fleet and args.json:
        vehicles = [{"name": n, **(m or {"error": "no metrics"})} for n, _, m in report]
        print(json.dumps({"vehicles": vehicles}), flush=True)
        return
    for name, daemon, metrics in report:
        if metrics is None:
            continue
        header = (
            f"{daemon.steps * daemon.dt:g} s over MAVLink ({mode}) at {gains.control_rate:g} Hz, "
            f"trajectory {args.trajectory}, controller {args.controller}, gains "
            f"{args.gains or 'shipped'}"
        )
        emit_metrics(metrics, args.json, f"{name}: {header}" if fleet else header)


def _add_foxglove(p) -> None:
    from quadctl.flight_log import LIVE_HZ

    p.add_argument(
        "--foxglove",
        nargs="?",
        const=FOXGLOVE_PORT,
        type=port_number,
        metavar="PORT",
        help=f"serve the flight live to the Foxglove app on ws://127.0.0.1:PORT (default "
        f"{FOXGLOVE_PORT}): the channels of flight.mcap at {LIVE_HZ:g} Hz, a fleet's "
        "under /uav<i>",
    )


def _add_controller(sub) -> None:
    p = sub.add_parser(
        "controller",
        help="the flight controller as a MAVLink SITL daemon",
        description="Run the BSMC/ISMC cascade of SPEC §2 against a MAVLink plant: in "
        "lockstep answer each HIL_STATE with HIL_ACTUATOR_CONTROLS, in real time command at "
        "the control rate on its own clock, each command predicted to the moment it acts "
        "(SPEC §7); send GCS telemetry (SPEC §4).",
    )
    p.add_argument(
        "--plant",
        metavar="URL",
        help="pymavlink connection string (default udpout:127.0.0.1:4560 + instance)",
    )
    p.add_argument(
        "--instance",
        type=non_negative_int,
        default=0,
        metavar="N",
        help="vehicle N: plant port 4560 + N, system id 1 + N (default 0)",
    )
    p.add_argument(
        "--vehicles",
        type=positive_int,
        default=1,
        metavar="N",
        help="fly N vehicles from this one process (a fleet plant's): vehicle i on plant "
        "port (--plant's, or 4560 + instance) + i, system id 1 + instance + i, zenoh keys "
        "quadctl/uav<1 + instance + i>/, all on one zenoh session; --out DIR/<vehicle>/, "
        "--tlog with {vehicle} in its name (default 1)",
    )
    p.add_argument(
        "--gcs",
        default=GCS_URL,
        metavar="URL|none",
        help=f"where telemetry goes (default {GCS_URL})",
    )
    _add_rate(p, "the gains' control_rate, 500 Hz")
    p.add_argument(
        "--trajectory",
        choices=TRAJECTORY_CHOICES,
        default="hover",
        help="initial trajectory: hover where the first state is (default), or the "
        "paper's helix starting at the first state's time",
    )
    add_gains(p)
    add_controller(p)
    add_scenario(p, "selects the gains case; the plant carries the disturbances")
    add_vehicle_file(p)
    p.add_argument(
        "--duration",
        type=positive_float,
        metavar="S",
        help="stop after S simulated seconds (default: run until signalled)",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="the plant runs in real time: command at the control rate on this process's "
        "clock, each command predicted to the moment it acts (default: lockstep, answer "
        "each state)",
    )
    p.add_argument(
        "--speed-factor",
        type=positive_float,
        metavar="F",
        help="with --realtime: the plant's simulated seconds per wall-clock second (default 1)",
    )
    p.add_argument("--tlog", metavar="FILE", help="write the MAVLink traffic as a .tlog")
    p.add_argument("--out", metavar="DIR", help="stream record.npy and flight.mcap here")
    p.add_argument(
        "--record-file",
        default=RECORD_FILE,
        metavar="NAME",
        help=f"the record's file name under --out (default {RECORD_FILE})",
    )
    p.add_argument("--mcap", action=argparse.BooleanOptionalAction, default=True,
                   help="with --out, write flight.mcap too (default: yes; `up` writes its own "
                   "from the truth and passes --no-mcap)")  # fmt: skip
    _add_foxglove(p)
    p.add_argument(
        "--json", action="store_true", help="print the metrics as one JSON object on stdout"
    )
    _add_home(p)
    p.add_argument(
        "--estimator",
        choices=ESTIMATOR_SOURCES,
        default="auto",
        help="what predicts the position and velocity between measurements: the "
        "accelerometer, the model and the commanded thrust, or auto (default): the "
        "accelerometer until it is found absent or implausible, then the model",
    )
    p.add_argument(
        "--estimator-time-constant",
        type=non_negative_float,
        default=0.05,
        metavar="S",
        help="complementary filter on the quantised position and velocity (default 0.05 s; "
        "0 = fly on the raw measurements)",
    )
    _add_zenoh(p)
    p.add_argument(
        "--no-zenoh", action="store_true", help="MAVLink only: no zenoh session, no commands"
    )
    _add_signing(p, gcs=True)
    _add_ground_station(p)
    p.set_defaults(func=cmd_controller)


# --- up ---------------------------------------------------------------------------------------


def cmd_up(args) -> int:
    from bridge.zenoh_link import ZenohConfigError, make_config
    from quadctl.cli.up import fly_up

    _speed_factor(args)
    vehicle_name(args)
    load_flight_params(args)  # a bad vehicle or gains file: one error line, nothing started
    _check_secure(args)
    from quadctl.cli.up import signing_key

    _signing(signing_key(args))  # a bad key file: one error line, nothing started
    try:  # likewise a bad zenoh option
        make_config(args.zenoh_config, listen=None if args.zenoh_config else args.zenoh_endpoint)
    except ZenohConfigError as exc:
        raise UsageError(str(exc)) from None
    if args.trajectory is None:
        args.trajectory = "hover" if args.on_ground else "helix"
    _check_on_ground(args)
    _parameter_store(args.params)  # a bad parameters file: one error line, nothing started
    if args.duration is None and args.trajectory == "helix":
        args.duration = 30.0
    if args.lockstep and args.realtime:
        raise UsageError("--lockstep and --realtime exclude each other")
    return fly_up(args)


def _check_secure(args) -> None:
    """`up --secure DIR`: a directory `quadctl secure init` wrote, and no other security
    option beside it."""
    if not args.secure:
        return
    from quadctl.secure import KEY_FILE

    for option in ("zenoh_config", "zenoh_endpoint", "signing_key"):
        if getattr(args, option):
            raise UsageError(f"--secure and --{option.replace('_', '-')} exclude each other")
    for name in (KEY_FILE, "router.json5", "controller.json5", "sender.json5"):
        if not (Path(args.secure) / name).is_file():
            raise UsageError(
                f"--secure {args.secure}: no {name} there (write it with "
                f"`quadctl secure init {args.secure}`)"
            )


def _add_up(sub) -> None:
    p = sub.add_parser(
        "up",
        help="fly a scenario over MAVLink: plant and controller as processes",
        description="Start the plant and the controller as separate processes on loopback "
        "(free ports when the defaults are taken), fly a scenario to the end, print the "
        "metrics of SPEC §3 and write the record, the tlog and the plots.",
    )
    add_scenario(p, "1 no disturbance, 2 white noise, 3 wind gusts")
    p.add_argument("--seed", type=int, default=0, help="disturbance seed (default 0)")
    p.add_argument(
        "--duration",
        type=positive_float,
        metavar="S",
        help="simulated seconds (default: 30, as in the paper, for the helix; until Ctrl-C "
        "for hover)",
    )
    p.add_argument(
        "--vehicles",
        type=positive_int,
        default=1,
        metavar="N",
        help="a fleet: one plant simulating N vehicles on a 3 m grid (seed + i each), a "
        "controller per vehicle (zenoh keys quadctl/uav<i+1>/, system id 1 + i), all "
        "meeting at one zenoh router; records and plots under OUT/uav<i+1>/ (default 1)",
    )
    p.add_argument(
        "--controller-processes",
        choices=("one", "each"),
        default="one",
        help="a fleet's controllers: all in one `controller --vehicles N` process (default: "
        "it flies more vehicles in real time, see the README), or a process each",
    )
    add_gains(p)
    add_controller(p)
    add_vehicle_file(p)
    p.add_argument(
        "--trajectory",
        choices=TRAJECTORY_CHOICES,
        help="what to fly: the paper's helix (default) or hover at the start, taking "
        "commands from `quadctl send` or a ground station until stopped (the default "
        "with --on-ground)",
    )
    _add_rate(p, "500 Hz")
    _add_realtime(p)
    p.add_argument(
        "--state-message",
        choices=STATE_MESSAGE_CHOICES,
        default="euler",
        help="euler = HIL_STATE (default), quaternion = HIL_STATE_QUATERNION",
    )
    add_substeps(p)
    p.add_argument(
        "--gcs",
        default=GCS_URL,
        metavar="URL|none",
        help=f"where the controller sends telemetry (default {GCS_URL})",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        help="write record.npy, flight.tlog, flight.mcap (as it flies) and plots here "
        "(default runs/<date-time>)",
    )
    _add_foxglove(p)
    p.add_argument(
        "--json", action="store_true", help="print the metrics as one JSON object on stdout"
    )
    _add_zenoh(p)
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="keep lockstep in an open-ended run (hover without --duration runs in real time)",
    )
    _add_signing(p)
    p.add_argument(
        "--secure",
        metavar="DIR",
        help="fly with the setup `quadctl secure init DIR` wrote: MAVLink 2 signing on the "
        "plant and GCS links, and a zenoh router with TLS, passwords and ACL, which the "
        "controller joins (send with --zenoh-config DIR/sender.json5)",
    )
    _add_ground_station(p)
    p.set_defaults(func=cmd_up)


# --- router -----------------------------------------------------------------------------------


def cmd_router(args) -> int:
    from quadctl.zenoh_router import run_router

    return run_router(args.listen, args.zenoh_config)


def _add_router(sub) -> None:
    p = sub.add_parser(
        "router",
        help="a zenoh router (for setups across containers or hosts)",
        description="Run a zenoh session in router mode until SIGINT/SIGTERM, so controllers "
        "and senders on other hosts can meet through it (SPEC §5).",
    )
    p.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help="zenoh endpoint to listen on, repeatable (default tcp/0.0.0.0:7447, or the config's)",
    )
    p.add_argument(
        "--zenoh-config",
        metavar="FILE.json5",
        help="the router's zenoh configuration (TLS, user/password, ACL: the router.json5 "
        "of `quadctl secure init`); file names in it are relative to it",
    )
    p.set_defaults(func=cmd_router)


# --- impair -----------------------------------------------------------------------------------


def udp_address(text: str) -> tuple[str, int]:
    """`HOST:PORT` -> (host, port)."""
    host, _, port = text.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not host or not 0 <= number <= 65535:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host, number


def probability(text: str) -> float:
    """`0.05` or `5%` -> 0.05."""
    percent = text.endswith("%")
    try:
        value = float(text[:-1] if percent else text) / (100.0 if percent else 1.0)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a fraction or a percentage, got {text!r}"
        ) from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be between 0 and 1 (0 % and 100 %), got {text!r}")
    return value


def outage(text: str) -> tuple[float, float]:
    """`START:DURATION` in seconds -> (start, duration)."""
    start, _, duration = text.partition(":")
    try:
        a, d = float(start), float(duration)
    except ValueError:
        a = d = -1.0
    if not (a >= 0.0 and d > 0.0):
        raise argparse.ArgumentTypeError(f"expected START:DURATION in seconds, got {text!r}")
    return a, d


def cmd_impair(args) -> int:
    from bridge.impair import Impairment, LinkImpairer

    try:
        impairment = Impairment(
            args.loss,
            args.duplicate,
            args.latency_ms / 1000.0,
            args.jitter_ms / 1000.0,
            tuple(args.outage or ()),
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    try:
        proxy = LinkImpairer(args.listen, args.to, impairment, args.seed)
    except OSError as exc:
        raise UsageError(f"--listen {args.listen[0]}:{args.listen[1]}: {exc.strerror}") from None
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: proxy.stop())
    host, port = proxy.listen
    print(
        f"impair: {host}:{port} <-> {args.to[0]}:{args.to[1]}, {impairment.describe()}, "
        f"seed {args.seed}",
        file=sys.stderr,
        flush=True,
    )
    until = None if args.duration is None else time.perf_counter() + args.duration
    try:
        proxy.run(until)
    finally:
        proxy.close()
        print(proxy.summary(), file=sys.stderr, flush=True)
    return 0


def _add_impair(sub) -> None:
    p = sub.add_parser(
        "impair",
        help="a bad UDP link on purpose: loss, duplicates, delay, reordering, outages",
        description="Forward UDP datagrams between a client (e.g. the controller, pointed at "
        "--listen with --plant udpout:HOST:PORT) and --to (e.g. the plant), losing, "
        "duplicating and delaying each one at random (seeded; each direction on its own), "
        "so a flight can be rehearsed on a bad link. Runs until SIGINT/SIGTERM or --duration "
        "and ends with a summary line of what it did.",
    )
    p.add_argument(
        "--listen", type=udp_address, required=True, metavar="HOST:PORT", help="clients send here"
    )
    p.add_argument(
        "--to", type=udp_address, required=True, metavar="HOST:PORT", help="forward to here"
    )
    p.add_argument(
        "--loss", type=probability, default=0.0, metavar="P", help="drop probability (0.05 or 5%%)"
    )
    p.add_argument(
        "--duplicate",
        type=probability,
        default=0.0,
        metavar="P",
        help="probability that a datagram is sent twice",
    )
    p.add_argument(
        "--latency-ms",
        type=non_negative_float,
        default=0.0,
        metavar="MS",
        help="constant one-way delay, each way (default 0)",
    )
    p.add_argument(
        "--jitter-ms",
        type=non_negative_float,
        default=0.0,
        metavar="MS",
        help="extra delay uniform in [0, MS] per datagram: reorders datagrams closer than "
        "that (default 0)",
    )
    p.add_argument(
        "--outage",
        type=outage,
        action="append",
        metavar="START:DURATION",
        help="drop everything, both ways, for DURATION s from START s after the first "
        "datagram (repeatable)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the random decisions (default 0)")
    p.add_argument(
        "--duration", type=positive_float, metavar="S", help="stop after S wall-clock seconds"
    )
    p.set_defaults(func=cmd_impair)


# --- secure ---------------------------------------------------------------------------------


def cmd_secure_init(args) -> int:
    from quadctl.secure import DEFAULT_CONNECT, SecureInitError, init, usage

    try:
        init(args.dir, args.host or [], args.listen, args.connect or [DEFAULT_CONNECT], args.force)
    except SecureInitError as exc:
        raise UsageError(str(exc)) from None
    print(usage(args.dir))
    return 0


def _add_secure(sub) -> None:
    from quadctl.secure import DEFAULT_CONNECT, DEFAULT_LISTEN

    p = sub.add_parser(
        "secure",
        help="make the keys, certificates and configs of a secured setup",
        description="Security setup (SPEC §7): `secure init DIR` writes a MAVLink 2 signing "
        "key, a certificate authority with a certificate for each zenoh role (router, "
        "controller, sender, watcher), the router's passwords and the zenoh configurations "
        "(TLS with mutual authentication, user/password, ACL), every file 0600.",
    )
    actions = p.add_subparsers(dest="action", metavar="ACTION", parser_class=type(p))
    actions.required = True
    q = actions.add_parser("init", help="write a secured setup into DIR")
    q.add_argument("dir", metavar="DIR")
    q.add_argument(
        "--host",
        action="append",
        metavar="NAME",
        help="a further host name or address the certificates are valid for, repeatable "
        "(e.g. the router's container name); localhost and 127.0.0.1 always are",
    )
    q.add_argument(
        "--listen",
        default=DEFAULT_LISTEN,
        metavar="ENDPOINT",
        help=f"where the router listens (default {DEFAULT_LISTEN})",
    )
    q.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"where the clients find the router, repeatable: tried in order (default "
        f"{DEFAULT_CONNECT})",
    )
    q.add_argument("--force", action="store_true", help="replace an existing setup in DIR")
    q.set_defaults(func=cmd_secure_init)


def add_sitl_commands(sub) -> None:
    """Register `plant`, `controller`, `up`, `router`, `impair` and `secure`."""
    _add_plant(sub)
    _add_controller(sub)
    _add_up(sub)
    _add_router(sub)
    _add_impair(sub)
    _add_secure(sub)
