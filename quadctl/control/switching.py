"""Sgn of (25) and (33) with an optional boundary layer, and the boundary layer's share.

Kernels (numba nopython, float64, cached; callable from Python and from @njit code):

    sgn(s, width) -> float
    boundary_add(counts, s0, s1, s2, width) -> None     counts: float64[COUNTS_SIZE]

Counts layout (float64[COUNTS_SIZE]): COUNT_STEPS the control steps since reset,
COUNT_INSIDE those with every axis of the switching variable inside its layer.
"""

from __future__ import annotations

import numpy as np
from numba import njit

COUNT_STEPS = 0
COUNT_INSIDE = 1
COUNTS_SIZE = 2


@njit(cache=True)
def sgn(s, width):
    """sat(s/ε) for ε = width > 0; the literal sign function (sgn 0 = 0) for ε = 0."""
    if width > 0.0:
        v = s / width
        return 1.0 if v > 1.0 else -1.0 if v < -1.0 else v
    return 1.0 if s > 0.0 else -1.0 if s < 0.0 else 0.0


@njit(cache=True)
def boundary_add(counts, s0, s1, s2, width):
    """One control step of the switching variable (s0, s1, s2): counted, and counted inside
    when every axis is in the boundary layer |s| ≤ ε = width (never for ε = 0)."""
    counts[COUNT_STEPS] += 1.0
    if width > 0.0 and abs(s0) <= width and abs(s1) <= width and abs(s2) <= width:
        counts[COUNT_INSIDE] += 1.0


class BoundaryLayerShare:
    """The share of control steps with every axis of a switching variable inside its
    boundary layer |s| ≤ ε (where Sgn is linear: the law acts as a high-gain linear
    one); 0 for ε = 0, the literal sign. `counts` (float64[COUNTS_SIZE]) may be a view into
    a law's state, which its kernel step counts in."""

    def __init__(self, counts: np.ndarray | None = None) -> None:
        self.counts = np.zeros(COUNTS_SIZE) if counts is None else counts

    @property
    def steps(self) -> int:
        return int(self.counts[COUNT_STEPS])

    @property
    def inside(self) -> int:
        return int(self.counts[COUNT_INSIDE])

    def reset(self) -> None:
        self.counts[:] = 0.0

    def add(self, s, width: float) -> None:
        boundary_add(self.counts, float(s[0]), float(s[1]), float(s[2]), float(width))

    @property
    def share(self) -> float:
        steps = self.steps
        return self.inside / steps if steps else 0.0
