"""The scalar pieces every law's kernel shares, compiled (numba nopython, float64, no
fastmath, cached) so that the kernels give, bit for bit, what the scalar Python laws gave:

    py_min(a, b) -> float, py_max(a, b) -> float     Python's min/max of two floats
    clamp(x, lo, hi) -> float                        Python's max(lo, min(hi, x))
    hypot(x, y) -> float                             CPython 3.11's math.hypot
    wrap_pi(angle) -> float                          quadctl.state.wrap_pi, compiled
    elapsed(t, last, period) -> float                quadctl.state.elapsed, compiled
    rotation(attitude) -> ((3,), (3,), (3,))         quadctl.state.rotation, compiled
    elapsed_since(t, has_last, last, period) -> float   `elapsed` with `last` None when
                                                        has_last is 0 (a flag in a state array)

Why each is here: numba's builtin min/max and libm's hypot agree with Python's except at
NaNs and signed zeros (min/max) and in the last bit of about one result in 200 (hypot:
CPython computes its own correctly rounded norm); an ISMC amplifies such a bit. `x ** 2`
is another: CPython's pow(x, 2.0) and x * x differ in the last bit for about one x in
1,200, so the packers compute every square of a parameter in Python, as the laws did.
The three functions of `quadctl.state` are compiled from their one source in
`quadctl.state_kernels` (which gives nopython code math.fmod too) and passed on from here.
"""

from __future__ import annotations

import math

from numba import njit

from quadctl.state_kernels import elapsed, rotation, wrap_pi

__all__ = ["clamp", "elapsed", "elapsed_since", "hypot", "py_max", "py_min", "rotation", "wrap_pi"]


@njit(cache=True)
def elapsed_since(t, has_last, last, period):
    """`elapsed(t, last, period)`, with `last` None while `has_last` is 0.0 (after a reset)."""
    if has_last == 0.0:
        return elapsed(t, None, period)
    return elapsed(t, last, period)


@njit(cache=True)
def py_min(a, b):
    """Python's min(a, b): a unless b < a."""
    return b if b < a else a


@njit(cache=True)
def py_max(a, b):
    """Python's max(a, b): a unless b > a."""
    return b if b > a else a


@njit(cache=True)
def clamp(x, lo, hi):
    """Python's max(lo, min(hi, x))."""
    m = x if x < hi else hi
    return m if m > lo else lo


_T27 = 134217729.0  # 2**27 + 1, Veltkamp's splitter


@njit(cache=True)
def hypot(x, y):
    """math.hypot(x, y) of CPython 3.11 (Modules/mathmodule.c, vector_norm with n = 2):
    lossless scaling by a power of two, Veltkamp-Dekker squares, compensated sums and one
    differential correction of the root; a subnormal largest component is divided out."""
    ax, ay = abs(x), abs(y)
    m = 0.0
    if ax > m:
        m = ax
    if ay > m:
        m = ay
    if math.isinf(m):
        return m
    if math.isnan(ax) or math.isnan(ay):
        return math.nan
    if m == 0.0:
        return m
    max_e = math.frexp(m)[1]
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    frac3 = 0.0
    if max_e < -1023:  # the scale would overflow: divide by the largest instead
        for v in (ax, ay):
            q = v / m
            q = q * q
            old = csum
            csum += q
            frac1 += (old - csum) + q
        return m * math.sqrt(csum - 1.0 + frac1)
    scale = math.ldexp(1.0, -max_e)
    for v in (ax, ay):
        q = v * scale
        t = q * _T27
        hi = t - (t - q)
        lo = q - hi
        q = hi * hi
        old = csum
        csum += q
        frac1 += (old - csum) + q
        q = 2.0 * hi * lo
        old = csum
        csum += q
        frac2 += (old - csum) + q
        frac3 += lo * lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2 + frac3))
    t = h * _T27
    hi = t - (t - h)
    lo = h - hi
    q = -hi * hi
    old = csum
    csum += q
    frac1 += (old - csum) + q
    q = -2.0 * hi * lo
    old = csum
    csum += q
    frac2 += (old - csum) + q
    q = -lo * lo
    old = csum
    csum += q
    frac3 += (old - csum) + q
    q = csum - 1.0 + (frac1 + frac2 + frac3)
    return (h + q / (2.0 * h)) / scale
