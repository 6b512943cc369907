"""The command line, run as a user runs it: a real subprocess."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from bridge import schemas
from quadctl import reports
from quadctl.commands import FlightVolume
from quadctl.metrics import METRIC_KEYS

SMALL = FlightVolume(x_max=5, y_max=5, z_min=0.5, z_max=10)  # as test_schema_contract's


def quadctl(*args, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "quadctl", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_simulate_json_and_report(tmp_path):
    out = tmp_path / "run"
    r = quadctl("simulate", "--scenario", "1", "--duration", "12", "--json", "--out", str(out))
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    assert set(METRIC_KEYS) | {"wall_time_s", "realtime_factor"} <= set(m)
    assert m["settle_time_s"] < 1.0 and len(m["peak_error_m"]) == 3
    assert "simulate: t =" in r.stderr  # progress
    assert (out / "record.npy").is_file()
    r = quadctl("report", str(out))
    assert r.returncode == 0, r.stderr
    for name in ("path3d.png", "position.png", "attitude.png", "inputs.png"):
        assert (out / name).stat().st_size > 10_000


def test_simulate_prints_the_metrics_table():
    r = quadctl("simulate", "--duration", "11", "--scenario", "2", "--seed", "4")
    assert r.returncode == 0, r.stderr
    assert "settle time" in r.stdout and "peak error after 10 s" in r.stdout
    assert "scenario 2, seed 4" in r.stdout


def _one_clear_line(r):
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    return lines[0]


@pytest.mark.parametrize(
    "args,needle",
    [
        (("simulate", "--scenario", "4"), "--scenario"),
        (("simulate", "--duration", "-1"), "--duration"),
        (("simulate", "--duration", "nan"), "--duration"),
        (("simulate", "--gains", "/no/such/file.toml"), "--gains"),
        (("report", "/no/such/dir"), "record.npy"),
        (("fly",), "invalid choice"),
        (("send", "setpoint", "0", "0", "1", "--zenoh-endpoint", "garbage"), "--zenoh-endpoint"),
        (("send", "setpoint", "0", "0", "1", "--timeout", "nan"), "--timeout"),
        (("send", "setpoint", "0", "0", "1", "--zenoh-config", "/no/such.json5"), "--zenoh-config"),
        (("watch", "--count", "0"), "--count"),
        (("controller", "--zenoh-endpoint", "garbage", "--gcs", "none"), "--zenoh-endpoint"),
        (("controller", "--vehicle", "uav*", "--gcs", "none"), "--vehicle"),
        (("up", "--zenoh-endpoint", "garbage"), "--zenoh-endpoint"),
        (("plant", "--vehicle", "x.toml"), "unrecognized arguments"),  # no abbreviations
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, needle):
    assert needle in _one_clear_line(quadctl(*args))


def test_a_gains_file_with_a_bad_case_table_is_one_line(tmp_path):
    bad = tmp_path / "g.toml"
    bad.write_text("[case]\n2 = 5\n")
    assert "case" in _one_clear_line(quadctl("simulate", "--gains", str(bad)))


def test_malformed_vehicle_toml_is_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("mass = [\n")
    line = _one_clear_line(quadctl("simulate", "--vehicle", str(bad)))
    assert "bad.toml" in line and "TOML" in line
    neg = tmp_path / "neg.toml"
    neg.write_text("mass = -0.47\n")
    assert "mass" in _one_clear_line(quadctl("simulate", "--vehicle", str(neg)))


def test_a_terminal_sees_a_progress_bar_and_a_pipe_plain_lines(tmp_path):
    """stderr a terminal (a pseudo-terminal here): simulate draws a tqdm bar ending at
    100 %; stderr a pipe: today's plain `simulate: t = ...` lines, no bar characters."""
    import fcntl
    import os
    import pty
    import struct
    import termios

    primary, secondary = pty.openpty()
    fcntl.ioctl(secondary, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "quadctl", "simulate", "--duration", "2", "--json"],
            stdout=subprocess.PIPE, stderr=secondary, text=True,
        )  # fmt: skip
        os.close(secondary)
        chunks = []
        while True:
            try:
                data = os.read(primary, 4096)
            except OSError:  # the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        assert proc.wait(60) == 0
        proc.stdout.close()
    finally:
        os.close(primary)
    shown = b"".join(chunks).decode(errors="replace")
    assert "simulate: 100%|" in shown and "█" in shown and "2.0/2.0 s" in shown, shown
    assert "simulate: t =" not in shown
    piped = subprocess.run([sys.executable, "-m", "quadctl", "simulate", "--duration", "2"],
                           capture_output=True, text=True, timeout=60)  # fmt: skip
    assert "simulate: t = 2.0 / 2.0 s (100 %)" in piped.stderr and "█" not in piped.stderr


def test_the_schema_command_writes_and_prints_them(tmp_path):
    cli = [sys.executable, "-m", "quadctl", "schema"]
    run = subprocess.run([*cli, "--out", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    published = {**schemas.json_schemas(), **reports.json_schemas()}
    assert sorted(run.stdout.split()) == sorted(str(tmp_path / f"{n}.json") for n in published)
    for name, schema in published.items():
        assert json.loads((tmp_path / f"{name}.json").read_text(encoding="utf-8")) == schema
    run = subprocess.run(
        [*cli, "waypoints", "--flight-volume", "5,5,0.5,10"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert (
        run.returncode == 0 and json.loads(run.stdout) == schemas.json_schemas(SMALL)["waypoints"]
    )
    run = subprocess.run([*cli, "setpoints"], capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and "no schema 'setpoints'; allowed: setpoint," in run.stderr
    run = subprocess.run(
        [*cli, "--live", "--flight-volume", "5,5,0.5,10"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 2 and "--live prints the controller's own" in run.stderr
    run = subprocess.run([*cli, "up_report"], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and json.loads(run.stdout) == reports.json_schemas()["up_report"]
    run = subprocess.run([*cli, "up_report", "--live"], capture_output=True, text=True,
                         timeout=60)  # fmt: skip
    assert run.returncode == 2 and "up_report is this quadctl's" in run.stderr
