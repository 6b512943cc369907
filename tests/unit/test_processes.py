"""A quadctl command that has done its work ignores SIGINT and SIGTERM: a stop request
arriving while Python shuts down (when its handlers are the defaults again) cannot kill it
with −2 instead of letting it end. A long flight's free heap memory goes back to the
system."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from quadctl.cli.main import main
from quadctl.processes import (
    QuietHeap,
    pin_to_cpu,
    release_free_memory,
    run_when_idle,
    settle_heap,
    usable_cpus,
)


def test_a_finished_command_ignores_stop_signals(capsys):
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        assert main(["schema", "setpoint"]) == 0
        assert '"title"' in capsys.readouterr().out
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
        assert signal.getsignal(signal.SIGTERM) == signal.SIG_IGN
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        kb = next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))
    return kb / 1024


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim")
def test_free_memory_scattered_among_live_blocks_goes_back_to_the_system():
    # 200 MB of 100 kB blocks (below glibc's mmap threshold: from the heap), every tenth
    # kept alive: the freed ones lie between live ones, and stay resident until trimmed
    blocks = [np.ones(12_500) for _ in range(2_000)]
    kept = blocks[::10]
    del blocks
    before = _rss_mb()
    release_free_memory()
    assert before - _rss_mb() > 100, "the freed blocks were not given back"
    assert all(float(b[0]) == 1.0 for b in kept)


def test_a_settled_heap_leaves_the_start_up_objects_out_of_every_collection():
    """After `settle_heap` the objects made before it are frozen: a full collection does
    not look at them (the start-up's garbage is collected first)."""
    import gc

    kept = [[i] for i in range(20_000)]  # start-up objects, tracked by the collector
    cycle: list = []
    cycle.append(cycle)  # start-up garbage: a cycle only a collection frees
    del cycle
    try:
        settle_heap()
        assert gc.get_freeze_count() >= len(kept)
        assert len(gc.get_objects()) < 1_000  # what a collection still walks
        assert gc.collect() == 0  # the cycle went before the freeze
    finally:
        gc.unfreeze()


class _Node:
    """A weakly referenced object, to see when a cycle through it is collected."""


def test_a_quiet_heap_collects_only_when_tended_then_gives_automatic_collection_back():
    """While a loop flies (`QuietHeap.begin` to `end`) allocations trigger no collection:
    a cycle stays until `tend` is due, which collects it; `end` turns collection on."""
    import gc
    import weakref

    heap = QuietHeap(every=5.0)
    try:
        heap.begin()
        node = _Node()
        node.cycle = node
        ref = weakref.ref(node)
        del node
        kept = [[i] for i in range(20_000)]  # enough to trigger young collections
        assert ref() is not None, "an automatic collection ran inside the quiet heap"
        heap.tend(time.perf_counter())  # not due yet
        assert ref() is not None and heap.collections == 0
        heap.tend(time.perf_counter() + 5.0)
        assert ref() is None and heap.collections == 1
        assert len(kept) == 20_000
    finally:
        heap.end()
        gc.unfreeze()
    assert gc.isenabled()


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="Linux's affinity calls")
def test_a_pinned_thread_runs_on_its_cpu_and_the_others_keep_theirs():
    """`pin_to_cpu` pins the calling thread (the flight loop's), not the threads already
    running (a controller's log followers, zenoh's): they keep every CPU."""
    cpus = usable_cpus()
    seen = []

    def body():
        pin_to_cpu(cpus[-1])
        seen.append(os.sched_getaffinity(0))

    thread = threading.Thread(target=body)
    thread.start()
    thread.join(timeout=10)
    assert seen == [{cpus[-1]}]
    assert sorted(os.sched_getaffinity(0)) == cpus  # this thread's are as they were


def test_a_thread_runs_when_idle_and_comes_back_to_normal_priority():
    seen = []

    def body():
        seen.append((run_when_idle(True), os.sched_getscheduler(0)))
        seen.append((run_when_idle(False), os.sched_getscheduler(0)))

    thread = threading.Thread(target=body)
    thread.start()
    thread.join(5)
    assert seen == [(True, os.SCHED_IDLE), (True, os.SCHED_OTHER)]
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # the caller's thread untouched


def test_a_log_follower_follows_on_an_idle_core(tmp_path):
    from quadctl.flight_log import FlightFollower

    stop = threading.Event()
    thread = FlightFollower(tmp_path).follow(stop)
    try:
        deadline = time.monotonic() + 5
        while os.sched_getscheduler(thread.native_id) != os.SCHED_IDLE:
            assert time.monotonic() < deadline, "the follower never went idle"
            time.sleep(0.01)
    finally:
        stop.set()
        thread.join(5)
    assert not thread.is_alive()


def test_a_starved_log_follower_catches_up_at_normal_priority(tmp_path, monkeypatch):
    """Its wait ends a while after its poll was due (no idle core): the poll is made at
    normal priority; the next, on time, on an idle core again."""
    from quadctl import flight_log

    monkeypatch.setattr(flight_log, "FOLLOW_S", 0.01)
    monkeypatch.setattr(flight_log, "CATCH_UP_S", 0.05)
    follower = flight_log.FlightFollower(tmp_path)
    policies = []
    monkeypatch.setattr(follower, "poll", lambda: policies.append(os.sched_getscheduler(0)))

    class Starving:  # the thread's waits: one returns 0.2 s late, the third stops it
        waits = 0

        def wait(self, timeout: float) -> bool:
            self.waits += 1
            time.sleep(timeout + (0.2 if self.waits == 1 else 0.0))
            return self.waits >= 3

    follower.follow(Starving()).join(5)
    assert policies == [os.SCHED_OTHER, os.SCHED_IDLE]


WRITER = """
import sys, time
from quadctl.processes import whole_lines_on_stderr
if sys.argv[1] == "whole":
    whole_lines_on_stderr()
print("half a line", end="", file=sys.stderr)
print("ready", flush=True)
time.sleep(0.5)
print(" and its end", file=sys.stderr)
"""


@pytest.mark.parametrize("whole", [True, False])
def test_a_line_reaches_stderr_whole_even_unbuffered(whole):
    """Under PYTHONUNBUFFERED, nothing of a line is written before its end (another
    process sharing the stream cannot land in its middle); without the setting it is."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-c", WRITER, "whole" if whole else "as is"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)  # fmt: skip
    try:
        assert proc.stdout.readline() == b"ready\n"
        early = select.select([proc.stderr], [], [], 0.2)[0]
        assert bool(early) is not whole  # the half line is out already only without it
        assert proc.stderr.read() == b"half a line and its end\n"
    finally:
        proc.kill()
        proc.wait(5)
