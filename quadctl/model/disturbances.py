"""Disturbance inputs Δf_I (rad/s², on ξ̇) and Δf_o (m/s², on v̇) of the three scenarios.

Each generator is seeded and yields one (Δf_I, Δf_o) pair per control period, held
constant over that period. Both are bounded per axis by construction, ‖Δf‖∞ ≤ bound:
Gaussian samples with σ = bound/3 are clipped at the bound.

- scenario I: none.
- scenario II: white noise, ‖Δf_I‖∞ = ‖Δf_o‖∞ = 1 (paper: additive white Gaussian noise).
- scenario III: wind gusts. Each axis is the first-order Dryden form H(s) = σ/(1 + T s)
  driven by white noise (exact AR(1) discretisation, stationary variance σ²), T the gust
  correlation time. The gust speed stays under 2 m/s and enters v̇ with unit gain (1/s),
  so ‖Δf_o‖∞ = 2 m/s²; the rotational channel is bounded by ‖Δf_I‖∞ = 1.
"""

from __future__ import annotations

import math

import numpy as np

from quadctl.state import ZERO3, Vec3

_BLOCK = 1024


class NoDisturbance:
    bound_inner = 0.0
    bound_outer = 0.0

    def sample(self) -> tuple[Vec3, Vec3]:
        return ZERO3, ZERO3


class _Bounded:
    """Shared machinery: blocks of seeded Gaussian draws, clipped per axis."""

    def __init__(self, bound_inner: float, bound_outer: float, seed: int):
        self.bound_inner, self.bound_outer = bound_inner, bound_outer
        self._rng = np.random.default_rng(seed)
        self._scale = (bound_inner / 3.0,) * 3 + (bound_outer / 3.0,) * 3
        self._bounds = (bound_inner,) * 3 + (bound_outer,) * 3
        self._block: list[list[float]] = []
        self._next = 0

    def _normal(self) -> list[float]:
        if self._next == len(self._block):
            self._block = self._rng.standard_normal((_BLOCK, 6)).tolist()
            self._next = 0
        row = self._block[self._next]
        self._next += 1
        return row

    def _clip(self, values) -> tuple[Vec3, Vec3]:
        out = [max(-b, min(b, v)) for v, b in zip(values, self._bounds, strict=True)]
        return (out[0], out[1], out[2]), (out[3], out[4], out[5])


class WhiteNoise(_Bounded):
    """Scenario II: independent samples every control period."""

    def sample(self) -> tuple[Vec3, Vec3]:
        return self._clip([s * n for s, n in zip(self._scale, self._normal(), strict=True)])


class DrydenGust(_Bounded):
    """Scenario III: first-order Dryden-filtered noise with correlation time T."""

    def __init__(
        self,
        bound_inner: float,
        bound_outer: float,
        seed: int,
        dt: float,
        correlation_time: float = 1.0,
    ):
        super().__init__(bound_inner, bound_outer, seed)
        self._a = math.exp(-dt / correlation_time)
        self._b = math.sqrt(1.0 - self._a * self._a)
        # Start in the stationary distribution, so the run has no warm-up transient.
        self._x = [s * n for s, n in zip(self._scale, self._normal(), strict=True)]

    def sample(self) -> tuple[Vec3, Vec3]:
        a, b = self._a, self._b
        self._x = [
            a * x + b * s * n for x, s, n in zip(self._x, self._scale, self._normal(), strict=True)
        ]
        return self._clip(self._x)


def for_scenario(
    scenario: int, dt: float, seed: int, amplitude: float = 1.0, correlation_time: float = 1.0
):
    """The disturbance generator of scenario 1, 2 or 3 (SPEC §3); `amplitude` scales its
    bounds, `correlation_time` is scenario III's gust T (campaign dispersions)."""
    if scenario == 1:
        return NoDisturbance()
    if scenario == 2:
        return WhiteNoise(amplitude, amplitude, seed)
    if scenario == 3:
        return DrydenGust(amplitude, 2.0 * amplitude, seed, dt, correlation_time)
    raise ValueError(f"unknown scenario {scenario!r} (choose 1, 2 or 3)")
