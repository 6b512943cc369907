"""Sgn of (25) and (33) with an optional boundary layer."""

from __future__ import annotations


def sgn(s: float, width: float) -> float:
    """sat(s/ε) for ε = width > 0; the literal sign function (sgn 0 = 0) for ε = 0."""
    if width > 0.0:
        v = s / width
        return 1.0 if v > 1.0 else -1.0 if v < -1.0 else v
    return 1.0 if s > 0.0 else -1.0 if s < 0.0 else 0.0
