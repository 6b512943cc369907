"""How `up` ends: whatever ends it (Ctrl-C, SIGTERM, SIGTERM to its process group, SIGKILL,
its flight's end), no process it started outlives it, and the logs it streamed are
readable; a second Ctrl-C ends it at once."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from sitl_harness import Daemon, descendants, wait_gone

from quadctl.cli.up import CONTROLLER_RECORD_FILE
from quadctl.flight_log import MCAP_FILE
from quadctl.record import TRUTH_FILE, load

pytestmark = pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads /proc")
GONE_S = 10.0  # bounded waits here; how fast a stop is, is bench/bench_stop.py's to say


def flying_up(out, *extra: str, **daemon) -> tuple[Daemon, set[int]]:
    """`up` hovering in real time, and the processes it started (once the controller flies)."""
    up = Daemon("up", "--trajectory", "hover", "--gcs", "none", "--out", str(out), *extra,
                **daemon)  # fmt: skip
    up.wait_line(r"plant: controller at", timeout=30)
    deadline = time.monotonic() + 10
    while len(procs := descendants(up.proc.pid)) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.5)  # a few blocks streamed
    return up, procs


def mcap_contents(path) -> tuple[dict[str, int], dict]:
    """Messages per topic of a complete MCAP (from its summary), and its metrics."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    counts = summary.statistics.channel_message_counts
    steps = {c.topic: counts[i] for i, c in summary.channels.items()}
    return steps, {k: json.loads(v) for k, v in metadata["metrics"].items()}


@pytest.mark.parametrize(
    "how",
    [
        "SIGINT",
        "SIGINT, started with it ignored",
        "SIGTERM",
        "SIGTERM to the group",
        "SIGINT to the group",
    ],
)
def test_a_stop_by_signal_ends_every_process_with_every_log_written(tmp_path, how):
    out = tmp_path / "run"
    up, procs = flying_up(out, "--json", sigint_ignored="ignored" in how)
    how = how.split(",")[0]
    assert len(procs) >= 2  # the plant and the controller
    if how.endswith("to the group"):  # timeout(1), systemd, docker stop; a terminal's Ctrl-C
        os.killpg(up.proc.pid, getattr(signal, how.split()[0]))
    else:
        up.proc.send_signal(getattr(signal, how))
    assert _wait(up) == 130, up.lines[-10:]
    report = json.loads(up.finish(GONE_S)[1])
    metrics = {k: v for k, v in report.items() if k not in ("plant", "controller")}
    assert not wait_gone(procs, GONE_S)
    rec, seen = load(out), load(out / CONTROLLER_RECORD_FILE)
    assert len(rec["t"]) > 500 and np.all(np.diff(rec["t"]) > 0)
    assert len(seen["t"]) >= len(rec["t"])
    steps, logged = mcap_contents(out / MCAP_FILE)
    assert steps["/pose/vehicle"] == len(rec["t"]) == steps["/pose/estimate"]
    assert logged == metrics  # the file was closed with the flight's metrics
    assert (out / "position.png").is_file()


def _wait(up: Daemon) -> int | None:
    """Its exit status after a signal (None if it did not end in GONE_S)."""
    try:
        return up.proc.wait(GONE_S)
    except Exception:
        return None


def test_sigkill_of_up_leaves_no_orphan_and_readable_records(tmp_path):
    out = tmp_path / "run"
    up, procs = flying_up(out)
    plotters = [p for p in procs if b"multiprocessing" in Path(f"/proc/{p}/cmdline").read_bytes()]
    assert plotters  # started with the flight, to draw its figures at the stop
    up.proc.kill()
    up.proc.wait(5)
    assert not wait_gone(procs, GONE_S), "a process up started outlived a SIGKILLed up"
    truth, seen = load(out / TRUTH_FILE), load(out / CONTROLLER_RECORD_FILE)
    assert len(truth["t"]) > 500 and len(seen["t"]) > 500  # what was flown, up to a block


def test_the_end_of_the_flight_ends_every_process(tmp_path):
    up = Daemon("up", "--duration", "1", "--gcs", "none", "--out", str(tmp_path / "run"))
    seen: set[int] = set()
    deadline = time.monotonic() + 60
    while up.proc.poll() is None and time.monotonic() < deadline:
        seen |= descendants(up.proc.pid)
        time.sleep(0.05)
    assert up.proc.wait(5) == 0, up.lines[-10:]
    assert len(seen) >= 2 and not wait_gone(seen, GONE_S)


def test_a_second_ctrl_c_stops_at_once_and_says_what_is_not_written(tmp_path):
    """The controller frozen (SIGSTOP), so the first Ctrl-C's stop must wait for it: the
    second Ctrl-C ends everything at once."""
    out = tmp_path / "run"
    up, procs = flying_up(out)
    controller = next(p for p in procs if b"controller" in Path(f"/proc/{p}/cmdline").read_bytes())
    os.kill(controller, signal.SIGSTOP)
    up.proc.send_signal(signal.SIGINT)
    up.wait_line(r"up: interrupted", timeout=GONE_S)
    up.proc.send_signal(signal.SIGINT)
    assert _wait(up) == 130
    assert not wait_gone(procs, GONE_S)
    up.close()
    assert any("stopped at once; not written: " in line for line in up.lines), up.lines[-5:]
    assert not (out / "position.png").exists()  # the report was not made
