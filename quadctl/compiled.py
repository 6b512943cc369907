"""The flight core's compiled kernels (numba): loaded from numba's cache, or compiled once.

Every kernel module compiles its entry points when imported (`@njit(signature,
cache=True)`), from the cache when it holds them: beside the sources (`__pycache__`), or,
where that cannot be written (a read-only install), in the user's cache directory
(numba's own fallback, `$XDG_CACHE_HOME/numba` or `~/.cache/numba`). `load` imports them
all and, when numba starts compiling one (rather than loading it), says so once.
"""

from __future__ import annotations

import contextlib
import importlib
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
COMPILE_S = 60  # about what a first compilation takes on a 2-core machine
COMPILING = "compiling the flight core, once"  # `up` waits longer when a daemon says it


def load(say: Callable[[str], None] | None = None, modules=KERNEL_MODULES) -> float:
    """Import every kernel module; `say` (once) that the core is compiling as soon as numba
    starts compiling a kernel its cache did not hold. The seconds it took."""
    from numba.core import event

    start = time.perf_counter()
    with contextlib.ExitStack() as listening:
        if say is not None:
            listening.enter_context(event.install_listener("numba:compile", _notice(say)))
        for name in modules:
            importlib.import_module(name)
    return time.perf_counter() - start


def _notice(say: Callable[[str], None]):
    """A numba event listener that says COMPILING when the first compilation starts
    (loading a kernel from the cache is no compile event)."""
    from numba.core import event

    class Notice(event.Listener):
        said = False

        def on_start(self, event) -> None:
            if not self.said:
                self.said = True
                say(f"{COMPILING}: ≈ {COMPILE_S} s (later runs load it from the cache)")

        def on_end(self, event) -> None:
            pass

    return Notice()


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
