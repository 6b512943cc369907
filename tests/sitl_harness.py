"""The SITL test harness: real quadctl daemons as subprocesses on loopback.

Every process is started by the `daemons` fixture and stopped (SIGKILL at worst) when the
test ends; ports are picked free by binding port 0; every wait is bounded.
"""

from __future__ import annotations

import re
import socket
import subprocess
import sys
import threading
import time

CLI = [sys.executable, "-m", "quadctl"]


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

    def __init__(self, *args: str, stdout=subprocess.PIPE):
        self.args = args
        self.proc = subprocess.Popen(
            [*CLI, *args],
            stdin=subprocess.DEVNULL,
            stdout=stdout,
            stderr=subprocess.PIPE,
            text=True,
        )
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
        self.proc.wait(timeout=10.0)
        took = time.monotonic() - start
        self._reader.join(2.0)
        return took

    def summary(self) -> dict[str, str]:
        for line in reversed(self.lines):
            if " summary " in line:
                return dict(kv.split("=", 1) for kv in line.split(" summary ", 1)[1].split())
        raise AssertionError(f"no summary line in {self.lines}")

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5.0)


def start_plant(daemons, port: int, *args: str) -> Daemon:
    plant = daemons("plant", "--listen", f"udpin:127.0.0.1:{port}", *args)
    plant.wait_line("plant: listening")
    return plant
