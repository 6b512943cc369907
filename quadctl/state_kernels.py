"""The functions of `quadctl.state` compiled (numba nopython, float64, cached) from their one
source, for every kernel that needs them: the laws (`quadctl.control.numeric` passes them
on), the model and the wire (`bridge.wire_kernels`):

    wrap_pi(angle) -> float                          quadctl.state.wrap_pi
    elapsed(t, last, period) -> float                quadctl.state.elapsed
    rotation(attitude) -> ((3,), (3,), (3,))         quadctl.state.rotation

math.fmod, which numba lacks, is given to nopython code here as np.fmod (both exact); it is
registered on import, before any kernel calling it compiles.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.extending import overload

from quadctl import state as _state


@overload(math.fmod)
def _fmod(x, y):  # math.fmod for nopython code: exact, as the C library's fmod
    if isinstance(x, types.Float) and isinstance(y, types.Float):

        def impl(x, y):
            return np.fmod(x, y)

        return impl
    return None


wrap_pi = njit(cache=True)(_state.wrap_pi)
elapsed = njit(cache=True)(_state.elapsed)
rotation = njit(cache=True)(_state.rotation)
