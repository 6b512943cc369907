"""Shared fixtures: the shipped vehicle and gain sets; every daemon a test starts is
stopped when it ends, and the run fails if any quadctl process it started outlives it."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import time
import uuid
from dataclasses import replace
from pathlib import Path

import pytest
from sitl_harness import STARTED, TEST_RUN_ENV, Daemon, free_tcp_port

from quadctl.params import GroundParams, load_gains, load_vehicle

RUN_ID = os.environ.setdefault(TEST_RUN_ENV, uuid.uuid4().hex)  # inherited by every child
LEFTOVER_GRACE_S = 10.0  # processes still ending at the run's end get this long


@pytest.fixture(scope="session", autouse=True)
def _flight_core_compiled():
    """The compiled flight core loaded once before any test (compiled, on a fresh clone),
    so no daemon a test starts compiles it while the test waits on it."""
    from quadctl import compiled

    compiled.load(lambda text: sys.stderr.write(f"\ntests: {text}\n"))


@pytest.fixture(scope="session")
def vehicle():
    return load_vehicle()


@pytest.fixture(scope="session")
def in_the_air(vehicle):
    """The vehicle with no ground under it: the equations of motion alone, for tests of
    free fall, spins and attitude dynamics that start at z = 0."""
    return replace(vehicle, ground=GroundParams(enabled=False))


@pytest.fixture(scope="session")
def tuned():
    return load_gains("tuned")


@pytest.fixture
def daemons():
    """Start quadctl daemons (a controller gets a free zenoh endpoint unless the test
    names one); each is stopped when the test ends."""

    def start(*args: str, **kw) -> Daemon:
        if args[0] == "controller" and "--zenoh-endpoint" not in args:
            args = (*args, "--zenoh-endpoint", f"tcp/127.0.0.1:{free_tcp_port()}")
        return Daemon(*args, **kw)

    return start


@pytest.fixture(autouse=True)
def _stop_the_daemons():
    """Every Daemon the test started, and its process group, gone when it ends."""
    yield
    while STARTED:
        STARTED.pop().close(signal.SIGKILL)


def quadctl_processes_of_this_run() -> dict[int, str]:
    """pid → command line of every live process (but this one) carrying this run's marker
    and running quadctl (or a multiprocessing worker of one: `up`'s plotters)."""
    marker = f"{TEST_RUN_ENV}={RUN_ID}".encode()
    found = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit() or int(proc.name) == os.getpid():
            continue
        try:
            if marker not in (proc / "environ").read_bytes().split(b"\0"):
                continue
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            state = (proc / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if ("quadctl" in cmdline or "multiprocessing" in cmdline) and state != "Z":
            found[int(proc.name)] = cmdline
    return found


@pytest.hookimpl(trylast=True)  # after the session's fixtures are torn down
def pytest_sessionfinish(session, exitstatus):
    """Fail the run if a quadctl process it started is still alive (after a grace for
    those still stopping), and kill them."""
    if not sys.platform.startswith("linux"):
        return
    deadline = time.monotonic() + LEFTOVER_GRACE_S
    while (left := quadctl_processes_of_this_run()) and time.monotonic() < deadline:
        time.sleep(0.2)
    if not left:
        return
    sys.stderr.write(f"\n{len(left)} quadctl process(es) outlived the test run:\n")
    for pid, cmdline in left.items():
        sys.stderr.write(f"  {pid}: {cmdline}\n")
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    session.exitstatus = pytest.ExitCode.TESTS_FAILED
