"""`quadctl up`: plant and controller as two processes on loopback, one scenario flown.

The plant starts first; once its UDP port is bound the controller is started against it.
Both inherit stderr (progress, notices, their summaries); the controller's metrics come
back as JSON on its stdout. Every process started here is stopped before returning, on
Ctrl-C and SIGTERM too: SIGINT first (each daemon stops cleanly within a second), then
SIGKILL after `STOP_TIMEOUT_S`.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING

from quadctl.cli.daemon_options import (
    GCS_URL,
    PLANT_PORT,
    STATE_MESSAGE_CHOICES,
    TRAJECTORY_CHOICES,
    add_foxglove,
    add_ground_station,
    add_rate,
    add_realtime,
    add_signing,
    add_zenoh,
    check_on_ground,
    parameter_store,
    signing_of,
    speed_factor,
    vehicle_name,
)
from quadctl.cli.options import (
    UsageError,
    add_controller,
    add_gains,
    add_scenario,
    add_substeps,
    add_vehicle_file,
    emit_metrics,
    load_flight_params,
    positive_float,
    positive_int,
)
from quadctl.processes import spawn, usable_cpus

if TYPE_CHECKING:
    from quadctl.flight_log import FlightFollower
    from quadctl.offline.plotter import Plotter

START_TIMEOUT_S = 10.0
RELAY_WAIT_S = 10.0  # for the plant's last lines once it has exited (its pipe ends at once)
COMPILE_TIMEOUT_S = 600.0  # the plant's start when it compiles the flight core first
STOP_TIMEOUT_S = 3.0
POLL_S = 0.05
PLOT_WORKERS = min(os.cpu_count() or 1, 4)  # processes drawing the figures at the stop
AFTER_PLANT_S = 5.0  # controllers still running this long after the plant ended are stopped
TLOG_FILE = "flight.tlog"
CONTROLLER_RECORD_FILE = "controller_record.npy"
FLEET_RT_PRIORITY = 10  # and runs under SCHED_FIFO (where it may): nothing delays its ticks
FLEET_SPIN_MS = 0.3  # a real-time fleet's plant busy-waits this little: the controllers need cores
PLANT_SUMMARY = re.compile(r"plant: (?:(uav\d+) )?summary ")  # the plant's own, or a vehicle's


def _port_free(port: int, host: str = "127.0.0.1", kind=socket.SOCK_DGRAM) -> bool:
    probe = socket.socket(socket.AF_INET, kind)
    if kind == socket.SOCK_STREAM:  # as servers bind: closed connections (TIME_WAIT) don't count
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        probe.bind((host, port))
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            return False
        raise
    finally:
        probe.close()
    return True


def free_port(preferred: int, host: str = "127.0.0.1", kind=socket.SOCK_DGRAM) -> int:
    """`preferred` if nobody has bound it, else (or for 0) a port the kernel hands out
    (UDP, or TCP with kind=SOCK_STREAM)."""
    if preferred and _port_free(preferred, host, kind):
        return preferred
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def free_ports(preferred: int, count: int, host: str = "127.0.0.1") -> int:
    """The first of `count` consecutive free UDP ports: from `preferred` if they are free,
    else from a port the kernel hands out."""
    start = preferred
    for _ in range(100):
        if all(_port_free(start + i, host) for i in range(count)):
            return start
        start = free_port(0, host) if start == preferred else start + count
    raise UsageError(f"no {count} consecutive free udp ports on {host}")


def default_run_dir() -> Path:
    return Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S")


class _Terminated(Exception):
    """SIGTERM, turned into an exception so the same cleanup runs as for Ctrl-C."""


def _raise_terminated(signum, frame):
    raise _Terminated


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + STOP_TIMEOUT_S
    for p in procs:
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _wait_plant(plant: subprocess.Popen, listening: threading.Event,
                compiling: threading.Event) -> None:  # fmt: skip
    """Until the plant says it listens (its ports bound; longer if it said it compiles the
    flight core). Not by probing the port: a probe is a bind, which the plant's own probe
    could meet."""
    start = time.monotonic()
    while not listening.wait(0.01):
        if plant.poll() is not None:
            raise UsageError(f"the plant exited with status {plant.returncode} before listening")
        limit = COMPILE_TIMEOUT_S if compiling.is_set() else START_TIMEOUT_S
        if time.monotonic() - start > limit:
            raise UsageError(f"the plant did not start listening in {limit:g} s")


def _zenoh_options(args) -> list[str]:
    """The controller's zenoh options: the user's config, or a free loopback endpoint."""
    options = ["--vehicle", args.vehicle or "uav1"]
    if args.separation is not None:
        options += ["--separation", repr(args.separation)]
    if args.flight_volume is not None:
        v = args.flight_volume
        options += ["--flight-volume", f"{v.x_max!r},{v.y_max!r},{v.z_min!r},{v.z_max!r}"]
    if args.secure:
        return [*options, "--zenoh-config", str(Path(args.secure) / "controller.json5")]
    if args.zenoh_config:
        return [*options, "--zenoh-config", args.zenoh_config]
    if args.zenoh_connect:
        return [*options, "--zenoh-connect", args.zenoh_connect]
    endpoint = args.zenoh_endpoint
    if endpoint is None:
        from bridge.zenoh_link import DEFAULT_PORT

        port = free_port(DEFAULT_PORT, kind=socket.SOCK_STREAM)
        endpoint = f"tcp/127.0.0.1:{port}"
        if port != DEFAULT_PORT:
            print(
                f"up: {DEFAULT_PORT} is taken; send commands with --zenoh-endpoint {endpoint}",
                file=sys.stderr,
            )
    return [*options, "--zenoh-endpoint", endpoint]


def _fleet_commands(args, port: int, out: Path, router: str) -> tuple[list[str], list[list[str]]]:
    """The plant of `--vehicles N` and a controller for each vehicle: vehicle i on plant
    port + i, system id 1 + i, zenoh keys quadctl/uav<i+1>/... through the router at
    `router` (unless --zenoh-config names another), record and tlog under out/uav<i+1>/;
    with --controller-processes one, the controllers are one `controller --vehicles N`."""
    n = args.vehicles
    plant, first = _commands(args, port, out)
    plant += ["--vehicles", str(n)]
    if realtime(args):  # the controllers need the cores; the plant its deadlines
        plant += ["--spin-ms", repr(FLEET_SPIN_MS), "--rt-priority", str(FLEET_RT_PRIORITY)]
    if args.controller_processes == "one":
        cmd = list(first)
        cmd[cmd.index("--tlog") + 1] = str(out / "{vehicle}" / TLOG_FILE)
        if "--vehicle" in cmd:
            k = cmd.index("--vehicle")
            del cmd[k : k + 2]
        _connect_to(cmd, router)
        return _placed(args, plant, [[*cmd, "--vehicles", str(n)]])
    controllers = []
    for i in range(n):
        name = f"uav{i + 1}"
        mine = out / name
        mine.mkdir(parents=True, exist_ok=True)
        cmd = list(first)
        cmd[cmd.index("--plant") + 1] = f"udpout:127.0.0.1:{port + i}"
        cmd[cmd.index("--out") + 1] = str(mine)
        cmd[cmd.index("--tlog") + 1] = str(mine / TLOG_FILE)
        cmd[cmd.index("--vehicle") + 1] = name
        if args.foxglove:  # a port each (0: any free one each)
            cmd[cmd.index("--foxglove") + 1] = str(args.foxglove + i)
        _connect_to(cmd, router)
        controllers.append([*cmd, "--instance", str(i)])
    return _placed(args, plant, controllers)


def fleet_cpus(args) -> tuple[int, list[int]] | None:
    """A real-time fleet on two CPUs or more: the CPU of the plant and the router, and
    those of the controller processes (each the next, in turn); None otherwise (the
    scheduler places them). Kept apart, the plant's SCHED_FIFO period no longer preempts
    the controllers (20 vehicles by hand, three pairs: 4-7 deadlines missed against 32-74,
    the worst vehicle commanded 11 points more)."""
    cpus = usable_cpus()
    if args.vehicles < 2 or not realtime(args) or len(cpus) < 2:
        return None
    return cpus[0], cpus[1:]


def placement(cpus: tuple[int, list[int]]) -> str:
    """Where a real-time fleet's processes run, said once at the start."""
    mine = ", ".join(map(str, cpus[1]))
    return (
        f"the plant and the router on CPU {cpus[0]}, the controllers on CPU {mine} "
        "(--cpu: the plant's deadlines do not preempt the controllers)"
    )


