"""Sgn of (25) and (33) with an optional boundary layer."""

from __future__ import annotations


def sgn(s: float, width: float) -> float:
    """sat(s/ε) for ε = width > 0; the literal sign function (sgn 0 = 0) for ε = 0."""
    if width > 0.0:
        v = s / width
        return 1.0 if v > 1.0 else -1.0 if v < -1.0 else v
    return 1.0 if s > 0.0 else -1.0 if s < 0.0 else 0.0


class BoundaryLayerShare:
    """The share of control steps with every axis of a switching variable inside its
    boundary layer |s| ≤ ε (where Sgn is linear: the law acts as a high-gain linear
    one); 0 for ε = 0, the literal sign."""

    def __init__(self) -> None:
        self.steps = 0
        self.inside = 0

    def reset(self) -> None:
        self.steps = self.inside = 0

    def add(self, s, width: float) -> None:
        self.steps += 1
        if width > 0.0 and abs(s[0]) <= width and abs(s[1]) <= width and abs(s[2]) <= width:
            self.inside += 1

    @property
    def share(self) -> float:
        return self.inside / self.steps if self.steps else 0.0
