"""`quadctl controller`: the flight controller as a MAVLink SITL daemon (SPEC §6)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

from quadctl.cli.daemon_options import (
    GCS_URL,
    PLANT_PORT,
    TRAJECTORY_CHOICES,
    add_cpu,
    add_foxglove,
    add_ground_station,
    add_home,
    add_rate,
    add_signing,
    add_zenoh,
    check_on_ground,
    home_of,
    parameter_store,
    signing_of,
    speed_factor,
    vehicle_name,
    zenoh_endpoint,
)
from quadctl.cli.options import (
    UsageError,
    add_controller,
    add_gains,
    add_scenario,
    add_vehicle_file,
    emit_metrics,
    load_flight_params,
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
    progress_printer,
)
from quadctl.params import ESTIMATOR_SOURCES

MCAP_CLOSE_S = 2.0  # a controller waits this long for its MCAP follower to end the file


def cmd_controller(args) -> int:
    from quadctl import compiled

    compiled.load(lambda text: print(f"controller: {text}", file=sys.stderr, flush=True))
    from bridge.link import LinkError
    from quadctl.flight.daemon import ControllerDaemon, run_fleet
    from quadctl.processes import pin_to_cpu

    check_on_ground(args)
    names = _fleet_names(args)
    vehicle, gains = load_flight_params(args)
    if args.rate is not None:
        gains = dataclasses.replace(gains, control_rate=args.rate)
    params = parameter_store(args.params)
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
        if args.cpu is not None:  # the loop's thread only: the followers keep every CPU
            pin_to_cpu(args.cpu)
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
        _plant_url(args, i), RECV_TIMEOUT_S, system, spin=spin, signing=signing_of(args.signing_key)
    )
    links.append(plant)
    gcs = None
    if args.gcs != "none":
        gcs_signing = signing_of(args.gcs_signing_key or args.signing_key)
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
        speed_factor=speed_factor(args),
        home=home_of(args),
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


def _record_path(args, name: str, fleet: bool) -> Path | None:
    """Where a vehicle's record streams (--out DIR, or DIR/<vehicle>/ for several)."""
    if not args.out:
        return None
    from quadctl.record import RECORD_FILE

    return (Path(args.out) / name if fleet else Path(args.out)) / (args.record_file or RECORD_FILE)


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
    the metrics on stdout: a block per vehicle, or with --json one vehicle's metrics and
    its summary typed under "controller", several as {"vehicles": [{"name", ...}]}."""
    from quadctl.flight_log import MCAP_FILE
    from quadctl.reports import CONTROLLER, json_text, parse_summary

    fleet = len(daemons) > 1
    report = []
    for daemon, name, follower in zip(daemons, names, followers, strict=True):
        summary = daemon.summary()
        print(summary, file=sys.stderr, flush=True)
        daemon.recorder.close()
        metrics = daemon.metrics()
        if metrics is not None and not args.raw_metrics:
            metrics = _fitted(metrics, args, _record_path(args, name, fleet), daemon.tag)
        if follower is not None:
            _close_follower(follower, metrics, daemon.tag)
        if args.out and len(daemon.recorder):
            written = f"record and {MCAP_FILE}" if follower is not None else "record"
            where = _record_path(args, name, fleet).parent
            print(f"{daemon.tag}: {written} written to {where}", file=sys.stderr, flush=True)
        if metrics is None:
            print(f"{daemon.tag}: fewer than two steps flown: no metrics", file=sys.stderr)
        report.append((name, daemon, metrics, parse_summary(summary, CONTROLLER)))
    mode = "real time" if args.realtime else "lockstep"
    if fleet and args.json:
        vehicles = [{"name": n, **(m or {"error": "no metrics"}), "controller": s}
                    for n, _, m, s in report]  # fmt: skip
        print(json_text({"vehicles": vehicles}), flush=True)
        return
    for name, daemon, metrics, summary in report:
        if metrics is None:
            continue
        header = (
            f"{daemon.steps * daemon.dt:g} s over MAVLink ({mode}) at {gains.control_rate:g} Hz, "
            f"trajectory {args.trajectory}, controller {args.controller}, gains "
            f"{args.gains or 'shipped'}"
        )
        shown = {**metrics, "controller": summary} if args.json else metrics
        emit_metrics(shown, args.json, f"{name}: {header}" if fleet else header)


def _fitted(metrics: dict, args, record: Path | None, tag: str) -> dict:
    """The report that fits the flight (`flight_report.fitting_report`), from the
    controller's own record (what it saw); without one (no --out), a flight that is not
    the paper's is reported without its tracking error."""
    from quadctl.flight_report import fitting_report
    from quadctl.record import load_columns

    commands = metrics.pop("commands", [])

    def rows() -> dict | None:
        if record is None or not record.is_file():
            print(f"{tag}: no record (--out DIR): the report has no tracking error",
                  file=sys.stderr, flush=True)  # fmt: skip
            return None
        return load_columns(record)

    return fitting_report(metrics, commands, args.trajectory, rows)


def add_parser(sub) -> None:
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
    add_rate(p, "the gains' control_rate, 500 Hz")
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
        metavar="NAME",
        help="the record's file name under --out (default record.npy)",
    )
    p.add_argument("--mcap", action=argparse.BooleanOptionalAction, default=True,
                   help="with --out, write flight.mcap too (default: yes; `up` writes its own "
                   "from the truth and passes --no-mcap)")  # fmt: skip
    add_foxglove(p)
    p.add_argument(
        "--json", action="store_true", help="print the report as one JSON object on stdout"
    )
    p.add_argument("--raw-metrics", action="store_true",
                   help="print SPEC §3's metrics and the log of the commands flown instead of "
                   "the report fitted to the flight (`up` passes it: it fits its report to "
                   "the plant's true states)")  # fmt: skip
    add_home(p)
    add_cpu(p, "the controller's loop (every vehicle's, with --vehicles)")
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
    add_zenoh(p)
    p.add_argument(
        "--no-zenoh", action="store_true", help="MAVLink only: no zenoh session, no commands"
    )
    add_signing(p, gcs=True)
    add_ground_station(p)
    p.set_defaults(func=cmd_controller)
