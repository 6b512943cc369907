"""`quadctl up`: plant and controller as two processes on loopback, one scenario flown.

The plant starts first; once its UDP port is bound the controller is started against it.
Both inherit stderr (progress, notices, their summaries); the controller's metrics come
back as JSON on its stdout. Every process started here is stopped before returning, on
Ctrl-C and SIGTERM too: SIGINT first (each daemon stops cleanly within a second), then
SIGKILL after `STOP_TIMEOUT_S`.
"""

from __future__ import annotations

import errno
import json
import signal
import socket
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import numpy as np

from quadctl.cli import UsageError, emit_metrics

PLANT_PORT = 4560
START_TIMEOUT_S = 10.0
STOP_TIMEOUT_S = 3.0
POLL_S = 0.05
TLOG_FILE = "flight.tlog"
CONTROLLER_RECORD_FILE = "controller_record.npz"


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
    """`preferred` if nobody has bound it, else a port the kernel hands out (UDP, or TCP
    with kind=SOCK_STREAM)."""
    if _port_free(preferred, host, kind):
        return preferred
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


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


def _wait_bound(port: int, plant: subprocess.Popen) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while _port_free(port):
        if plant.poll() is not None:
            raise UsageError(f"the plant exited with status {plant.returncode} before listening")
        if time.monotonic() > deadline:
            raise UsageError(f"the plant did not bind udp port {port} in {START_TIMEOUT_S:g} s")
        time.sleep(0.01)


def _zenoh_options(args) -> list[str]:
    """The controller's zenoh options: the user's config, or a free loopback endpoint."""
    options = ["--vehicle", args.vehicle]
    if args.flight_volume is not None:
        v = args.flight_volume
        options += ["--flight-volume", f"{v.x_max!r},{v.y_max!r},{v.z_min!r},{v.z_max!r}"]
    if args.secure:
        return [*options, "--zenoh-config", str(Path(args.secure) / "controller.json5")]
    if args.zenoh_config:
        return [*options, "--zenoh-config", args.zenoh_config]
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
        "--plant",
        f"udpout:127.0.0.1:{port}",
        "--gcs",
        args.gcs,
        "--trajectory",
        args.trajectory,
        "--gains",
        args.gains,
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
    if realtime(args):
        speed = ["--speed-factor", repr(args.speed_factor or 1.0)]
        plant += ["--realtime", *speed]
        controller += ["--realtime", *speed]
    key = signing_key(args)
    if key is not None:
        plant += ["--signing-key", key]
        controller += ["--signing-key", key]
    return plant, controller


def _truth_metrics(out: Path, controller_metrics: dict) -> dict:
    """Metrics of what the vehicle did: the controller's record (reference, commands) with
    the plant's true states, saved as the run's record.npz; the controller's own record
    (its estimate of the state) is kept as controller_record.npz. Falls back to the
    controller's metrics when the plant wrote no truth."""
    from quadctl.offline.metrics import flight_metrics
    from quadctl.record import RECORD_FILE, TRUTH_FILE, load, with_truth

    if not (out / TRUTH_FILE).is_file() or not (out / RECORD_FILE).is_file():
        return controller_metrics
    seen = (out / RECORD_FILE).rename(out / CONTROLLER_RECORD_FILE)
    merged = with_truth(load(seen), load(out / TRUTH_FILE))
    if len(merged["t"]) < 2:
        return controller_metrics
    np.savez_compressed(out / RECORD_FILE, **merged)
    metrics = flight_metrics(merged, float(merged["meta_dt"]))
    for key in ("wall_time_s", "realtime_factor"):
        metrics[key] = controller_metrics.get(key)
    return metrics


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
    host, _, port = endpoint.split("/", 1)[1].rpartition(":")
    return host.strip("[]"), int(port)


def _start_router(secure: str) -> subprocess.Popen:
    """The secure setup's router, once it accepts connections."""
    config = Path(secure) / "router.json5"
    host, port = _router_endpoint(config)
    if not _port_free(port, host, socket.SOCK_STREAM):
        raise UsageError(f"the router's port {host}:{port} ({config}) is already in use")
    router = subprocess.Popen(
        [sys.executable, "-m", "quadctl", "router", "--zenoh-config", str(config)],
        stdin=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + START_TIMEOUT_S
    while _port_free(port, host, socket.SOCK_STREAM):
        if router.poll() is not None:
            raise UsageError(f"the router exited with status {router.returncode}")
        if time.monotonic() > deadline:
            router.kill()
            raise UsageError(f"the router did not listen on {host}:{port} in {START_TIMEOUT_S:g} s")
        time.sleep(0.02)
    print(
        f"up: secured: signed MAVLink, zenoh over TLS; send commands with "
        f"--zenoh-config {Path(secure) / 'sender.json5'}",
        file=sys.stderr,
    )
    return router


def realtime(args) -> bool:
    """Real time when asked, and for open-ended runs (hover until stopped, for flying from
    another shell) unless --lockstep is given."""
    return args.realtime or (args.duration is None and not args.lockstep)


def fly_up(args) -> int:
    """Run the flight of `args` (see `quadctl up --help`); the exit status."""
    out = Path(args.out) if args.out else default_run_dir()
    out.mkdir(parents=True, exist_ok=True)
    port = free_port(PLANT_PORT)
    plant_cmd, controller_cmd = _commands(args, port, out)
    procs: list[subprocess.Popen] = []
    interrupted = False
    controller: subprocess.Popen | None = None
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        plant = subprocess.Popen(plant_cmd, stdin=subprocess.DEVNULL)
        procs.append(plant)
        _wait_bound(port, plant)
        if args.secure:
            procs.append(_start_router(args.secure))
        controller = subprocess.Popen(
            controller_cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True
        )
        procs.insert(1, controller)  # stopped before the router, which carries its last words
        while controller.poll() is None:
            if plant.poll() is not None and plant.returncode != 0:
                raise UsageError(f"the plant failed with status {plant.returncode}")
            time.sleep(POLL_S)
    except (KeyboardInterrupt, _Terminated):
        interrupted = True
        print("up: interrupted, stopping the plant and the controller", file=sys.stderr)
    finally:
        # A second Ctrl-C or SIGTERM (`timeout` sends one to the process and one to its
        # group) must not cut the shutdown short: the children get theirs from _stop.
        previous_int = signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        try:
            _stop(procs)
        finally:
            signal.signal(signal.SIGINT, previous_int)
            signal.signal(signal.SIGTERM, previous)
    stdout = controller.stdout.read() if controller is not None and controller.stdout else ""
    statuses = [p.returncode for p in procs]
    controller_metrics = json.loads(stdout) if stdout.strip() else None
    if controller_metrics is None:
        print(f"up: no metrics (exit statuses {statuses})", file=sys.stderr)
        return 130 if interrupted else 1
    metrics = _truth_metrics(out, controller_metrics)
    from quadctl.offline.report import draw_report

    plots = draw_report(out)
    print(
        f"up: record (true states from the plant), {TLOG_FILE} and {len(plots)} plots "
        f"written to {out}",
        file=sys.stderr,
    )
    mode = f"real time x{args.speed_factor or 1.0:g}" if realtime(args) else "lockstep"
    flown = "until stopped" if args.duration is None else f"{args.duration:g} s"
    header = (
        f"scenario {args.scenario}, seed {args.seed}, gains {args.gains}, "
        f"{flown} over MAVLink ({mode}), trajectory {args.trajectory}"
    )
    if interrupted:
        header += " — interrupted"
    emit_metrics(metrics, args.json, header)
    if interrupted:
        return 130
    return 0 if all(s == 0 for s in statuses) else 1