def _placed(args, plant: list[str], controllers: list[list[str]]):
    """The command lines with their `--cpu` (`fleet_cpus`), if any."""
    cpus = fleet_cpus(args)
    if cpus is None:
        return plant, controllers
    plant = [*plant, "--cpu", str(cpus[0])]
    others = cpus[1]
    return plant, [
        [*cmd, "--cpu", str(others[k % len(others)])] for k, cmd in enumerate(controllers)
    ]


def arrangement(controller_processes: str, n: int) -> str:
    """Which arrangement a fleet's controllers fly in, said once at the start."""
    if controller_processes == "one":
        return (
            f"the {n} controllers in one process (`controller --vehicles {n}`: one loop, "
            "one zenoh session; it flies the most vehicles in real time on every N "
            "bench/bench_fleet.py tried; --controller-processes each for a process each)"
        )
    return f"a controller process for each of the {n} vehicles (--controller-processes each)"


def _connect_to(cmd: list[str], router: str) -> None:
    """A fleet meets its senders at up's router (unless --zenoh-config names another)."""
    if "--zenoh-endpoint" in cmd:
        k = cmd.index("--zenoh-endpoint")
        cmd[k : k + 2] = ["--zenoh-connect", router]


def _commands(args, port: int, out: Path) -> tuple[list[str], list[str]]:
    base = [sys.executable, "-m", "quadctl"]
    common = ["--scenario", str(args.scenario)]
    if args.vehicle_file:
        common += ["--vehicle-file", args.vehicle_file]
    if args.rate:
        common += ["--rate", repr(args.rate)]
    duration = [] if args.duration is None else ["--duration", repr(args.duration)]
    plant = [
        *base,
        "plant",
        "--listen",
        f"udpin:127.0.0.1:{port}",
        "--seed",
        str(args.seed),
        "--state-message",
        args.state_message,
        "--substeps",
        str(args.substeps),
        "--out",
        str(out),
        *common,
        *duration,
    ]
    controller = [
        *base,
        "controller",
        "--record-file",
        CONTROLLER_RECORD_FILE,
        "--no-mcap",  # up writes flight.mcap from the truth
        "--raw-metrics",  # and fits the report to it
        "--plant",
        f"udpout:127.0.0.1:{port}",
        "--gcs",
        args.gcs,
        "--trajectory",
        args.trajectory,
        "--controller",
        args.controller,
        *(["--gains", args.gains] if args.gains else []),
        "--tlog",
        str(out / TLOG_FILE),
        "--out",
        str(out),
        "--json",
        *common,
        *duration,
        *_zenoh_options(args),
    ]
    if args.on_ground:
        controller.append("--on-ground")
    if args.params:
        controller += ["--params", args.params]
    if args.foxglove is not None:
        controller += ["--foxglove", str(args.foxglove)]
    if realtime(args):
        speed = ["--speed-factor", repr(args.speed_factor or 1.0)]
        plant += ["--realtime", *speed]
        controller += ["--realtime", *speed]
    key = signing_key(args)
    if key is not None:
        plant += ["--signing-key", key]
        controller += ["--signing-key", key]
    return plant, controller


