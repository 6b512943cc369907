"""The flight core's compiled kernels (numba): loaded from numba's cache, or compiled once.

Every kernel module compiles its entry points when imported (`@njit(signature,
cache=True)`), from the cache when it holds them: beside the sources (`__pycache__`), or,
where that cannot be written (a read-only install), in the user's cache directory
(numba's own fallback, `$XDG_CACHE_HOME/numba` or `~/.cache/numba`). `load` imports them
all and, if that takes long enough to be a compilation, says so once.
"""

from __future__ import annotations

import importlib
import threading
import time
from collections.abc import Callable

KERNEL_MODULES = (
    "quadctl.model.dynamics",
    "quadctl.control.cascade",
    "quadctl.control.pid",
    "quadctl.control.se3",
    "quadctl.offline.simulate",
    "quadctl.flight.estimator",
    "bridge.wire_kernels",
    "quadctl.metrics",
)
NOTICE_AFTER_S = 3.0  # far longer than loading from the cache takes: it is compiling
COMPILE_S = 60  # about what a first compilation takes on a 2-core machine
COMPILING = "compiling the flight core, once"  # `up` waits longer when a daemon says it


def load(say: Callable[[str], None] | None = None, modules=KERNEL_MODULES) -> float:
    """Import every kernel module; if it has not finished NOTICE_AFTER_S after numba's own
    import, `say` (once) that the core is compiling. The seconds it took."""
    import numba  # noqa: F401 — its own import (≈ 1 s) is not the core's compilation

    start = time.perf_counter()
    timer = None
    if say is not None:
        text = f"{COMPILING}: ≈ {COMPILE_S} s (later runs load it from the cache)"
        timer = threading.Timer(NOTICE_AFTER_S, say, (text,))
        timer.daemon = True
        timer.start()
    try:
        for name in modules:
            importlib.import_module(name)
    finally:
        if timer is not None:
            timer.cancel()
    return time.perf_counter() - start


def compiled_now(modules=KERNEL_MODULES) -> int:
    """How many kernel signatures this process compiled (rather than loaded from the
    cache): 0 once the cache holds the core."""
    from numba.core.registry import CPUDispatcher

    count = 0
    for name in modules:
        for value in vars(importlib.import_module(name)).values():
            if isinstance(value, CPUDispatcher):
                count += sum(value.stats.cache_misses.values())
    return count
