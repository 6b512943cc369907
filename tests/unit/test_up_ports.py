"""`up`'s ports: the defaults when they are free, else ports the kernel hands out, never
port 0 (a plant bound there and controllers sending there never meet: `up` hung); its
reading of the controllers' reports; the CPUs it gives a real-time fleet's processes."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from quadctl.cli.main import build_parser
from quadctl.cli.up import _Output, _placed, _port_free, free_port, free_ports, placement
from quadctl.processes import usable_cpus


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


def _cpus_of(cmd: list[str]) -> str | None:
    return cmd[cmd.index("--cpu") + 1] if "--cpu" in cmd else None


@pytest.mark.skipif(len(usable_cpus()) < 2, reason="one CPU: nothing to keep apart")
def test_a_real_time_fleet_gets_the_plant_on_one_cpu_and_its_controllers_on_the_others():
    """Real time, two vehicles or more: the plant (and the router) on the first CPU, each
    controller process on one of the others in turn; said in one line. Lockstep and a
    single vehicle are left to the scheduler."""
    first, *rest = usable_cpus()
    plant, controllers = ["plant"], [["controller 1"], ["controller 2"], ["controller 3"]]

    def placed(*argv):
        return _placed(build_parser().parse_args(["up", *argv]), plant, controllers)

    p, c = placed("--vehicles", "3", "--realtime")
    assert _cpus_of(p) == str(first)
    assert [_cpus_of(cmd) for cmd in c] == [str(rest[k % len(rest)]) for k in range(3)]
    assert placement((first, rest)).startswith(f"the plant and the router on CPU {first}, ")
    for argv in (("--vehicles", "3", "--duration", "5"), ("--vehicles", "1", "--realtime")):
        p, c = placed(*argv)
        assert _cpus_of(p) is None and all(_cpus_of(cmd) is None for cmd in c), argv


def test_a_cpu_this_process_may_not_use_is_a_usage_error():
    done = subprocess.run(
        [sys.executable, "-m", "quadctl", "plant", "--cpu", str(max(usable_cpus()) + 1)],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert done.returncode == 2 and "is not one this process may use" in done.stderr
