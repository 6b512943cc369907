"""`up`'s ports: the defaults when they are free, else ports the kernel hands out, never
port 0 (a plant bound there and controllers sending there never meet: `up` hung); and its
reading of the controllers' reports."""

from __future__ import annotations

import socket
import subprocess
import sys

from quadctl.cli.up import _Output, _port_free, free_port, free_ports


def test_a_taken_default_gives_free_ports_not_port_zero():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        default = taken.getsockname()[1]
        assert free_port(default) not in (0, default)
        first = free_ports(default, 2)
        assert first not in (0, default)
        assert _port_free(first) and _port_free(first + 1)
    assert free_port(0) != 0


def test_a_controllers_report_larger_than_a_pipe_is_read_while_it_runs():
    """A fleet controller's report can outgrow the pipe's 64 KiB: `up` reads it as it
    comes, so the controller can exit (it once blocked writing, and `up` waited for it)."""
    big = 1_000_000
    proc = subprocess.Popen([sys.executable, "-c", f"print('x' * {big})"],
                            stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        output = _Output(proc.stdout)
        assert proc.wait(timeout=20) == 0
        assert output.text() == "x" * big + "\n"
    finally:
        proc.kill()
        proc.wait()
