"""A quadctl command that has done its work ignores SIGINT and SIGTERM: a stop request
arriving while Python shuts down (when its handlers are the defaults again) cannot kill it
with −2 instead of letting it end. A long flight's free heap memory goes back to the
system."""

from __future__ import annotations

import signal
import sys

import numpy as np
import pytest

from quadctl.cli.main import main
from quadctl.processes import release_free_memory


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
