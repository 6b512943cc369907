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

`sample()` gives the next pair; `samples(n)` the next n pairs at once, as a float64 (n, 6)
array of rows [Δf_I, Δf_o] (what a compiled loop reads): the same values n calls of
`sample()` would return, from the same random stream (the same seeded normal draws, taken
in the same order; the filter and the clip compiled, `_white_into` and `_gust_into`, in
the arithmetic of `sample()`), and the two may be mixed.
"""

from __future__ import annotations

import math

import numpy as np
from numba import float64, njit, void

from quadctl.state import ZERO3, Vec3

_BLOCK = 1024


class NoDisturbance:
    bound_inner = 0.0
    bound_outer = 0.0

    def sample(self) -> tuple[Vec3, Vec3]:
        return ZERO3, ZERO3

    def samples(self, n: int) -> np.ndarray:
        """The next n samples: rows [Δf_I, Δf_o], float64 (n, 6), all zero."""
        return np.zeros((n, 6))


@njit(cache=True)
def _clip(v, b):
    """max(−b, min(b, v)) as Python's builtins compute it (NaN → b)."""
    m = v if v < b else b
    return m if m > -b else -b


_VEC = float64[::1]
_ROWS = float64[:, ::1]


@njit(void(_ROWS, _VEC, _VEC, _ROWS), cache=True)
def _white_into(normals, scale, bounds, out):
    """out[k] = the clipped s ⊙ n of `WhiteNoise.sample` for each row n of `normals`."""
    for k in range(normals.shape[0]):
        for j in range(6):
            out[k, j] = _clip(scale[j] * normals[k, j], bounds[j])


@njit(void(_VEC, float64, float64, _VEC, _VEC, _ROWS, _ROWS), cache=True)
def _gust_into(x, a, b, scale, bounds, normals, out):
    """The filter of `DrydenGust.sample` over the rows of `normals`: x ← a x + b s n (in
    place), out[k] = x clipped."""
    for k in range(normals.shape[0]):
        for j in range(6):
            v = a * x[j] + b * scale[j] * normals[k, j]
            x[j] = v
            out[k, j] = _clip(v, bounds[j])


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

    def _normals(self, n: int) -> np.ndarray:
        """The next n rows of draws, float64 (n, 6), in the order `_normal` takes them: the
        rest of the current block, then fresh draws of the stream (which goes on the same
        whatever the sizes it is drawn in)."""
        held = min(n, len(self._block) - self._next)
        if held == 0:
            return self._rng.standard_normal((n, 6))
        out = np.empty((n, 6))
        out[:held] = self._block[self._next : self._next + held]
        self._next += held
        out[held:] = self._rng.standard_normal((n - held, 6))
        return out

    def _arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self._scale), np.array(self._bounds)

    def _clip(self, values) -> tuple[Vec3, Vec3]:
        out = [max(-b, min(b, v)) for v, b in zip(values, self._bounds, strict=True)]
        return (out[0], out[1], out[2]), (out[3], out[4], out[5])


class WhiteNoise(_Bounded):
    """Scenario II: independent samples every control period."""

    def sample(self) -> tuple[Vec3, Vec3]:
        return self._clip([s * n for s, n in zip(self._scale, self._normal(), strict=True)])

    def samples(self, n: int) -> np.ndarray:
        """The next n samples (`sample`), rows [Δf_I, Δf_o] of a float64 (n, 6) array."""
        out = np.empty((n, 6))
        _white_into(self._normals(n), *self._arrays(), out)
        return out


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

    def samples(self, n: int) -> np.ndarray:
        """The next n samples (`sample`), rows [Δf_I, Δf_o] of a float64 (n, 6) array."""
        out = np.empty((n, 6))
        x = np.array(self._x)
        _gust_into(x, self._a, self._b, *self._arrays(), self._normals(n), out)
        self._x = x.tolist()
        return out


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
