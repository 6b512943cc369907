"""Command filter for η^d: the η̇^d, η̈^d that Assumption 1 takes as "available online".

Each axis is the critically damped second-order filter ẍ = ω_n²(u − x) − 2ω_n ẋ, stepped
exactly (zero-order hold on u) over the elapsed time of each step, so it is stable at any
ω_n·dt and a lost state costs no accuracy. Yaw is filtered on the short way round: the
input is moved by a multiple of 2π next to the filter state.

Beyond the paper, optional (gains.filter_rate_limit = r rad/s, default 0: none): the input
reaches the filter rate-limited, each axis moving towards η^d by at most r·dt a step, as a
command-filtered backstepping design bounds the rate of the commands it passes on (Farrell
et al., 2009), so that a demand swinging faster than the saturated torques can turn the
vehicle is not asked of the attitude loop.

Kernels (numba nopython, float64, cached; callable from Python and from @njit code):

    filter_reset(S, angles, rates) -> None          angles, rates: 3 floats each
    filter_step(target, dt, S, P) -> (η_f, η̇_f, η̈_f)   target: 3 floats; each result a
                                                         3-tuple

Parameters P (float64[FILTER_PARAMS_SIZE]): FP_BANDWIDTH ω_n, rad/s; FP_RATE_LIMIT r,
rad/s (0: no limit).
State S (float64[FILTER_STATE_SIZE]): FS_X + 0..2 the filtered angles, FS_XD + 0..2 their
rates, FS_U + 0..2 the (rate-limited) input of the last step.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from quadctl.control.numeric import py_max, py_min, wrap_pi
from quadctl.control.vectors import floats3
from quadctl.state import Vec3

FP_BANDWIDTH = 0
FP_RATE_LIMIT = 1
FILTER_PARAMS_SIZE = 2

FS_X = 0
FS_XD = 3
FS_U = 6
FILTER_STATE_SIZE = 9


@njit(cache=True)
def filter_reset(S, angles, rates):
    """The filter at rest at `angles` with `rates`."""
    for i in range(3):
        S[FS_X + i] = angles[i]
        S[FS_XD + i] = rates[i]
        S[FS_U + i] = angles[i]


@njit(cache=True)
def _transition(a, dt):
    """e^{A dt} for A = [[0, 1], [−a², −2a]]."""
    e = math.exp(-a * dt)
    return e * (1.0 + a * dt), e * dt, -e * a * a * dt, e * (1.0 - a * dt)


@njit(cache=True)
def _filter_axis(i, u, m00, m01, m10, m11, a, S):
    """Axis i advanced towards u by the transition m: (x, ẋ, ẍ) at the end."""
    ex = S[FS_X + i] - u
    xd = S[FS_XD + i]
    ex, xd = m00 * ex + m01 * xd, m10 * ex + m11 * xd
    x = u + ex
    S[FS_X + i] = x
    S[FS_XD + i] = xd
    return x, xd, -a * a * ex - 2.0 * a * xd


@njit(cache=True)
def _input(i, u, dt, S, P):
    """Axis i's input: u, or with a rate limit r, u approached from the last input by at
    most r·dt (kept as the last input)."""
    r = P[FP_RATE_LIMIT]
    if r > 0.0:
        step = r * dt
        u = S[FS_U + i] + py_max(-step, py_min(step, u - S[FS_U + i]))
    S[FS_U + i] = u
    return u


@njit(cache=True)
def filter_step(target, dt, S, P):
    """Advance `dt` seconds towards `target` (η^d): (η_f, η̇_f, η̈_f) at the end."""
    a = P[FP_BANDWIDTH]
    m00, m01, m10, m11 = _transition(a, dt)
    x2 = S[FS_X + 2]
    u0 = _input(0, target[0], dt, S, P)
    u1 = _input(1, target[1], dt, S, P)
    t2 = target[2]
    if P[FP_RATE_LIMIT] > 0.0:  # limited on the short way round from the last input
        t2 = S[FS_U + 2] + wrap_pi(t2 - S[FS_U + 2])
    u2 = _input(2, t2, dt, S, P)
    x0, xd0, acc0 = _filter_axis(0, u0, m00, m01, m10, m11, a, S)
    x1, xd1, acc1 = _filter_axis(1, u1, m00, m01, m10, m11, a, S)
    x2, xd2, acc2 = _filter_axis(2, x2 + wrap_pi(u2 - x2), m00, m01, m10, m11, a, S)
    return (x0, x1, x2), (xd0, xd1, xd2), (acc0, acc1, acc2)


class CommandFilter:
    """Three critically damped second-order filters: η^d → (η_f, η̇_f, η̈_f). The shell of
    the filter kernels; `S` and `P` may be views into a cascade's arrays."""

    def __init__(self, bandwidth: float, S: np.ndarray | None = None,
                 P: np.ndarray | None = None, rate_limit: float = 0.0):  # fmt: skip
        self.S = np.zeros(FILTER_STATE_SIZE) if S is None else S
        self.P = np.zeros(FILTER_PARAMS_SIZE) if P is None else P
        self.set_bandwidth(bandwidth, rate_limit)
        self.reset((0.0, 0.0, 0.0))

    def set_bandwidth(self, bandwidth: float, rate_limit: float = 0.0) -> None:
        """ω_n (and the input's rate limit, 0: none) from the next step on; the filter's
        state carries over (no jump)."""
        self.P[FP_BANDWIDTH] = bandwidth
        self.P[FP_RATE_LIMIT] = rate_limit

    @property
    def x(self) -> np.ndarray:
        """The filtered angles (a view of the state)."""
        return self.S[FS_X : FS_X + 3]

    @property
    def xd(self) -> np.ndarray:
        """Their rates (a view of the state)."""
        return self.S[FS_XD : FS_XD + 3]

    def reset(self, angles: Vec3, rates: Vec3 = (0.0, 0.0, 0.0)) -> None:
        filter_reset(self.S, floats3(angles), floats3(rates))

    def step(self, target: Vec3, dt: float) -> tuple[Vec3, Vec3, Vec3]:
        """Advance `dt` seconds towards `target`: (η_f, η̇_f, η̈_f) at the end."""
        return filter_step(floats3(target), float(dt), self.S, self.P)
