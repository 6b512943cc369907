"""Shared fixtures: the shipped vehicle and gain sets."""

from __future__ import annotations

from dataclasses import replace

import pytest
from sitl_harness import Daemon, free_tcp_port

from quadctl.params import GroundParams, load_gains, load_vehicle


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
    """Start quadctl daemons; each is killed when the test ends (a controller gets a free
    zenoh endpoint unless the test names one)."""
    started: list[Daemon] = []

    def start(*args: str, **kw) -> Daemon:
        if args[0] == "controller" and "--zenoh-endpoint" not in args:
            args = (*args, "--zenoh-endpoint", f"tcp/127.0.0.1:{free_tcp_port()}")
        d = Daemon(*args, **kw)
        started.append(d)
        return d

    yield start
    for d in started:
        d.kill()