def _truth_metrics(follower: FlightFollower, controller_metrics: dict | None,
                   trajectory: str) -> dict | None:  # fmt: skip
    """The report of what the vehicle did, once its daemons have stopped and `follower`
    has finished (the controller's record with the plant's true states, the run's
    record.npy; the controller's own stays controller_record.npy): the metrics of those
    rows, kept as they streamed, fitted to the flight (`flight_report.fitting_report`, by
    the commands the controller flew); then flight.mcap closed with it. From the
    controller's metrics and record when the plant wrote no truth."""
    from quadctl.flight_report import fitting_report
    from quadctl.record import RECORD_FILE, load_columns

    if controller_metrics is None:
        follower.close(None)
        return None
    commands = controller_metrics.pop("commands", [])
    metrics, record = controller_metrics, CONTROLLER_RECORD_FILE
    if follower.metrics.rows >= 2:
        metrics, record = follower.metrics.result(), RECORD_FILE
        for key in ("wall_time_s", "realtime_factor"):
            metrics[key] = controller_metrics.get(key)
    metrics["failsafes"] = controller_metrics.get("failsafes", [])
    path = follower.directory / record
    report = fitting_report(metrics, commands, trajectory, lambda: load_columns(path))
    follower.close(report)
    return report


def signing_key(args) -> str | None:
    """The MAVLink signing key file of both links: --signing-key, or the secure setup's."""
    if args.secure:
        from quadctl.secure import KEY_FILE

        return str(Path(args.secure) / KEY_FILE)
    return args.signing_key


