"""Child processes that never outlive their parent.

`spawn` starts a quadctl process (or any command) with the parent's pid in its
environment; `die_with_parent`, the first thing every quadctl process does, asks Linux to
send it SIGTERM when that parent dies (`PR_SET_PDEATHSIG`, which holds even when the
parent is SIGKILLed), and exits at once if the parent is already gone. SIGTERM is each
daemon's clean stop: an orphan writes its logs and ends.
"""

from __future__ import annotations

import ctypes
import gc
import io
import math
import os
import signal
import subprocess
import sys
import threading
import time

PARENT_ENV = "QUADCTL_PARENT_PID"
_PR_SET_PDEATHSIG = 1


def spawn(cmd: list[str], **popen) -> subprocess.Popen:
    """`subprocess.Popen(cmd, **popen)`, the child told to die with this process (call
    it from the main thread: the death signal follows the thread that started the child)."""
    env = dict(popen.pop("env", None) or os.environ)
    env[PARENT_ENV] = str(os.getpid())
    return subprocess.Popen(cmd, env=env, **popen)


def die_with_parent() -> None:
    """If `spawn` started this process: SIGTERM when the parent dies; exit now if it has."""
    parent = os.environ.pop(PARENT_ENV, None)
    if parent is not None and sys.platform.startswith("linux"):
        die_with(int(parent))


def die_with(parent: int, sig: int = signal.SIGTERM) -> None:
    """`sig` when this process's parent, `parent`, dies; exit now if it has (also a pool
    worker's initializer: its parent the process that started the pool)."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(_PR_SET_PDEATHSIG, sig, 0, 0, 0) != 0:
        return
    if os.getppid() != parent:  # it died before the request was made
        sys.exit(f"quadctl: the process that started this one ({parent}) has exited")


def ignore_stop_signals() -> None:
    """The command has done its work: SIGINT and SIGTERM now change nothing, and the
    process ends quickly. (Python puts its own handlers back to the defaults as it shuts
    down, so a stop request arriving then — `up` stopping a plant that is already ending —
    would kill the process, its exit status −2, instead of letting it end; ignored
    handlers it leaves in place. The objects alive now are frozen out of the collections
    Python makes as it exits: with the compiled core loaded they took 0.4–1.2 s.)"""
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
    gc.freeze()


def usable_cpus() -> list[int]:
    """The CPUs this process may run on, in order (all of them where Linux's affinity
    calls are not available)."""
    try:
        return sorted(os.sched_getaffinity(0))
    except AttributeError:
        return list(range(os.cpu_count() or 1))


def pin_to_cpu(cpu: int) -> None:
    """The calling thread runs on CPU `cpu` only, and so do the threads it starts after
    (Linux: the threads already started keep their CPUs). A real-time fleet's plant and
    controller loops each keep a core: otherwise the plant's SCHED_FIFO period preempted
    the controller wherever the scheduler had put them."""
    os.sched_setaffinity(0, {cpu})


def run_when_idle(idle: bool = True) -> bool:
    """The calling thread under SCHED_IDLE (`idle`: it gets a core only when nothing else
    wants it, and a waking real-time plant or controller takes the core from it at once)
    or back under SCHED_OTHER. False where Linux's scheduling classes are not available."""
    policy = os.SCHED_IDLE if idle else os.SCHED_OTHER
    try:
        os.sched_setscheduler(0, policy, os.sched_param(0))
    except (AttributeError, OSError):
        return False
    return True


def whole_lines_on_stderr() -> None:
    """stderr writes each line whole, in one write. The daemons of one `up` share its
    stderr, and under PYTHONUNBUFFERED (write-through) `print` wrote a line's text and
    its newline apart: another process's line could land between them (seen on a fresh
    clone: the controller's summary and the plant's run together on one line)."""
    if isinstance(sys.stderr, io.TextIOWrapper):
        sys.stderr.reconfigure(write_through=False, line_buffering=True)


def settle_heap() -> None:
    """Collect once, then freeze what survives (`gc.freeze`): a daemon calls it before its
    loop. The start-up's objects — imports, compiled kernels, the daemons themselves — are
    then out of the collector's reach, so its first full collection (25–95 ms here, on
    allocations counted since start-up) does not land in the flight's first second, where
    it stopped every vehicle of a fleet for that long (10 vehicles: 45–94 periods lost
    each in the first second, 1–22 with this)."""
    gc.collect()
    gc.freeze()


#: A flight loop under `QuietHeap` collects this often (wall-clock seconds).
HEAP_COLLECT_S = 10.0


class QuietHeap:
    """A flight loop's heap: settled, then no automatic collections while it flies
    (`begin` to `end`), and one full collection every `every` seconds of wall
    time when the loop calls `tend`. Automatic collections, triggered by allocation
    counts, stopped a loop at any moment: in a 20-vehicle controller, 116-152 young
    collections and 10-13 of the middle generation in 20 s, 0.2 ms (p50) and up to
    8.7 ms each, every vehicle waiting. A flight makes no reference cycles (one flown
    with collection off leaves none to collect at its end), so the scheduled collection
    frees nothing; it only walks what the last 10 s made and kept (7-9 ms at 20
    vehicles, nearly all the tuples of the fleet's plans; 0.04 ms in the plant). It
    stays, should some path make cycles. Automatic collection comes back at `end`."""

    def __init__(self, every: float = HEAP_COLLECT_S):
        self.every = every
        self.collections = 0  # those `tend` made
        self._next = math.inf
        self._was_enabled = True

    def begin(self) -> None:
        """The loop starts, its start-up's objects made (the vehicles' zenoh keys among
        them): the heap settled again (`settle_heap`), automatic collection stopped."""
        settle_heap()
        self._was_enabled = gc.isenabled()
        gc.disable()
        self._next = time.perf_counter() + self.every

    def tend(self, now: float) -> None:
        """A full collection if one is due at `now` (time.perf_counter)."""
        if now >= self._next:
            self._next = now + self.every
            self.collections += 1
            gc.collect()

    def end(self) -> None:
        """The loop has ended: automatic collection as before `begin`."""
        if self._was_enabled:
            gc.enable()


def release_free_memory() -> None:
    """Give the C heap's free pages back to the system (glibc's `malloc_trim`; nothing
    elsewhere). A long flight's logging frees as much as it allocates, but the freed
    chunks are scattered among live ones and the resident size creeps up (≈ 2 MB a
    quarter hour with foxglove's per-step logging, measured): this returns them."""
    try:
        trim = ctypes.CDLL(None).malloc_trim
    except AttributeError:  # not glibc
        return
    trim(0)
