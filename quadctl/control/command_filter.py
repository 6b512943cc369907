"""Command filter for η^d: the η̇^d, η̈^d that Assumption 1 takes as "available online".

Each axis is the critically damped second-order filter ẍ = ω_n²(u − x) − 2ω_n ẋ, stepped
exactly (zero-order hold on u) over the elapsed time of each step, so it is stable at any
ω_n·dt and a lost state costs no accuracy. Yaw is filtered on the short way round: the
input is moved by a multiple of 2π next to the filter state.
"""

from __future__ import annotations

import math

from quadctl.state import Vec3, wrap_pi


class CommandFilter:
    """Three critically damped second-order filters: η^d → (η_f, η̇_f, η̈_f)."""

    def __init__(self, bandwidth: float):
        self.set_bandwidth(bandwidth)
        self.reset((0.0, 0.0, 0.0))

    def set_bandwidth(self, bandwidth: float) -> None:
        """ω_n from the next step on; the filter's state carries over (no jump)."""
        self._a = bandwidth
        self._dt = math.nan
        self._m = (1.0, 0.0, 0.0, 1.0)

    def _transition(self, dt: float) -> tuple[float, float, float, float]:
        """e^{A dt} for A = [[0, 1], [−a², −2a]], kept for the last dt (usually the period)."""
        if dt != self._dt:
            a = self._a
            e = math.exp(-a * dt)
            self._m = (e * (1.0 + a * dt), e * dt, -e * a * a * dt, e * (1.0 - a * dt))
            self._dt = dt
        return self._m

    def reset(self, angles: Vec3, rates: Vec3 = (0.0, 0.0, 0.0)) -> None:
        self.x = list(angles)
        self.xd = list(rates)

    def step(self, target: Vec3, dt: float) -> tuple[Vec3, Vec3, Vec3]:
        """Advance `dt` seconds towards `target`: (η_f, η̇_f, η̈_f) at the end."""
        m00, m01, m10, m11 = self._transition(dt)
        a = self._a
        x, xd = self.x, self.xd
        u = [target[0], target[1], x[2] + wrap_pi(target[2] - x[2])]
        acc = [0.0, 0.0, 0.0]
        for i in range(3):
            ex = x[i] - u[i]
            ex, xd[i] = m00 * ex + m01 * xd[i], m10 * ex + m11 * xd[i]
            x[i] = u[i] + ex
            acc[i] = -a * a * ex - 2.0 * a * xd[i]
        return (x[0], x[1], x[2]), (xd[0], xd[1], xd[2]), (acc[0], acc[1], acc[2])
