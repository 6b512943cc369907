"""The SITL test harness: real quadctl daemons as subprocesses on loopback.

Every `Daemon` runs in its own process group and is stopped when its test ends, whatever
happened (`close`: a signal, a bounded wait, then SIGKILL to the group; it never raises, so
a test reports its own first failure, not its cleanup's); ports are picked free by binding
port 0; every wait is bounded. `TEST_RUN_ENV` marks every process the run starts, so the
session's end can check that none is left (tests/conftest.py).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from jsonschema import Draft202012Validator
from pymavlink.dialects.v20 import common as mavlink2

CLI = [sys.executable, "-m", "quadctl"]
SCHEMAS = Path(__file__).resolve().parents[1] / "docs" / "schemas"
WAIT_S = 30.0
STOP_WAIT_S = 20.0  # `close` waits this long for a signalled daemon (its logs) before SIGKILL
TEST_RUN_ENV = "QUADCTL_TEST_RUN"
STARTED: list[Daemon] = []  # every Daemon of the current test (closed when it ends)


class Listener:
    """A plain pymavlink UDP listener (a GCS) on a free port, collecting in the background."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.messages: list = []
        self._stop = threading.Event()
        self._mav = mavlink2.MAVLink(None)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65535)
            except TimeoutError:
                continue
            msgs = self._mav.parse_buffer(data) or []
            self.messages.extend(msgs)

    def close(self) -> list:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()
        return self.messages


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Daemon:
    """A quadctl subprocess whose stderr is collected line by line in the background."""

    def __init__(self, *args: str, stdout=subprocess.PIPE, sigint_ignored: bool = False):
        self.args = args
        self.proc = subprocess.Popen(
            [*CLI, *args],
            stdin=subprocess.DEVNULL,
            stdout=stdout,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,  # its own process group: `close` reaches its children
            # as a shell script's background job starts it: SIGINT ignored
            preexec_fn=_ignore_sigint if sigint_ignored else None,
        )
        STARTED.append(self)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.lines.append(line.rstrip("\n"))

    def wait_line(self, pattern: str, timeout: float = 10.0) -> re.Match:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines):
                m = re.search(pattern, line)
                if m:
                    return m
            if self.proc.poll() is not None:
                self._reader.join(1.0)
                for line in self.lines:
                    if m := re.search(pattern, line):
                        return m
                break
            time.sleep(0.01)
        raise AssertionError(f"no line matching {pattern!r} in {self.lines}")

    def finish(self, timeout: float = 60.0) -> tuple[int, str]:
        """Wait for exit; (status, stdout)."""
        self.proc.wait(timeout)  # stdout holds at most the metrics: no pipe can fill up
        out = self.proc.stdout.read() if self.proc.stdout else ""
        self._reader.join(2.0)
        return self.proc.returncode, out

    def stop(self, sig: int) -> float:
        """Send `sig`, wait for the exit; the seconds it took."""
        start = time.monotonic()
        self.proc.send_signal(sig)
        try:
            self.proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{self.args[0]} still running 10 s after {sig!r}") from None
        took = time.monotonic() - start
        self._reader.join(2.0)
        return took

    def summary(self) -> dict[str, str]:
        for line in reversed(self.lines):
            if " summary " in line:
                return dict(kv.split("=", 1) for kv in line.split(" summary ", 1)[1].split())
        raise AssertionError(f"no summary line in {self.lines}")

    def kill(self) -> None:
        """SIGKILL to its process group, now."""
        self.close(None)

    def close(self, sig: int | None = signal.SIGINT, timeout: float = STOP_WAIT_S) -> int | None:
        """Stop it and everything in its process group: `sig` (None: none), up to `timeout`
        s for it to exit, then SIGKILL to the group. Never raises; its exit status (None if
        it had to be killed)."""
        status = self.proc.poll()
        if status is None and sig is not None:
            with contextlib.suppress(OSError):
                self.proc.send_signal(sig)
            with contextlib.suppress(subprocess.TimeoutExpired):
                status = self.proc.wait(timeout)
        with contextlib.suppress(OSError):  # whatever it left behind in its group
            os.killpg(self.proc.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(5.0)
        self._reader.join(2.0)
        return status


def start_plant(daemons, port: int, *args: str) -> Daemon:
    plant = daemons("plant", "--listen", f"udpin:127.0.0.1:{port}", *args)
    plant.wait_line("plant: listening")
    return plant


def start_controller(daemons, port: int, *args: str, gcs: str = "none") -> Daemon:
    """A real controller flying the plant on `port` (telemetry to `gcs`)."""
    return daemons("controller", "--plant", f"udpout:127.0.0.1:{port}", "--gcs", gcs, *args)


class FakePlant:
    """The plant played by a test: a UDP socket that a real `quadctl controller` sends to.

    Use as a context manager; `state(k)` is the frame of a resting vehicle at step k."""

    def __init__(self, daemons, *controller_args: str):
        from bridge import mavlink as wire
        from bridge.frames import LocalTangentPlane

        self.wire, self.ltp, self.mav = wire, LocalTangentPlane(), wire.new_mavlink(1, 25)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(5.0)
        self.controller = daemons(
            "controller",
            "--plant",
            f"udpout:127.0.0.1:{self.sock.getsockname()[1]}",
            "--gcs",
            "none",
            *controller_args,
        )
        self.sock.settimeout(WAIT_S)  # a loaded machine loads the compiled core slowly
        _, self.address = self.sock.recvfrom(4096)  # its heartbeat starts the exchange
        self.sock.settimeout(5.0)
        self.decoder = wire.Decoder(wire.new_mavlink(1, 25))

    def __enter__(self) -> FakePlant:
        return self

    def __exit__(self, *exc) -> None:
        self.sock.close()

    def state(self, k: int) -> bytes:
        from quadctl.state import VehicleState

        rest = VehicleState(k * 0.002, (0.0, 0.0, 1.0), (0, 0, 0), (0, 0, 0), (0, 0, 0))
        return self.wire.encode_hil_state(self.mav, self.ltp, rest, (0.0, 0.0, 9.8))

    def send(self, frame: bytes) -> None:
        self.sock.sendto(frame, self.address)

    def receive(self, kind, timeout: float = 5.0) -> list[tuple]:
        """(value, frame) of every message of `kind` until nothing comes for `timeout` s."""
        self.sock.settimeout(timeout)
        got = []
        try:
            while True:
                got += [(v, f) for k, v, f in self.decoder.feed(self.sock.recv(4096)) if k is kind]
        except TimeoutError:
            return got

    def answer(self, timeout: float = 5.0) -> tuple | None:
        """The next HIL_ACTUATOR_CONTROLS as (value, frame), or None within `timeout`."""
        self.sock.settimeout(timeout)
        try:
            while True:
                for kind, v, f in self.decoder.feed(self.sock.recv(4096)):
                    if kind is self.wire.HIL_ACTUATOR_CONTROLS:
                        return v, f
        except TimeoutError:
            return None


class Client:
    """A zenoh peer of the controller: status and state collected in the background."""

    def __init__(self, endpoint: str | None = None, vehicle: str = "uav1", session=None):
        from bridge import schemas
        from bridge.zenoh_link import make_config, open_session

        self.schemas, self.keys = schemas, schemas.keys(vehicle)
        self.session = session or open_session(make_config(None, connect=endpoint))
        self.status: list[dict] = []
        self.states: list[dict] = []
        self._lock = threading.Lock()
        self._subs = [
            self.session.declare_subscriber(self.keys.status, self._on_status),
            self.session.declare_subscriber(self.keys.state, self._on_state),
        ]

    def _on_status(self, sample):
        with self._lock:
            self.status.append(json.loads(sample.payload.to_bytes()))

    def _on_state(self, sample):
        with self._lock:
            self.states.append(self.schemas.decode_state(sample.payload.to_bytes()))

    def ask(self, kind: str, payload: bytes, timeout: float = 10.0):
        """(ok, error) of a command sent as a query; None if nobody answered."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for reply in self.session.get(self.keys.command(kind), payload=payload, timeout=2.0):
                if reply.ok is not None:
                    return self.schemas.decode_ack(reply.ok.payload.to_bytes())
            time.sleep(0.1)
        return None

    def wait_status(self, event: str, timeout: float = WAIT_S, **match) -> dict:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                for s in self.status:
                    if s["event"] == event and all(s.get(k) == v for k, v in match.items()):
                        return s
            time.sleep(0.02)
        raise AssertionError(f"no {event} {match} status in {self.status}")

    def latest_state(self) -> dict:
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            with self._lock:
                if self.states:
                    return self.states[-1]
            time.sleep(0.02)
        raise AssertionError("no state received")

    def close(self):
        for sub in self._subs:
            sub.undeclare()
        self.session.close()


def descendants(pid: int) -> set[int]:
    """The live processes below `pid` (children, theirs, ...), from /proc."""
    parents: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if fields[0] != "Z":
                parents[int(entry)] = int(fields[1])  # field 4: the parent's pid
    found, frontier = set(), {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def alive(pids: set[int]) -> set[int]:
    """Those of `pids` still running (zombies count as gone)."""
    left = set()
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as f:
                if f.read().rsplit(")", 1)[1].split()[0] != "Z":
                    left.add(pid)
        except OSError:
            continue
    return left


def wait_gone(pids: set[int], timeout: float) -> set[int]:
    """Wait (at most `timeout` s) for `pids` to end; those still running."""
    deadline = time.monotonic() + timeout
    while (left := alive(pids)) and time.monotonic() < deadline:
        time.sleep(0.05)
    return left


def report_violations(report: dict, name: str) -> list[str]:
    """Where an `up --json` report breaks its published schema, docs/schemas/NAME.json (a
    key it does not name, a number as a string, ...): a line each."""
    schema = json.loads((SCHEMAS / f"{name}.json").read_text(encoding="utf-8"))
    errors = Draft202012Validator(schema).iter_errors(report)
    return [f"/{'/'.join(map(str, e.absolute_path))}: {e.message}" for e in errors]