def _router_endpoint(config_file: Path) -> tuple[str, int]:
    """Host and port of the first endpoint a router configuration listens on."""
    from bridge.zenoh_link import make_config

    endpoint = json.loads(make_config(str(config_file)).get_json("listen/endpoints"))[0]
    return _host_port(endpoint)


def _host_port(endpoint: str) -> tuple[str, int]:
    """Host and port of a zenoh endpoint PROTOCOL/HOST:PORT."""
    host, _, port = endpoint.split("/", 1)[1].rpartition(":")
    return host.strip("[]"), int(port)


def _start_router(secure: str, cpu: list[str]) -> subprocess.Popen:
    """The secure setup's router (`cpu`: its --cpu option, if any), once it accepts
    connections."""
    config = Path(secure) / "router.json5"
    host, port = _router_endpoint(config)
    if not _port_free(port, host, socket.SOCK_STREAM):
        raise UsageError(f"the router's port {host}:{port} ({config}) is already in use")
    router = spawn(
        [sys.executable, "-m", "quadctl", "router", "--zenoh-config", str(config), *cpu],
        stdin=subprocess.DEVNULL,
    )
    _wait_listening(host, port, router, f"{host}:{port}")
    print(
        f"up: secured: signed MAVLink, zenoh over TLS; send commands with "
        f"--zenoh-config {Path(secure) / 'sender.json5'}",
        file=sys.stderr,
    )
    return router


def _start_plain_router(endpoint: str, cpu: list[str]) -> subprocess.Popen:
    """A fleet's meeting point: `quadctl router` on `endpoint` (`cpu`: its --cpu option,
    if any), once it accepts connections."""
    host, port = _host_port(endpoint)
    router = spawn(
        [sys.executable, "-m", "quadctl", "router", "--listen", endpoint, *cpu],
        stdin=subprocess.DEVNULL,
    )
    _wait_listening(host, port, router, endpoint)
    return router


def _wait_listening(host: str, port: int, router: subprocess.Popen, what: str) -> None:
    """Until `router` accepts connections on host:port (`what`, in errors), or fail."""
    deadline = time.monotonic() + START_TIMEOUT_S
    while _port_free(port, host, socket.SOCK_STREAM):
        if router.poll() is not None:
            raise UsageError(f"the router exited with status {router.returncode}")
        if time.monotonic() > deadline:
            router.kill()
            raise UsageError(f"the router did not listen on {what} in {START_TIMEOUT_S:g} s")
        time.sleep(0.02)


