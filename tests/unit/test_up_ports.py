"""`up`'s ports: the defaults when they are free, else ports the kernel hands out, never
port 0 (a plant bound there and controllers sending there never meet: `up` hung)."""

from __future__ import annotations

import socket

from quadctl.cli.up import _port_free, free_port, free_ports


def test_a_taken_default_gives_free_ports_not_port_zero():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        default = taken.getsockname()[1]
        assert free_port(default) not in (0, default)
        first = free_ports(default, 2)
        assert first not in (0, default)
        assert _port_free(first) and _port_free(first + 1)
    assert free_port(0) != 0
