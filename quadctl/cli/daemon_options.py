"""The options the daemons share (rate, real time, home, zenoh, signing, the ground station,
the live view) and what they turn into. Argument definitions import only the standard
library and quadctl's light modules, so `quadctl --help` stays fast."""

from __future__ import annotations

import argparse

from quadctl.cli.options import (
    UsageError,
    flight_volume,
    port_number,
    positive_float,
)

PLANT_PORT = 4560
GCS_URL = "udpout:127.0.0.1:14550"
FOXGLOVE_PORT = 8765  # the Foxglove app's default for a WebSocket connection
STATE_MESSAGE_CHOICES = ("euler", "quaternion")
TRAJECTORY_CHOICES = ("hover", "helix")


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


def add_rate(p: argparse.ArgumentParser, default: str) -> None:
    p.add_argument(
        "--rate",
        type=positive_float,
        metavar="HZ",
        help=f"control rate; plant and controller must agree (default {default})",
    )


def add_realtime(p: argparse.ArgumentParser) -> None:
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


def cpu_number(text: str) -> int:
    """--cpu: a CPU this process may run on."""
    from quadctl.processes import usable_cpus

    cpus = usable_cpus()
    try:
        cpu = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a CPU number, got {text!r}") from None
    if cpu not in cpus:
        listed = ", ".join(map(str, cpus))
        raise argparse.ArgumentTypeError(f"CPU {cpu} is not one this process may use ({listed})")
    return cpu


def add_cpu(p: argparse.ArgumentParser, loop: str) -> None:
    p.add_argument(
        "--cpu",
        type=cpu_number,
        metavar="N",
        help=f"run {loop} on CPU N only (`up` gives a real-time fleet's plant and its "
        "controllers a CPU each, so the plant's deadlines do not preempt the controllers)",
    )


def add_home(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--home",
        type=home_point,
        metavar="LAT,LON,ALT",
        help="geodetic origin of the local frame (default 47.397742,8.545594,488)",
    )


def add_zenoh(p: argparse.ArgumentParser) -> None:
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


def speed_factor(args) -> float:
    if args.speed_factor is not None and not args.realtime:
        raise UsageError("--speed-factor needs --realtime")
    return args.speed_factor or 1.0


def spin_of(args) -> float:
    from plant.daemon import SPIN_S

    if args.spin_ms is None:
        return SPIN_S
    if not args.realtime:
        raise UsageError("--spin-ms needs --realtime")
    return args.spin_ms / 1000.0


def home_of(args):
    from bridge.frames import DEFAULT_HOME

    return args.home or DEFAULT_HOME


def add_signing(p: argparse.ArgumentParser, gcs: bool = False) -> None:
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


def signing_of(path: str | None):
    """The (Signer, Verifier) of a link keyed by the file `path`, or None."""
    if path is None:
        return None
    from bridge.signing import SigningKeyError, link_signing

    try:
        return link_signing(path)
    except SigningKeyError as exc:
        raise UsageError(str(exc)) from None


_LOOPBACK = ("127.", "localhost", "[::1]", "::1")


def check_exposure(listen: str, signed: bool, allow_unsigned: bool) -> None:
    """A plant reachable from other hosts takes motor commands from any of them: only with
    a signing key, unless the user says otherwise."""
    host = listen.split(":", 1)[1] if ":" in listen else listen
    if signed or allow_unsigned or host.startswith(_LOOPBACK):
        return
    raise UsageError(
        f"--listen {listen} takes motor commands from any host that can reach it: give "
        "--signing-key FILE (`quadctl secure init DIR` makes one), or --allow-unsigned"
    )


def add_foxglove(p) -> None:
    from quadctl.params import LIVE_HZ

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


def add_ground_station(p: argparse.ArgumentParser) -> None:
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


def check_on_ground(args) -> None:
    if args.on_ground and args.trajectory == "helix":
        raise UsageError("--on-ground waits on the ground: it takes no --trajectory helix")


def parameter_store(path: str | None):
    """The store of `--params FILE` (loaded now: a bad file is one error line)."""
    from quadctl.flight.gcs import ParamError, ParameterStore

    try:
        return ParameterStore(path)
    except ParamError as exc:
        raise UsageError(str(exc)) from None