def _relay(stream, summaries: dict[str | None, str], listening: threading.Event,
           compiling: threading.Event) -> threading.Thread:  # fmt: skip
    """Pass the plant's stderr through, setting `listening` at its "listening" line (and
    `compiling` at its compiling notice), keeping its summary lines by vehicle (None: the
    plant's own) in `summaries` (in the background, until the stream ends: join the thread
    returned)."""
    from quadctl.compiled import COMPILING

    def run() -> None:
        for line in stream:
            sys.stderr.write(line)
            if line.startswith("plant: listening "):
                listening.set()
            elif COMPILING in line:
                compiling.set()
            elif summary := PLANT_SUMMARY.match(line):
                summaries[summary.group(1)] = line.strip()

    relay = threading.Thread(target=run, daemon=True)
    relay.start()
    return relay


def _plant_summary(summaries: dict[str | None, str], vehicle: str | None, keys: dict):
    """The plant's summary line of `vehicle` (None: its own) as a dict typed by `keys`;
    None if the plant printed none."""
    from quadctl.reports import parse_summary

    line = summaries.get(vehicle)
    return None if line is None else parse_summary(line, keys)


def _seen_by_vehicle(outputs: list[str], vehicles: int) -> list[dict | None]:
    """What each vehicle's controller printed (its metrics or "error", and "controller",
    its summary), None where nothing: one process's {"vehicles": [...]}, or a process's
    object each."""
    seen = [json.loads(o) if o.strip() else None for o in outputs]
    if len(outputs) > 1:
        return seen
    by_vehicle = [None] * vehicles
    for v in (seen[0] or {}).get("vehicles", []):
        by_vehicle[int(v.pop("name")[3:]) - 1] = v
    return by_vehicle


def _fleet_report(args, out: Path, outputs, flight: _Flight, statuses, interrupted) -> int:
    """Each vehicle's metrics from its truth, its controller's and the plant's summaries,
    its plots, one plot of the fleet; one JSON object (`--json`) or a table with a row per
    vehicle."""
    from quadctl.metrics import format_fleet
    from quadctl.reports import PLANT, PLANT_LINK, json_text

    seen_by_vehicle = _seen_by_vehicle(outputs, args.vehicles)
    names = [f"uav{i + 1}" for i in range(args.vehicles)]
    summaries = [seen.pop("controller", None) if seen else None for seen in seen_by_vehicle]
    seen_ok = [None if s is None or "error" in s else s for s in seen_by_vehicle]
    for follower in flight.followers:
        follower.finish()
    flown = [out / name for name, seen in zip(names, seen_ok, strict=True) if seen is not None]
    drawing = flight.draw(flown, fleet=(out, names))  # while the reports are written
    vehicles = []
    for name, seen, summary, follower in zip(names, seen_ok, summaries, flight.followers,
                                             strict=True):  # fmt: skip
        metrics = _truth_metrics(follower, seen, args.trajectory)
        vehicle = {"name": name, **(metrics or {"report": "none", "error": "no metrics"})}
        if summary is not None:
            vehicle["controller"] = summary
        vehicle["plant"] = _plant_summary(flight.plant_summaries, name, PLANT_LINK)
        vehicles.append(vehicle)
    plant = _plant_summary(flight.plant_summaries, None, PLANT)
    _, fleet_plot = drawing.result()
    flight.plotter.close()  # the workers end while the report is printed
    print(
        f"up: records (true states from the plant), tlogs and plots per vehicle under {out}, "
        f"the fleet in {fleet_plot}",
        file=sys.stderr,
    )
    report = {"vehicles": vehicles, "plant": plant}
    mode = f"real time x{args.speed_factor or 1.0:g}" if realtime(args) else "lockstep"
    header = (
        f"{len(vehicles)} vehicles, scenario {args.scenario}, seed {args.seed} + i, "
        f"{mode}, trajectory {args.trajectory}" + (" — interrupted" if interrupted else "")
    )
    print(json_text(report) if args.json else format_fleet(report, header), flush=True)
    if interrupted:
        return 130
    ok = all(s == 0 for s in statuses) and all("error" not in v for v in vehicles)
    return 0 if ok else 1


def realtime(args) -> bool:
    """Real time when asked, and for open-ended runs (hover until stopped, for flying from
    another shell) unless --lockstep is given."""
    return args.realtime or (args.duration is None and not args.lockstep)


class _Output:
    """A process's stdout read by a thread as it comes: a fleet controller's report can
    outgrow a pipe's buffer, and a controller blocked writing it would never exit."""

    def __init__(self, stream) -> None:
        self._chunks: list[str] = []
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream) -> None:
        with contextlib.suppress(OSError, ValueError):
            while chunk := stream.read(65536):
                self._chunks.append(chunk)

    def text(self, timeout: float = 5.0) -> str:
        """All of it, once the process has ended (its stream closed)."""
        self._thread.join(timeout)
        return "".join(self._chunks)


class _Flight:
    """The processes of one `up` and the followers writing its logs as it flies."""

    def __init__(self, out: Path, vehicles: int) -> None:
        self.procs: list[subprocess.Popen] = []  # stopped in this order
        self.plant: subprocess.Popen | None = None
        self.controllers: list[subprocess.Popen] = []
        self.outputs: list[_Output] = []  # each controller's stdout, read as it comes
        self.plant_summaries: dict[str | None, str] = {}  # by vehicle; None: the plant's own
        self.relay: threading.Thread | None = None
        from quadctl.flight_log import FlightFollower

        dirs = [out] if vehicles == 1 else [out / f"uav{i + 1}" for i in range(vehicles)]
        self.followers = [FlightFollower(d, CONTROLLER_RECORD_FILE, truth=True) for d in dirs]
        self.stop_following = threading.Event()
        self.following: list[threading.Thread] = []
        self.plotter: Plotter | None = None  # started with the flight: a stop only draws

    def draw(self, directories: list[Path], fleet: tuple[Path, list[str]] | None = None):
        """Start drawing the figures of each directory's record (and the fleet's) on the
        plotter: a `Drawing`, whose `result()` waits for them."""
        if self.plotter is None:
            self.start_plotter()
        return self.plotter.draw(directories, fleet)

    def start_plotter(self) -> None:
        from quadctl.offline.plotter import Plotter

        self.plotter = Plotter(PLOT_WORKERS)


def _build(args, out: Path) -> tuple[list[str], list[list[str]], str | None]:
    """The plant's and the controllers' command lines; a fleet's router endpoint."""
    if args.vehicles == 1:
        plant_cmd, controller_cmd = _commands(args, free_port(PLANT_PORT), out)
        return plant_cmd, [controller_cmd], None
    from bridge.zenoh_link import DEFAULT_PORT

    port = free_ports(PLANT_PORT, args.vehicles)
    router = (
        args.zenoh_connect
        or args.zenoh_endpoint
        or f"tcp/127.0.0.1:{free_port(DEFAULT_PORT, kind=socket.SOCK_STREAM)}"
    )
    plant_cmd, controller_cmds = _fleet_commands(args, port, out, router)
    return plant_cmd, controller_cmds, router


def _start(args, flight: _Flight, plant_cmd, controller_cmds, router: str | None) -> None:
    """The plant (once it listens), the router if one is needed, the controllers, and the
    followers writing the logs while they fly."""
    plant = spawn(plant_cmd, stdin=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    flight.plant = plant
    flight.procs.append(plant)
    listening, compiling = threading.Event(), threading.Event()
    flight.relay = _relay(plant.stderr, flight.plant_summaries, listening, compiling)
    _wait_plant(plant, listening, compiling)
    cpus = fleet_cpus(args)
    router_cpu = [] if cpus is None else ["--cpu", str(cpus[0])]
    if args.secure:
        flight.procs.append(_start_router(args.secure, router_cpu))
    elif router is not None and args.zenoh_config is None and args.zenoh_connect is None:
        flight.procs.append(_start_plain_router(router, router_cpu))
        print(f"up: {args.vehicles} vehicles; send commands with --vehicle uavN "
              f"--zenoh-endpoint {router}", file=sys.stderr)  # fmt: skip
    if args.vehicles > 1:
        print(f"up: {arrangement(args.controller_processes, args.vehicles)}", file=sys.stderr)
    if cpus is not None:
        print(f"up: {placement(cpus)}", file=sys.stderr)
    for cmd in controller_cmds:
        controller = spawn(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True)
        flight.controllers.append(controller)
        flight.outputs.append(_Output(controller.stdout))
    flight.procs[1:1] = flight.controllers  # stopped before the router: it carries their last words
    flight.following = [f.follow(flight.stop_following) for f in flight.followers]
    flight.start_plotter()


def _watch(flight: _Flight) -> None:
    """Until every controller has ended (or the plant has, and the controllers still
    waiting for states are given up on)."""
    plant, plant_done = flight.plant, None
    while any(c.poll() is None for c in flight.controllers):
        if plant.poll() is not None:
            if plant.returncode != 0:
                raise UsageError(f"the plant failed with status {plant.returncode}")
            plant_done = plant_done or time.monotonic()
            if time.monotonic() - plant_done > AFTER_PLANT_S:
                print(  # a controller that lost its vehicle waits for states for ever
                    f"up: the plant finished {AFTER_PLANT_S:g} s ago; stopping the "
                    "controllers still waiting for states",
                    file=sys.stderr,
                )
                return
        time.sleep(POLL_S)


NOT_WRITTEN = (
    "the merged record's last blocks, flight.mcap's summary, the metrics and the plots "
    "(controller_record.npy, plant.npy and flight.tlog are readable to their last block)"
)


def _stop_all(flight: _Flight) -> bool:
    """Every process stopped (SIGINT, SIGKILL after STOP_TIMEOUT_S) and the followers'
    threads ended; a second Ctrl-C meanwhile kills them all at once (False). SIGTERM is
    ignored while stopping: `timeout` sends one to `up` and one to its process group."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        _stop(flight.procs)
        flight.stop_following.set()
        for thread in flight.following:
            thread.join()
        return True
    except KeyboardInterrupt:
        for p in flight.procs:
            p.kill()
            p.wait()
        print(f"up: stopped at once; not written: {NOT_WRITTEN}", file=sys.stderr)
        return False


def fly_up(args) -> int:
    """Run the flight of `args` (see `quadctl up --help`); the exit status. Phases: build
    the commands, start and watch, stop, report."""
    out = Path(args.out) if args.out else default_run_dir()
    out.mkdir(parents=True, exist_ok=True)
    plant_cmd, controller_cmds, router = _build(args, out)
    flight = _Flight(out, args.vehicles)
    interrupted = False
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    # Ctrl-C stops the flight even where SIGINT came ignored (a job started in the
    # background by a shell script inherits SIGINT ignored, and Python keeps it so)
    previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        _start(args, flight, plant_cmd, controller_cmds, router)
        _watch(flight)
    except (KeyboardInterrupt, _Terminated):
        interrupted = True
        print("up: interrupted, stopping the plant and the controller", file=sys.stderr)
    finally:
        stopped = _stop_all(flight)
    try:
        if not stopped:
            return 130
        return _report(args, out, flight, interrupted)
    except KeyboardInterrupt:
        print(f"up: stopped at once; not written: {NOT_WRITTEN}", file=sys.stderr)
        if flight.plotter is not None:
            flight.plotter.close(at_once=True)
        return 130
    finally:
        if flight.plotter is not None:
            flight.plotter.close()
        signal.signal(signal.SIGINT, previous_int)
        signal.signal(signal.SIGTERM, previous)


def _report(args, out: Path, flight: _Flight, interrupted: bool) -> int:
    """The metrics from the truth, the plots, the report on stdout; the exit status."""
    statuses = [p.returncode for p in flight.procs]
    outputs = [output.text() for output in flight.outputs]
    if flight.relay is not None:
        flight.relay.join(RELAY_WAIT_S)  # the plant has exited: its summary is the stream's last
    if args.vehicles > 1:
        return _fleet_report(args, out, outputs, flight, statuses, interrupted)
    from quadctl.reports import PLANT

    stdout = outputs[0] if outputs else ""
    controller_metrics = json.loads(stdout) if stdout.strip() else None
    summary = controller_metrics.pop("controller", None) if controller_metrics else None
    flight.followers[0].finish()
    drawing = flight.draw([out]) if controller_metrics is not None else None
    metrics = _truth_metrics(flight.followers[0], controller_metrics, args.trajectory)
    if metrics is None or drawing is None:
        print(f"up: no metrics (exit statuses {statuses})", file=sys.stderr)
        return 130 if interrupted else 1
    (plots,), _ = drawing.result()  # drawn while the report was written
    flight.plotter.close()  # the workers end while the report is printed
    print(
        f"up: record (true states from the plant), {TLOG_FILE}, flight.mcap and {len(plots)} "
        f"plots written to {out}",
        file=sys.stderr,
    )
    mode = f"real time x{args.speed_factor or 1.0:g}" if realtime(args) else "lockstep"
    flown = "until stopped" if args.duration is None else f"{args.duration:g} s"
    header = (
        f"scenario {args.scenario}, seed {args.seed}, controller {args.controller}, gains "
        f"{args.gains or 'shipped'}, "
        f"{flown} over MAVLink ({mode}), trajectory {args.trajectory}"
    )
    if interrupted:
        header += " — interrupted"
    plant = _plant_summary(flight.plant_summaries, None, PLANT)
    emit_metrics({**metrics, "plant": plant, "controller": summary}, args.json, header)
    if interrupted:
        return 130
    return 0 if all(s == 0 for s in statuses) else 1


def cmd_up(args) -> int:
    from bridge.zenoh_link import ZenohConfigError, make_config

    speed_factor(args)
    vehicle_name(args)
    load_flight_params(args)  # a bad vehicle or gains file: one error line, nothing started
    _check_secure(args)
    signing_of(signing_key(args))  # a bad key file: one error line, nothing started
    try:  # likewise a bad zenoh option
        make_config(args.zenoh_config, listen=None if args.zenoh_config else args.zenoh_endpoint)
    except ZenohConfigError as exc:
        raise UsageError(str(exc)) from None
    if args.trajectory is None:
        args.trajectory = "hover" if args.on_ground else "helix"
    check_on_ground(args)
    parameter_store(args.params)  # a bad parameters file: one error line, nothing started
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


def add_parser(sub) -> None:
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
    add_rate(p, "500 Hz")
    add_realtime(p)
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
    add_foxglove(p)
    p.add_argument(
        "--json", action="store_true", help="print the metrics as one JSON object on stdout"
    )
    add_zenoh(p)
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="keep lockstep in an open-ended run (hover without --duration runs in real time)",
    )
    add_signing(p)
    p.add_argument(
        "--secure",
        metavar="DIR",
        help="fly with the setup `quadctl secure init DIR` wrote: MAVLink 2 signing on the "
        "plant and GCS links, and a zenoh router with TLS, passwords and ACL, which the "
        "controller joins (send with --zenoh-config DIR/sender.json5)",
    )
    add_ground_station(p)
    p.set_defaults(func=cmd_up)
